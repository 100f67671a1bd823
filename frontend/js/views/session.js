// Session page: summary cards, per-cycle table, animated gait with joint-angle curves,
// what-if panel, CSV export and the printable report.
import { api, itemsOf, waitForAnalysis } from '../api.js';
import { download, sessionCsv, worstResidualRatio } from '../csv.js';
import { announce, announceNext, field, h, mount, redrawPage } from '../dom.js';
import { FEW_CYCLES, GAIT_METRICS, afoText, dateTime, differenceText, meanSd, nText, num } from '../format.js';
import { gaitViewer } from '../gait/viewer.js';
import { sortableTable } from './sortable.js';
import { whatifPanel } from './whatif.js';
import { card, inFlight, progressBar, reanalyseButton, statusBadge } from './widgets.js';

const CARD_METRICS = ['walking_speed_m_s', 'si_step_length_pct', 'si_swing_time_pct',
  'step_length_left_m', 'step_length_right_m', 'swing_time_left_s', 'swing_time_right_s'];

/** What determines a metric (summary.basis): measured by the IMU, pinned by its constraints,
 * or the model's estimate; older summaries have no basis. */
const BASIS_LABELS = {
  measured: 'measured by the IMU',
  constrained: 'constrained by the IMU',
  model: 'model estimate',
};

function summaryCards(summary) {
  const metrics = GAIT_METRICS.filter((m) => CARD_METRICS.includes(m.key));
  const detail = (key) => {
    const basis = summary.basis?.[key];
    // how many feasible cycles the mean is over; flagged when too few for a reliable mean
    const n = summary.gait?.[key]?.n ?? summary.n_feasible;
    const few = typeof n === 'number' && n < FEW_CYCLES;
    const count = typeof n === 'number'
      ? h('span', { class: few ? 'low-n' : '', 'data-testid': 'card-n', dataset: { n } }, nText(n)) : null;
    const what = n === 1 ? 'mean' : 'mean ± SD';
    return [
      BASIS_LABELS[basis]
        ? h('span', { title: summary.basis_notes?.[basis] || '', 'data-basis': basis },
          `${what} · ${BASIS_LABELS[basis]}`)
        : what,
      count ? ' · ' : null, count,
    ];
  };
  return h('div', { class: 'cards', 'data-testid': 'summary-cards' },
    card('Feasible cycles', `${summary.n_feasible} / ${summary.n_cycles}`,
      summary.n_excluded ? `${summary.n_excluded} infeasible, excluded` : 'all cycles feasible', 'card-feasible'),
    metrics.map((m) => card(`${m.label} (${m.unit})`, meanSd(summary.gait?.[m.key], m.digits),
      detail(m.key), `card-${m.key}`)));
}

function cycleTable(cycles, onView) {
  const metric = (key) => GAIT_METRICS.find((m) => m.key === key);
  const gaitColumn = (key) => ({
    key, label: `${metric(key).label} (${metric(key).unit})`,
    value: (c) => c.gait?.[key] ?? null,
    render: (c) => num(c.gait?.[key], metric(key).digits),
  });
  const columns = [
    { key: 'index', label: 'Cycle', value: (c) => c.index },
    {
      key: 'feasible', label: 'Fit', value: (c) => (c.feasible ? 0 : 1),
      render: (c) => (c.feasible ? h('span', { class: 'badge succeeded' }, 'feasible')
        : h('span', { class: 'badge failed', title: c.message || '' }, 'infeasible')),
    },
    ...['step_length_left_m', 'step_length_right_m', 'swing_time_left_s', 'swing_time_right_s',
      'walking_speed_m_s', 'si_step_length_pct', 'si_swing_time_pct'].map(gaitColumn),
    {
      key: 'residual', label: 'Worst residual / tol.', value: worstResidualRatio,
      render: (c) => h('span', { title: residualText(c) }, num(worstResidualRatio(c), 2)),
    },
    {
      key: 'view', label: 'Animation', value: (c) => c.index,
      render: (c) => h('button', {
        type: 'button', class: 'small', onClick: () => onView(c.index),
        'aria-label': `Show cycle ${c.index} in the animation`,
      }, 'Show'),
    },
  ];
  return sortableTable(cycles, columns, {
    caption: 'Per-cycle results (infeasible cycles are excluded from the summary)',
    rowClass: (c) => (c.feasible ? '' : 'infeasible'),
    rowAttrs: (c) => ({ 'data-cycle': c.index, 'data-feasible': String(Boolean(c.feasible)) }),
  });
}

