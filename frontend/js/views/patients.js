// Patients list: search, latest session status, new patient.
import { api, itemsOf } from '../api.js';
import { announce, field, h, mount } from '../dom.js';
import { dateTime, num } from '../format.js';
import { bodyFields, formValues, statusBadge } from './widgets.js';

function newPatientForm(onCreated) {
  const error = h('p', { class: 'form-error', role: 'alert' });
  const form = h('form', { class: 'card form-grid', 'aria-labelledby': 'new-patient-title' },
    h('h2', { id: 'new-patient-title' }, 'New patient'),
    field('MRN', h('input', { name: 'mrn', required: true, maxlength: 64 })),
    field('Display name', h('input', { name: 'display_name', required: true, maxlength: 200 })),
    bodyFields(),
    error,
    h('button', { type: 'submit', class: 'primary' }, 'Create patient'));
  form.addEventListener('submit', async (event) => {
    event.preventDefault();
    error.textContent = '';
    try {
      const patient = await api.createPatient(formValues(form));
      announce(`Patient ${patient.display_name} created.`);
      onCreated(patient);
    } catch (e) {
      error.textContent = e.message;
    }
  });
  return form;
}

/** Headline figures of an analysed session: SI of step length and walking speed. */
function headline(latest) {
  const parts = [];
  if (latest.si_step_length_pct != null) parts.push(`SI step ${num(latest.si_step_length_pct, 1)} %`);
  if (latest.walking_speed_m_s != null) parts.push(`${num(latest.walking_speed_m_s, 2)} m/s`);
  return parts.length ? h('span', { class: 'headline', 'data-testid': 'latest-headline' },
    ` · ${parts.join(' · ')}`) : null;
}

function latestCell(patient) {
  const cell = h('td', {});
  const latest = patient.latest_session;
  if (latest !== undefined) {
    // The list carries it (GET /api/v1/patients: latest_session, or null without a session).
    mount(cell, latest ? [statusBadge(latest.analysis_status, latest.progress ?? undefined), ' ',
      h('a', { href: `#/sessions/${latest.id}`, class: 'muted' },
        dateTime(latest.recorded_at || latest.uploaded_at)),
      headline(latest)]
      : statusBadge(null));
  } else {
    // An older service without it: ask for the newest session, then its analysis.
    api.sessions(patient.id, 1).then(async (data) => {
      const s = itemsOf(data)[0];
      if (!s) return mount(cell, statusBadge(null));
      const detail = await api.session(s.id);
      const a = detail.latest_analysis;
      return mount(cell, statusBadge(a?.status, a?.progress), ' ',
        h('a', { href: `#/sessions/${s.id}`, class: 'muted' }, dateTime(s.recorded_at || s.uploaded_at)));
    }).catch(() => mount(cell, '–'));
  }
  return cell;
}

export async function patientsView(main) {
  const search = h('input', { type: 'search', name: 'search', placeholder: 'Name or MRN' });
  const tbody = h('tbody');
  const count = h('p', { class: 'muted', 'aria-live': 'polite' });
  const table = h('table', { class: 'data' },
    h('caption', { class: 'sr-only' }, 'Patients'),
    h('thead', {}, h('tr', {},
      ['Name', 'MRN', 'AFO side', 'Latest session'].map((t) => h('th', { scope: 'col' }, t)))),
    tbody);
  const PAGE = 50;
  let offset = 0;
  const previous = h('button', { type: 'button', onClick: () => { offset -= PAGE; reload(); } }, 'Previous');
  const next = h('button', { type: 'button', onClick: () => { offset += PAGE; reload(); } }, 'Next');
  const pager = h('div', { class: 'toolbar', 'aria-label': 'Pages of patients', role: 'group' }, previous, next);
  // A failed load (a search, a page) must not leave the previous list looking like its answer.
  const reload = () => load().catch((e) => {
    const query = search.value.trim();
    count.textContent = '';
    pager.hidden = true;
    const retry = h('button', { type: 'button', onClick: reload }, 'Retry');
    mount(tbody, h('tr', { 'data-testid': 'patients-load-error' }, h('td', { colspan: 4, class: 'form-error' },
      `Could not load ${query ? `patients matching "${query}"` : 'the patients'}: `
      + `${e instanceof TypeError ? `the service could not be reached (${e.message})` : e.message}. `, retry)));
    announce(`Could not load the patients: ${e.message}`, 'error');
  });
  let timer = null;
  let seq = 0;
  async function load() {
    const mine = ++seq;
    let data;
    try {
      data = await api.patients({ search: search.value.trim(), limit: PAGE, offset });
    } catch (e) {
      if (mine !== seq) return;
      throw e;
    }
    if (mine !== seq) return;
    const patients = itemsOf(data);
    const total = data.total ?? patients.length;
    count.textContent = total > PAGE
      ? `${offset + 1}–${offset + patients.length} of ${total} patients` : `${total} patient(s)`;
    previous.disabled = offset === 0;
    next.disabled = offset + patients.length >= total;
    pager.hidden = total <= PAGE;
    mount(tbody, patients.map((p) => h('tr', {},
      h('td', {}, h('a', { href: `#/patients/${p.id}` }, p.display_name)),
      h('td', {}, p.mrn), h('td', {}, p.afo_side), latestCell(p))));
    if (!patients.length) {
      mount(tbody, h('tr', {}, h('td', { colspan: 4 }, 'No patients match.')));
    }
  }
  search.addEventListener('input', () => {
    clearTimeout(timer);
    offset = 0;
    timer = setTimeout(reload, 200);
  });
  const addButton = h('button', { type: 'button', 'aria-expanded': 'false' }, 'New patient');
  const formSlot = h('div');
  addButton.addEventListener('click', () => {
    const open = addButton.getAttribute('aria-expanded') === 'true';
    addButton.setAttribute('aria-expanded', String(!open));
    mount(formSlot, open ? null : newPatientForm((p) => { location.hash = `#/patients/${p.id}`; }));
    formSlot.querySelector('input')?.focus();
  });
  mount(main,
    h('div', { class: 'page-head' }, h('h1', {}, 'Patients'), addButton),
    formSlot,
    h('div', { class: 'toolbar' }, field('Search patients', search), count),
    table, pager);
  await load();
  return { destroy: () => clearTimeout(timer) };
}
