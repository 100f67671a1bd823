// Entry point: hash router over the dashboard's pages.
import { api, auth, hooks } from './api.js';
import { announce, h, mount } from './dom.js';

// Each page's module is loaded when first visited, so a page fetches only what it shows.
const ROUTES = [
  { pattern: /^#\/login$/, load: () => import('./views/login.js').then((m) => m.loginView), title: 'Sign in', public: true },
  { pattern: /^#\/patients$/, load: () => import('./views/patients.js').then((m) => m.patientsView), title: 'Patients' },
  { pattern: /^#\/patients\/([\w-]+)$/, load: () => import('./views/patient.js').then((m) => m.patientView), title: 'Patient' },
  { pattern: /^#\/sessions\/([\w-]+)$/, load: () => import('./views/session.js').then((m) => m.sessionView), title: 'Session' },
  { pattern: /^#\/demo$/, load: () => import('./views/demo.js').then((m) => m.demoView), title: 'Model demo' },
];

let current = null; // {destroy()} of the page on screen

function renderNav() {
  const nav = document.getElementById('nav');
  if (!auth.token) return mount(nav);
  return mount(nav,
    h('a', { href: '#/patients' }, 'Patients'),
    h('a', { href: '#/demo' }, 'Model demo'),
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
  delete main.dataset.ready;
  try {
    const view = await match.r.load();
    current = await view(main, ...match.m.slice(1));
    // For tests and the benchmark: the page's data is on screen.
    main.dataset.ready = match.r.title.toLowerCase();
    window.afogaitReadyAt = performance.now();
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
