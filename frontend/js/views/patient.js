// Patient page: demographics, AFOs, devices, upload, sessions timeline and trends.
import { api, itemsOf } from '../api.js';
import { announce, field, h, mount } from '../dom.js';
import { dateTime, num } from '../format.js';
import { uploadPanel } from './upload.js';
import { formValues, statusBadge } from './widgets.js';

function afoSection(patient, afos, reload) {
  const error = h('p', { class: 'form-error', role: 'alert' });
  const form = h('form', { class: 'inline-form', 'aria-label': 'Add an AFO' },
    field('Label', h('input', { name: 'label', required: true, maxlength: 200 })),
    field('Stiffness (Nm/deg)', h('input', { name: 'stiffness_nm_per_deg', type: 'number', step: 0.1, min: 0, max: 50, required: true })),
    field('Source', h('input', { name: 'source', maxlength: 200, placeholder: 'e.g. bench test' })),
    h('button', { type: 'submit' }, 'Add AFO'), error);
  form.addEventListener('submit', async (event) => {
    event.preventDefault();
    try {
      await api.createAfo(patient.id, formValues(form));
      announce('AFO added.');
      reload();
    } catch (e) { error.textContent = e.message; }
  });
  return h('section', { class: 'card', 'aria-labelledby': 'afos-title' },
    h('h2', { id: 'afos-title' }, 'AFOs'),
    afos.length ? h('ul', { class: 'plain' }, afos.map((a) => h('li', {},
      h('strong', {}, a.label), ` · ${num(a.stiffness_nm_per_deg, 1)} Nm/deg`,
      a.source ? h('span', { class: 'muted' }, ` · ${a.source}`) : null)))
      : h('p', { class: 'muted' }, 'No AFO recorded yet.'),
    form);
}

function tokenNotice(device) {
  const token = h('code', { class: 'token', 'data-testid': 'device-token' }, device.token);
  const copy = h('button', { type: 'button' }, 'Copy token');
  copy.addEventListener('click', async () => {
    try {
      await navigator.clipboard.writeText(device.token);
      copy.textContent = 'Copied';
    } catch { copy.textContent = 'Select and copy the token by hand'; }
  });
  return h('div', { class: 'token-box', role: 'alert' },
    h('p', {}, h('strong', {}, `Token for device ${device.serial}. `),
      'It is shown only now: configure the device with it before leaving this page.'),
    token, copy);
}

function deviceSection(patient, afos, devices, reload) {
  const error = h('p', { class: 'form-error', role: 'alert' });
  const tokenSlot = h('div');
  const form = h('form', { class: 'inline-form', 'aria-label': 'Register a device' },
    field('IMU serial', h('input', { name: 'serial', required: true, maxlength: 100 })),
    field('AFO', h('select', { name: 'afo_id', required: true },
      afos.map((a) => h('option', { value: a.id }, a.label)))),
    h('button', { type: 'submit', disabled: !afos.length }, 'Register device'), error);
  form.addEventListener('submit', async (event) => {
    event.preventDefault();
    try {
      const device = await api.createDevice(patient.id, formValues(form));
      reload({ newDevice: device });
    } catch (e) { error.textContent = e.message; }
  });
  const afoLabel = (id) => afos.find((a) => a.id === id)?.label ?? '–';
  const rows = devices.map((d) => {
    const revoke = h('button', { type: 'button', class: 'danger', disabled: Boolean(d.revoked_at) },
      d.revoked_at ? 'Revoked' : 'Revoke');
    revoke.setAttribute('aria-label', `Revoke device ${d.serial}`);
    revoke.addEventListener('click', async () => {
      if (!window.confirm(`Revoke device ${d.serial}? It will no longer be able to upload.`)) return;
      try {
        await api.revokeDevice(d.id);
        announce(`Device ${d.serial} revoked.`);
        reload();
      } catch (e) { error.textContent = e.message; }
    });
    return h('tr', {}, h('td', {}, d.serial), h('td', {}, afoLabel(d.afo_id)),
      h('td', {}, d.revoked_at ? `revoked ${dateTime(d.revoked_at)}` : 'active'),
      h('td', {}, dateTime(d.last_seen_at)), h('td', {}, revoke));
  });
  return {
    tokenSlot,
    element: h('section', { class: 'card', 'aria-labelledby': 'devices-title' },
      h('h2', { id: 'devices-title' }, 'Devices'), tokenSlot,
      devices.length ? h('table', { class: 'data compact' },
        h('thead', {}, h('tr', {}, ['Serial', 'AFO', 'State', 'Last upload', ''].map((t) => h('th', { scope: 'col' }, t)))),
        h('tbody', {}, rows)) : h('p', { class: 'muted' }, 'No device registered yet.'),
      afos.length ? form : h('p', { class: 'muted' }, 'Add an AFO before registering its device.')),
  };
}