/** Above the animation of an infeasible cycle: what the figure is, and why it is not the
 * cycle's fit (null for a feasible cycle). */
function infeasibleNote(cycle) {
  if (!cycle || cycle.feasible) return null;
  return h('p', { class: 'notice', role: 'note', 'data-testid': 'cycle-infeasible' },
    h('strong', {}, `Cycle ${cycle.index}: infeasible fit`),
    ` (${cycle.message || 'the constraints were not met'}). The animation is the model's closest `
    + "gait for this cycle, not a fit to the measured one; the cycle is excluded from the summary.");
}

function residualText(cycle) {
  return Object.entries(cycle.constraint_residuals || {})
    .map(([k, v]) => `${k}: ${num(v, 3)} (tol ${num(cycle.tolerances?.[k], 3)})`).join('\n');
}

/** "Analysed for: male · 1.78 m · 68.4 kg · AFO left · model …": the body the results shown
 * were computed for (their analysis's parameters), for the printed report. */
function analysedForText(analysis) {
  if (!analysis) return null; // results of an earlier analysis than the latest: see the notice
  const p = analysis.parameters ?? {};
  const b = p.subject ?? {};
  const parts = [b.sex, b.stature_m != null ? `${num(b.stature_m, 2)} m` : null,
    b.mass_kg != null ? `${num(b.mass_kg, 1)} kg` : null, p.afo_side ? `AFO ${p.afo_side}` : null,
    analysis.model_version ? `model ${analysis.model_version}` : null,
    analysis.finished_at ? `analysed ${dateTime(analysis.finished_at)}` : null].filter(Boolean);
  return parts.length ? `Analysed for: ${parts.join(' · ')}` : null;
}

function reportHeader(session, patient, afo, analysedFor) {
  const body = analysedForText(analysedFor);
  return h('div', { class: 'print-only report-head' },
    h('h1', {}, `Gait session report · ${patient?.display_name ?? ''}`),
    h('p', {}, `MRN ${patient?.mrn ?? '–'} · recorded ${recordedText(session)}` +
      ` · file ${session.source_name ?? ''} · sha256 ${String(session.sha256 ?? '').slice(0, 12)}`),
    h('p', { 'data-testid': 'report-afo' }, `AFO worn: ${afoText(afo, patient?.afo_side)}`),
    body ? h('p', { 'data-testid': 'report-body' }, body) : null,
    h('p', {}, `Printed ${dateTime(new Date().toISOString())} by afogait. Model predictions from the IMU ` +
      'inverse mode; infeasible cycles excluded.'));
}

/** The model build that computed the results shown (their summary's provenance; the latest
 * analysis may be a later one that failed or is still running). */
function resultsModel(results, session) {
  const versions = results.summary?.provenance?.model_versions;
  return Array.isArray(versions) && versions.length ? versions.join(', ')
    : (session.latest_analysis?.model_version ?? '');
}

/** The recording date, or says there is none (the upload date is not the recording's). */
function recordedText(session) {
  return session.recorded_at ? dateTime(session.recorded_at)
    : `no recording date (uploaded ${dateTime(session.uploaded_at)})`;
}

/** Above the results: that they were computed for another body or AFO side than the
 * patient's record now gives (session.analysed_for_another_body), or that the latest analysis
 * failed, with a button that analyses the session again; null otherwise. */
