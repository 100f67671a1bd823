// Entry point: hash router over the dashboard's pages.
import { api, auth, hooks } from './api.js';
import { announce, h, mount } from './dom.js';
import { loginView } from './views/login.js';
import { patientView } from './views/patient.js';
import { patientsView } from './views/patients.js';
import { sessionView } from './views/session.js';

const ROUTES = [
  { pattern: /^#\/login$/, view: loginView, title: 'Sign in', public: true },
  { pattern: /^#\/patients$/, view: patientsView, title: 'Patients' },
  { pattern: /^#\/patients\/([\w-]+)$/, view: patientView, title: 'Patient' },
  { pattern: /^#\/sessions\/([\w-]+)$/, view: sessionView, title: 'Session' },
];

let current = null; // {destroy()} of the page on screen

function renderNav() {
  const nav = document.getElementById('nav');
  if (!auth.token) return mount(nav);
  return mount(nav,
    h('a', { href: '#/patients' }, 'Patients'),
    h('button', {
      type: 'button', class: 'link',
      onClick: () => { api.logout(); location.hash = '#/login'; },
    }, 'Sign out'));
}

async function route() {
  const hash = location.hash || '#/patients';
  const match = ROUTES.map((r) => ({ r, m: hash.match(r.pattern) })).find((x) => x.m);
  if (!match) {
    location.hash = '#/patients';
    return;
  }
  if (!match.r.public && !auth.token) {
    sessionStorage.setItem('afogait.after-login', hash);
    location.hash = '#/login';
    return;
  }
  current?.destroy?.();
  current = null;
  renderNav();
  announce('');
  const main = document.getElementById('main');
  document.title = `afogait · ${match.r.title}`;
  mount(main, h('p', { class: 'loading' }, 'Loading…'));
  try {
    current = await match.r.view(main, ...match.m.slice(1));
  } catch (error) {
    mount(main, h('div', { class: 'error-box', role: 'alert' },
      h('h1', {}, 'Could not load this page'), h('p', {}, error.message)));
  }
  main.focus({ preventScroll: true });
}

hooks.onUnauthorised = () => {
  api.logout();
  if (location.hash !== '#/login') location.hash = '#/login';
};

window.addEventListener('hashchange', route);
route();
