// Entry point: hash router over the dashboard's pages.
import { api, auth, hooks } from './api.js';
import { announce, h, mount, takeAnnouncement } from './dom.js';

// Each page's module is loaded when first visited, so a page fetches only what it shows.
const ROUTES = [
  { pattern: /^#\/login$/, load: () => import('./views/login.js').then((m) => m.loginView), title: 'Sign in', public: true },
  { pattern: /^#\/patients$/, load: () => import('./views/patients.js').then((m) => m.patientsView), title: 'Patients' },
  { pattern: /^#\/patients\/([\w-]+)$/, load: () => import('./views/patient.js').then((m) => m.patientView), title: 'Patient' },
  { pattern: /^#\/sessions\/([\w-]+)$/, load: () => import('./views/session.js').then((m) => m.sessionView), title: 'Session' },
  { pattern: /^#\/demo$/, load: () => import('./views/demo.js').then((m) => m.demoView), title: 'Model demo' },
];

let current = null; // {destroy()} of the page on screen
let controller = null; // aborted when the page is left: stops its polling and late redraws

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
  controller?.abort();
  controller = new AbortController();
  const { signal } = controller;
  current?.destroy?.();
  current = null;
  renderNav();
  announce(takeAnnouncement());
  const main = document.getElementById('main');
  document.title = `afogait · ${match.r.title}`;
  mount(main, h('p', { class: 'loading' }, 'Loading…'));
  delete main.dataset.ready;
  try {
    const view = await match.r.load();
    // Each view gets its route's parameters, then the signal aborted when the page is left.
    const page = await view(main, ...match.m.slice(1), signal);
    if (signal.aborted) { // left while it loaded: it must not stay alive behind the new page
      page?.destroy?.();
      return;
    }
    current = page;
    // For tests and the benchmark: the page's data is on screen.
    main.dataset.ready = match.r.title.toLowerCase();
    window.afogaitReadyAt = performance.now();
  } catch (error) {
    if (signal.aborted) return;
    const retry = h('button', { type: 'button', class: 'primary', onClick: () => route() }, 'Retry');
    mount(main, h('div', { class: 'error-box', role: 'alert', 'data-testid': 'page-error' },
      h('h1', {}, 'Could not load this page'), h('p', {}, errorText(error)), retry));
    retry.focus({ preventScroll: true });
  }
  // Focus the page for screen readers, unless the page itself focused one of its controls
  // (the sign-in page focuses its email field).
  if (!main.contains(document.activeElement) || document.activeElement === main) {
    main.focus({ preventScroll: true });
  }
}

/** A load error for people: a network failure says so instead of "Failed to fetch". */
function errorText(error) {
  if (error instanceof TypeError) {
    return `The afogait service could not be reached (${error.message}). Check the connection, then retry.`;
  }
  return error.message;
}

hooks.onUnauthorised = () => {
  const hadToken = Boolean(auth.token);
  api.logout();
  if (location.hash.startsWith('#/login')) return;
  if (hadToken) {
    // The token expired (or was revoked): say so, and come back here after signing in.
    sessionStorage.setItem('afogait.after-login', location.hash || '#/patients');
    sessionStorage.setItem('afogait.expired', '1');
  }
  location.hash = '#/login';
};

window.addEventListener('hashchange', route);
route();