function reanalysisNotice(session, hasResults) {
  const differs = session.analysed_for_another_body;
  const latest = session.latest_analysis;
  const failed = latest?.status === 'failed';
  if (!differs && !failed) return null;
  const parts = [];
  if (failed) {
    parts.push(h('strong', {}, 'The latest analysis failed'), `: ${latest.error || 'no reason given'}. `,
      hasResults ? 'The results below are of the analysis before it. ' : '');
  }
  if (differs) {
    parts.push(h('strong', {}, 'Analysed for another body or AFO side'),
      ` than the patient's record now gives (${differenceText(differs)}): the fitted lumped `
      + 'parameters and the predicted gait below were computed for the earlier values. ');
  }
  // offered unless the API says it would repeat the latest analysis (its failure on the
  // file); an older service without the field: offered
  const offered = session.reanalysis_reason !== null;
  if (!offered) {
    parts.push('Analysing the session again for the record as it is would fail the same way '
      + '(the failure is in the file); a new upload, or a corrected record, is needed.');
  }
  // printed with the report (its button is not): a printout must carry the caveat too
  return h('p', { class: 'notice', role: failed && !hasResults ? 'alert' : 'note', 'data-testid': 'reanalysis-notice' },
    ...parts, offered
      ? reanalyseButton(session.id, differs ? 'Re-analyse for the current record' : 'Analyse again')
      : null);
}

/** While the session is analysed again: its progress above the earlier results, and the
 * page drawn again with the new ones when it ends (or with the failure's notice). */
function followReanalysis(slot, analysis, signal) {
  const bar = progressBar('Re-analysis progress');
  mount(slot, h('strong', {}, 'Being analysed again. '),
    'The results below are of the earlier analysis until the new one ends.', bar.element);
  waitForAnalysis(analysis.id, (a) => bar.update(a), { signal })
    .then(() => announceNext('The analysis finished; the results below are the new ones.'),
      (e) => {
        if (e.name !== 'AbortError') announceNext(`The new analysis failed: ${e.message}`);
      })
    .then(() => {
      if (!signal?.aborted) redrawPage();
    });
}

