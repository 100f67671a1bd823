// Sign-in page (OAuth2 password flow against /api/v1/auth/token).
import { api } from '../api.js';
import { field, h, mount } from '../dom.js';

export async function loginView(main) {
  const email = h('input', { type: 'email', name: 'username', autocomplete: 'username', required: true });
  const password = h('input', { type: 'password', name: 'password', autocomplete: 'current-password', required: true });
  const error = h('p', { class: 'form-error', role: 'alert' });
  const submit = h('button', { type: 'submit', class: 'primary' }, 'Sign in');
  const expired = sessionStorage.getItem('afogait.expired') === '1';
  sessionStorage.removeItem('afogait.expired');
  const form = h('form', { class: 'card login', 'aria-labelledby': 'login-title' },
    h('h1', { id: 'login-title' }, 'Sign in to afogait'),
    expired ? h('p', { class: 'notice', role: 'alert', 'data-testid': 'session-expired' },
      'Your session expired, please sign in again.') : null,
    field('Email', email), field('Password', password), error, submit);
  form.addEventListener('submit', async (event) => {
    event.preventDefault();
    submit.disabled = true;
    error.textContent = '';
    try {
      await api.login(email.value.trim(), password.value);
      const stored = sessionStorage.getItem('afogait.after-login');
      const next = stored && !stored.startsWith('#/login') ? stored : '#/patients';
      sessionStorage.removeItem('afogait.after-login');
      location.hash = next;
    } catch (e) {
      error.textContent = e.status === 400 || e.status === 401
        ? 'Email or password is not correct.' : e.message;
      submit.disabled = false;
      password.focus();
    }
  });
  mount(main, form);
  email.focus();
  return null;
}
