// Patient page: demographics, AFOs, devices, upload, sessions timeline and trends.
import { ApiError, api, itemsOf, waitForAnalysis } from '../api.js';
import { announce, field, h, mount } from '../dom.js';
import { FEW_CYCLES, K_AFO_MAX, afoText, dateTime, differenceText, meanSd, nText, num } from '../format.js';
import { uploadPanel } from './upload.js';
import { SEGMENT_FIELDS, bodyFields, formValues, inFlight, statusBadge } from './widgets.js';

function afoSection(patient, afos, reload) {
  const error = h('p', { class: 'form-error', role: 'alert' });
  const form = h('form', { class: 'inline-form', 'aria-label': 'Add an AFO' },
    field('Label', h('input', { name: 'label', required: true, maxlength: 200 })),
    field('Stiffness (Nm/deg)', h('input', { name: 'stiffness_nm_per_deg', type: 'number', step: 0.1, min: 0, max: K_AFO_MAX, required: true }),
      `0–${K_AFO_MAX}, the model's range`),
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

const RECORD_KEYS = ['display_name', 'stature_m', 'mass_kg', 'sex', 'afo_side',
  ...SEGMENT_FIELDS.map(([name]) => name)];

/** What the record form changes: each field whose value differs from the patient's (a blank
 * segment length clears it: null), or {} when nothing does. */
export function recordChanges(patient, values) {
  const changes = {};
  for (const key of RECORD_KEYS) {
    const value = values[key] ?? null;
    if (value !== (patient[key] ?? null)) changes[key] = value;
  }
  return changes;
}

/** Analyse every session of the patient again for the record as it is now, one after the
 * other; resolves with the counts of queued, unchanged (the latest analysis already is of
 * this record: 409) and refused ones (their messages). */
async function reanalyseAll(sessions) {
  const done = { queued: 0, unchanged: 0, failing: 0, refused: [] };
  for (const s of sessions) {
    try {
      await api.reanalyse(s.id);
      done.queued += 1;
    } catch (e) {
      if (e.status === 409 && /already analysed/.test(e.message)) {
        done.unchanged += 1;
      } else if (e.status === 409 && /would fail the same way/.test(e.message)) {
        done.failing += 1;
      } else if (e.status === 503) {
        done.queued += 1; // stored; it starts when the job queue is back
      } else {
        done.refused.push(`${s.source_name ?? s.id}: ${e.message}`);
      }
    }
  }
  return done;
}

/** The patient's record: name, body and AFO side (the MRN cannot be changed). After a change
 * of the body or the side, the sessions keep the results of the record as it was until they
 * are analysed again, which the notice offers for all of them. */
function recordSection(patient, sessions, reload, outcome) {
  const error = h('p', { class: 'form-error', role: 'alert' });
  const form = h('form', { class: 'form-grid', 'aria-label': "Edit the patient's record" },
    field('Display name', h('input', { name: 'display_name', required: true, maxlength: 200, value: patient.display_name })),
    bodyFields(patient, { segments: true }),
    h('button', { type: 'submit' }, 'Save record'), error);
  form.addEventListener('submit', async (event) => {
    event.preventDefault();
    error.textContent = '';
    const changes = recordChanges(patient, formValues(form));
    if (!Object.keys(changes).length) {
      announce('Nothing changed.');
      return;
    }
    for (const el of form.elements) el.removeAttribute?.('aria-invalid');
    try {
      await api.updatePatient(patient.id, changes);
      announce('Record saved.');
      reload({ recordSaved: true });
    } catch (e) {
      error.textContent = e.message;
      // the fields the API names (errors[].field): marked, and the first one focused
      const named = (e.body?.errors || []).map((x) => form.elements.namedItem(x.field)).filter(Boolean);
      for (const el of named) el.setAttribute('aria-invalid', 'true');
      named[0]?.focus();
    }
  });
  const noticeSlot = h('div');
  const refresh = (list) => mount(noticeSlot, staleNotice(list, reload));
  refresh(sessions);
  return {
    refresh,
    element: h('section', { class: 'card', 'aria-labelledby': 'record-title' },
      h('h2', { id: 'record-title' }, 'Record'), noticeSlot,
      outcome ? h('p', { class: 'muted', role: 'status', 'data-testid': 'reanalyse-all-outcome' }, outcome) : null,
      form),
  };
}

/** The sessions whose results (their newest succeeded analysis) are of another body or AFO
 * side than the record now gives, and that are not being analysed again now. */
export function staleSessions(sessions) {
  return sessions.filter((s) => s.analysed_for_another_body && !inFlight(s.latest_analysis?.status));
}

/** Whenever some sessions' results are of another body or side (after a save here, a
 * colleague's correction, or an EHR's): say so and offer to analyse them again; null when
 * none is. */
function staleNotice(sessions, reload) {
  const stale = staleSessions(sessions);
  if (!stale.length) return null;
  const status = h('span', { 'data-testid': 'reanalyse-all-status' });
  const which = stale.length === 1 ? 'the session' : `the ${stale.length} sessions`;
  const button = h('button', { type: 'button', 'data-testid': 'reanalyse-all' },
    `Re-analyse ${which} for the record as it is now`);
  button.addEventListener('click', async () => {
    button.disabled = true;
    status.textContent = ' Queuing…';
    const done = await reanalyseAll(stale);
    const text = `${done.queued} queued for analysis, ${done.unchanged} already analysed for this record`
      + (done.failing ? `, ${done.failing} not: their analysis failed on the file itself` : '')
      + (done.refused.length ? `, ${done.refused.length} refused (${done.refused.join('; ')})` : '');
    announce(`${text}.`, done.refused.length ? 'error' : 'info');
    reload({ reanalysed: `${text}.` });
  });
  const same = stale.every((x) => x.analysed_for_another_body === stale[0].analysed_for_another_body);
  const count = stale.length === sessions.length ? `All ${stale.length} sessions have`
    : `${stale.length} of the ${sessions.length} sessions ${stale.length === 1 ? 'has' : 'have'}`;
  return h('p', { class: 'notice', role: 'note', 'data-testid': 'record-changed' },
    h('strong', {}, `${count} results computed for another body or AFO side `),
    `than the record now gives (${same ? '' : 'the newest: '}`
    + `${differenceText(stale[0].analysed_for_another_body)}). They keep those results until they are `
    + 'analysed again. Re-analyse them if the earlier values were wrong; not if the patient has '
    + 'changed since (a child who has grown walked with the earlier body in the earlier '
    + 'sessions). ', button, status);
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

/** "5.0 ± 1.2", or the mean alone without an SD; `earlier`: the figures are an earlier
 * analysis's (a re-analysis is queued, running or failed). */
function trendText(point, earlier = false) {
  const n = point.n_feasible;
  const few = typeof n === 'number' && n < FEW_CYCLES;
  const counts = [` · ${point.n_feasible}/${point.n_cycles} cycles feasible`,
    few && n > 0 ? h('span', { class: 'low-n', 'data-testid': 'trend-n' }, ` (${nText(n)})`) : null,
    n === 0 ? h('span', { class: 'low-n', 'data-testid': 'trend-none-feasible' },
      ' (no feasible cycle: nothing to report or plot)') : null,
    earlier ? h('span', { class: 'muted', 'data-testid': 'trend-earlier' }, ' (earlier analysis)') : null];
  if (point.walking_speed_m_s === null || point.walking_speed_m_s === undefined) return counts;
  return [` · ${meanSd({ mean: point.walking_speed_m_s, sd: point.walking_speed_m_s_sd }, 2)} m/s · SI step ` +
    `${meanSd({ mean: point.si_step_length_pct, sd: point.si_step_length_pct_sd }, 1)} %`, ...counts];
}

/** "recorded 2026-11-30 09:15", else "uploaded ...": a session as the clinician knows it (its
 * file name is often the upload's default, "session.csv"). */
function sessionWhen(s) {
  return s.recorded_at ? `recorded ${dateTime(s.recorded_at)}` : `uploaded ${dateTime(s.uploaded_at)}`;
}

/** Sessions by recording date, newest first; those without one after them (newest upload
 * first): their upload date is not when the patient walked. */
export function byRecordingDate(sessions) {
  const time = (iso) => new Date(iso).getTime();
  const dated = sessions.filter((s) => s.recorded_at).sort((a, b) => time(b.recorded_at) - time(a.recorded_at));
  const undated = sessions.filter((s) => !s.recorded_at).sort((a, b) => time(b.uploaded_at) - time(a.uploaded_at));
  return [...dated, ...undated];
}

/**
 * Sessions by recording date with their AFO, their latest analysis's status (from the list's
 * `latest_analysis`; asked for one by one from an older service without it) and the figures
 * of their newest succeeded analysis (the trend points). A queued or running analysis is
 * followed until it ends, and its figures are then shown.
 */
function sessionsTimeline(sessions, trendPoints, afos, afoSide, { patientId, signal, onTrends } = {}) {
  if (!sessions.length) return h('p', { class: 'muted' }, 'No session uploaded yet.');
  const analysed = new Map(trendPoints.map((p) => [p.session_id, p]));
  const afoOf = new Map(afos.map((a) => [a.id, a]));
  let trendRequests = 0; // the trends read again as followed analyses end, numbered
  let trendsDrawn = 0; // the newest of them drawn
  return h('ol', { class: 'timeline', 'data-testid': 'sessions-timeline' }, byRecordingDate(sessions).map((s) => {
    const point = analysed.get(s.id);
    const latest = s.latest_analysis;
    const state = latest?.status ?? (point ? 'succeeded' : undefined);
    const badge = h('span', { 'data-testid': 'timeline-status' }, state ? statusBadge(state, latest?.progress) : '…');
    const otherBody = s.analysed_for_another_body
      ? h('span', { class: 'muted', 'data-testid': 'timeline-other-body' },
        ` · results for another body (${differenceText(s.analysed_for_another_body)})`)
      : null;
    // replaced with the new figures when a followed analysis ends
    const figures = h('span', {}, point ? trendText(point, state !== 'succeeded') : null, otherBody);
    if (state === undefined) {
      api.session(s.id).then((detail) => {
        const a = detail.latest_analysis;
        mount(badge, statusBadge(a?.status, a?.progress));
      }).catch(() => mount(badge, '–'));
    } else if (inFlight(state)) {
      waitForAnalysis(latest.id, (a) => mount(badge, statusBadge(a.status, a.progress)), { signal })
        .then(async () => {
          mount(badge, statusBadge('succeeded'));
          announce(`The analysis of the session ${sessionWhen(s)} finished.`);
          const asked = ++trendRequests;
          const data = await api.trends(patientId);
          // a later request's answer is drawn already: this older one would undo it
          if (signal?.aborted || asked < trendsDrawn) return;
          trendsDrawn = asked;
          const fresh = data.sessions.find((p) => p.session_id === s.id);
          mount(figures, fresh ? trendText(fresh) : null);
          onTrends?.(data); // the charts too
        }, (e) => {
          if (e.name === 'AbortError' || signal?.aborted) return;
          // the job's own failure says so (waitForJob throws its error); a poll that could
          // not reach the service leaves the state unknown, not failed
          const unknown = e instanceof TypeError || e instanceof ApiError;
          mount(badge, unknown ? '–' : statusBadge('failed'));
          if (!unknown) announce(`The analysis of the session ${sessionWhen(s)} failed: ${e.message}`, 'error');
        })
        .catch((e) => announce(`The trends could not be read again: ${e.message}`, 'error'));
    }
    return h('li', { dataset: { session: s.id, recorded: s.recorded_at ? 'yes' : 'no' } },
      h('a', { href: `#/sessions/${s.id}` }, s.recorded_at ? dateTime(s.recorded_at)
        : h('span', { class: 'undated' }, `no recording date (uploaded ${dateTime(s.uploaded_at)})`)),
      ' ', badge,
      h('span', { class: 'muted' }, ` ${s.source_name ?? ''}`),
      h('span', { 'data-testid': 'timeline-afo' }, ` · ${afoText(afoOf.get(s.afo_id), afoSide)}`),
      figures);
  }));
}

export async function patientView(main, patientId, signal) {
  let trends = null;
  let tokenToShow = null;
  let uploadNotice = null;
  let reanalysed = null; // the outcome of "Re-analyse", kept in the record card
  let focusRecord = false;
  let drawn = null; // aborted when the page is drawn again or left: the timeline's polling
  async function render() {
    // The chart module (and uPlot) loads while the data is on its way.
    const [{ trendCharts }, patient, afos, devices, sessionPage, trendData] = await Promise.all([
      import('../charts/trends.js'),
      api.patient(patientId), api.afos(patientId).then(itemsOf), api.devices(patientId).then(itemsOf),
      api.sessions(patientId), api.trends(patientId),
    ]);
    if (signal?.aborted) return; // the page was left while its data loaded
    drawn?.abort();
    const thisDrawing = new AbortController();
    drawn = thisDrawing;
    // aborted with the page too (AbortSignal.any: no listener left behind per drawing)
    const drawingSignal = signal ? AbortSignal.any([signal, thisDrawing.signal]) : thisDrawing.signal;
    const sessions = itemsOf(sessionPage);
    trends?.destroy();
    const reload = (opts = {}) => {
      tokenToShow = opts.newDevice ?? null;
      reanalysed = opts.reanalysed ?? null;
      focusRecord = Boolean(opts.recordSaved || opts.reanalysed);
      render().catch((e) => announce(e.message, 'error'));
    };
    const devicePart = deviceSection(patient, afos, devices, reload);
    if (tokenToShow) mount(devicePart.tokenSlot, tokenNotice(tokenToShow));
    const trendBox = h('div', { class: 'trend-grid' });
    const points = trendData?.sessions ?? [];
    const recordPart = recordSection(patient, sessions, reload, reanalysed);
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
            h('h2', { id: 'sessions-title' }, `Sessions (${sessionPage.total ?? sessions.length})`), sessionsTimeline(sessions, points, afos, patient.afo_side, {
              patientId,
              signal: drawingSignal,
              onTrends: (data) => {
                trends?.destroy();
                mount(trendBox);
                trends = trendCharts(trendBox, data?.sessions ?? []);
                // and whether any session's results are still of another body
                api.sessions(patientId).then((page) => {
                  if (!drawingSignal.aborted) recordPart.refresh(itemsOf(page));
                }).catch(() => {});
              },
            }))),
        h('div', { class: 'column' },
          uploadPanel(patient, devices, (done) => { uploadNotice = done; reload(); }, uploadNotice,
            signal),
          afoSection(patient, afos, reload),
          devicePart.element,
          recordPart.element)));
    trends = trendCharts(trendBox, points);
    if (tokenToShow) devicePart.tokenSlot.querySelector('button')?.focus();
    // after a save of the record: to the notice it raised (else the record's heading), not
    // to the document's body, which the redraw would leave focused
    else if (focusRecord) {
      const target = main.querySelector('[data-testid=reanalyse-all]')
        ?? main.querySelector('#record-title');
      if (target?.id === 'record-title') target.setAttribute('tabindex', '-1');
      target?.focus();
    }
  }
  await render();
  return { destroy: () => { drawn?.abort(); trends?.destroy(); } };
}