export async function sessionView(main, sessionId, signal) {
  const cleanups = [];
  let session = await api.session(sessionId);
  if (signal?.aborted) return null;
  const analysis = session.latest_analysis;
  const pending = analysis && inFlight(analysis.status);
  // a first analysis: nothing to show until it ends; a re-analysis: the earlier results are
  // shown meanwhile (session.summary is the newest succeeded one's), with its progress above
  const reanalysing = pending && session.summary != null;
  if (pending && !reanalysing) {
    const bar = progressBar('Analysis progress');
    mount(main, h('h1', {}, 'Session'), h('p', {}, 'The analysis is still running.'), bar.element);
    try {
      await waitForAnalysis(analysis.id, (a) => bar.update(a), { signal });
      announce('The analysis finished; the results below are the new ones.');
    } catch (e) {
      if (e.name === 'AbortError') return null; // the user left the page
      announce(e.message, 'error');
    }
    session = await api.session(sessionId);
  }
  const [patient, results, afos] = await Promise.all([
    api.patient(session.patient_id).catch(() => null),
    // the newest succeeded analysis's, also when a later one failed (409: there is none)
    session.latest_analysis ? api.results(sessionId).catch((e) => {
      if (e.status === 409) return null;
      throw e;
    }) : null,
    api.afos(session.patient_id).then(itemsOf).catch(() => null),
  ]);
  if (signal?.aborted) return null;
  // The AFO worn in this session (each session belongs to a device and its AFO).
  const afo = afos?.find((a) => a.id === session.afo_id) ?? null;
  const head = [
    h('nav', { class: 'crumbs', 'aria-label': 'Breadcrumb' },
      h('a', { href: '#/patients' }, 'Patients'), ' / ',
      h('a', { href: `#/patients/${session.patient_id}` }, patient?.display_name ?? 'Patient'), ' / session'),
    h('div', { class: 'page-head' },
      h('h1', {}, `Session ${session.recorded_at ? dateTime(session.recorded_at) : '(no recording date)'}`),
      statusBadge(session.latest_analysis?.status),
      h('p', { 'data-testid': 'session-afo' }, h('strong', {}, 'AFO worn: '), afoText(afo, patient?.afo_side))),
  ];
  if (!results) {
    const notice = reanalysisNotice(session, false);
    mount(main, head, notice ?? h('p', { role: 'alert' },
      session.latest_analysis?.error || 'This session has no finished analysis.'));
    return { destroy: () => cleanups.forEach((f) => f()) };
  }
  // the analysis the results shown are of: the latest when it succeeded, else (a re-analysis
  // failed) the newest succeeded one's analysis is not in the detail: its body is not known here
  const analysedFor = session.latest_analysis?.status === 'succeeded' ? session.latest_analysis : null;
  const cycles = results.cycles || [];
  const progressSlot = h('div', { class: 'notice no-print', role: 'status', 'data-testid': 'reanalysis-progress' });
  const viewerSlot = h('div', { class: 'viewer-slot' });
  const cycleSelect = h('select', { name: 'cycle' }, cycles.map((c) => h('option', { value: c.index },
    `Cycle ${c.index}${c.feasible ? '' : ' (infeasible)'}`)));
  let viewer = null;
  async function showCycle(index) {
    cycleSelect.value = String(index);
    mount(viewerSlot, h('p', { class: 'loading' }, `Loading cycle ${index}…`));
    try {
      const payload = await api.trajectory(sessionId, index);
      viewer?.destroy();
      viewer = null;
      if (!payload.trajectory?.t_s?.length || !payload.anthropometry) {
        mount(viewerSlot, h('p', { class: 'notice', 'data-testid': 'no-trajectory' },
          `Cycle ${index}: no predicted gait to animate (the model's cycle did not complete ` +
          'for the fitted parameters).'));
        return;
      }
      viewer = gaitViewer(payload, { title: `Cycle ${index} predicted gait` });
      mount(viewerSlot, infeasibleNote(cycles.find((c) => c.index === index)), viewer.root);
    } catch (e) {
      mount(viewerSlot, h('p', { class: 'form-error' }, `Cycle ${index}: ${e.message}`));
    }
  }
  cleanups.push(() => viewer?.destroy());
  cycleSelect.addEventListener('change', () => showCycle(Number(cycleSelect.value)));
  const stamp = dateTime(session.recorded_at || session.uploaded_at).replace(/[ :]/g, '-');
  const exportButton = h('button', {
    type: 'button', onClick: () => {
      download(`afogait-session-${patient?.mrn ?? 'patient'}-${stamp}.csv`, sessionCsv(results));
      announce('CSV exported.');
    },
  }, 'Export CSV');
  const printButton = h('button', { type: 'button', onClick: () => window.print() }, 'Print report');
  const whatif = whatifPanel({ patient, session, summary: results.summary, afo, signal });
  cleanups.push(() => whatif.destroy());
  mount(main,
    reportHeader(session, patient, afo, analysedFor),
    head,
    reanalysing ? progressSlot : reanalysisNotice(session, true),
    h('p', { class: 'muted no-print' }, `File ${session.source_name} · recorded ${recordedText(session)} · uploaded ${dateTime(session.uploaded_at)}` +
      ` · model ${resultsModel(results, session)}`),
    h('div', { class: 'toolbar no-print' }, exportButton, printButton),
    h('section', { 'aria-labelledby': 'summary-title' },
      h('h2', { id: 'summary-title' }, 'Session summary'), summaryCards(results.summary || {})),
    h('section', { class: 'card', 'aria-labelledby': 'anim-title' },
      h('div', { class: 'section-head' }, h('h2', { id: 'anim-title' }, 'Predicted gait'),
        h('div', { class: 'no-print' }, field('Cycle', cycleSelect))),
      viewerSlot),
    h('section', { class: 'card', 'aria-labelledby': 'cycles-title' },
      h('h2', { id: 'cycles-title' }, `Cycles (${cycles.length})`),
      cycleTable(cycles, (index) => {
        showCycle(index);
        viewerSlot.scrollIntoView({ block: 'nearest' });
      })),
    whatif.element);
  if (reanalysing) followReanalysis(progressSlot, analysis, signal);
  const first = cycles.find((c) => c.feasible) ?? cycles[0];
  if (first) await showCycle(first.index);
  if (signal?.aborted) {
    cleanups.forEach((f) => f());
    return null;
  }
  return { destroy: () => cleanups.forEach((f) => f()) };
}