function trendText(point) {
  const counts = ` · ${point.n_feasible}/${point.n_cycles} cycles feasible`;
  if (point.walking_speed_m_s === null || point.walking_speed_m_s === undefined) return counts;
  return ` · ${num(point.walking_speed_m_s, 2)} m/s · SI step ${num(point.si_step_length_pct, 1)} %` +
    counts;
}

/**
 * Sessions newest first with their analysis status: analysed sessions are known from the
 * trend points; the others (queued, running, failed) are asked for one by one.
 */
function sessionsTimeline(sessions, trendPoints) {
  if (!sessions.length) return h('p', { class: 'muted' }, 'No session uploaded yet.');
  const analysed = new Map(trendPoints.map((p) => [p.session_id, p]));
  return h('ol', { class: 'timeline', 'data-testid': 'sessions-timeline' }, sessions.map((s) => {
    const point = analysed.get(s.id);
    const badge = h('span', {}, point ? statusBadge('succeeded') : '…');
    if (!point) {
      api.session(s.id).then((detail) => {
        const a = detail.latest_analysis;
        mount(badge, statusBadge(a?.status, a?.progress));
      }).catch(() => mount(badge, '–'));
    }
    return h('li', { dataset: { session: s.id } },
      h('a', { href: `#/sessions/${s.id}` }, dateTime(s.recorded_at || s.uploaded_at)),
      ' ', badge,
      h('span', { class: 'muted' }, ` ${s.source_name ?? ''}`),
      point ? h('span', {}, trendText(point)) : null);
  }));
}

export async function patientView(main, patientId) {
  let trends = null;
  let tokenToShow = null;
  let uploadNotice = null;
  async function render() {
    // The chart module (and uPlot) loads while the data is on its way.
    const [{ trendCharts }, patient, afos, devices, sessionPage, trendData] = await Promise.all([
      import('../charts/trends.js'),
      api.patient(patientId), api.afos(patientId).then(itemsOf), api.devices(patientId).then(itemsOf),
      api.sessions(patientId), api.trends(patientId),
    ]);
    const sessions = itemsOf(sessionPage);
    trends?.destroy();
    const reload = (opts = {}) => {
      tokenToShow = opts.newDevice ?? null;
      render().catch((e) => announce(e.message, 'error'));
    };
    const devicePart = deviceSection(patient, afos, devices, reload);
    if (tokenToShow) mount(devicePart.tokenSlot, tokenNotice(tokenToShow));
    const trendBox = h('div', { class: 'trend-grid' });
    const points = trendData?.sessions ?? [];
    mount(main,
      h('nav', { class: 'crumbs', 'aria-label': 'Breadcrumb' }, h('a', { href: '#/patients' }, 'Patients'), ' / ', patient.display_name),
      h('div', { class: 'page-head' },
        h('h1', {}, patient.display_name),
        h('p', { class: 'muted' }, `MRN ${patient.mrn} · ${patient.sex} · ${num(patient.stature_m, 2)} m · ` +
          `${num(patient.mass_kg, 1)} kg · AFO side ${patient.afo_side}`)),
      h('div', { class: 'columns' },
        h('div', { class: 'column' },
          h('section', { class: 'card', 'aria-labelledby': 'trends-title' },
            h('h2', { id: 'trends-title' }, 'Trends over sessions'), trendBox),
          h('section', { class: 'card', 'aria-labelledby': 'sessions-title' },
            h('h2', { id: 'sessions-title' }, `Sessions (${sessionPage.total ?? sessions.length})`), sessionsTimeline(sessions, points))),
        h('div', { class: 'column' },
          uploadPanel(patient, devices, (done) => { uploadNotice = done; reload(); }, uploadNotice),
          afoSection(patient, afos, reload),
          devicePart.element)));
    trends = trendCharts(trendBox, points);
    if (tokenToShow) devicePart.tokenSlot.querySelector('button')?.focus();
  }
  await render();
  return { destroy: () => trends?.destroy() };
}
