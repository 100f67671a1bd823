// What-if panel: AFO stiffness sweep -> trade-off curves with the recommendation, a slider for
// the proposed stiffness and the current vs proposed gait animated side by side.
import { api, waitForAnalysis } from '../api.js';
import {
  MARKER_STYLE, bandOf, isPeriodic, periodicityNote, spreadOf, tradeoffCharts,
} from '../charts/tradeoff.js';
import { announce, field, h, mount } from '../dom.js';
import { GAIT_METRICS, K_AFO_MAX, num, parseStiffnesses, stiffnessText } from '../format.js';
import { sideBySide } from '../gait/viewer.js';
import { progressBar, reanalyseButton } from './widgets.js';

const DEFAULT_STIFFNESSES = [0, 1, 2, 3, 4, 5, 6, 7, 8.2];

/** `values` with the patient's current stiffness among them (sorted, unique), so the current
 * AFO is always a computed point, not the nearest neighbour of one. */
export function withCurrent(values, currentK) {
  const ok = typeof currentK === 'number' && currentK >= 0 && currentK <= K_AFO_MAX;
  return [...new Set(ok ? [...values, currentK] : values)].sort((a, b) => a - b);
}

/** True when the what-if ran on the model's population defaults, not the patient's fit. */
function usesDefaults(data) {
  if (data.lumped_parameters_basis) return data.lumped_parameters_basis === 'population_defaults';
  return /^model defaults/.test(data.lumped_parameters_source || '');
}
/** How well the recommendations are supported, from the what-if's round trip on synthetic
 * patients whose true model is known (docs/model.md 5.7): no numbers here, they move with
 * each re-run and live in the docs. */
export const OBJECTIVE_EVIDENCE = 'Walking speed is the best-supported objective. In validation '
  + 'on synthetic patients, the symmetry-index recommendations agreed with the true model in a '
  + 'minority of sessions, and predicted changes of swing time and symmetry were less accurate '
  + 'than assuming no change (docs/model.md 5.7): read them as hypotheses.';

/** The API's errors[].message when a session's fit is of another body or AFO side than the
 * patient's record now gives (app.api.service.ANALYSED_FOR_ANOTHER_BODY). */
const ANALYSED_FOR_ANOTHER_BODY = 'analysed for another body or AFO side';

const OBJECTIVES = [
  ['si_step_length', 'Lowest SI of step length'],
  ['si_swing_time', 'Lowest SI of swing time'],
  ['walking_speed', 'Highest walking speed'],
  ['blend', 'Weighted blend of the three'],
];

/** "3.4 Nm/deg", with "(not periodic, E = 12.3)" when the search found no periodic gait
 * (tradeoff.periodicityNote). */
function stiffnessLabel(result) {
  if (!result) return '–';
  const k = `${stiffnessText(result.k_afo)} Nm/deg`;
  const note = periodicityNote({ status: 'incomplete', ...result });
  return note ? `${k} (${note})` : k;
}

function nearest(results, k) {
  if (k === null || k === undefined) return null;
  return results.reduce((best, r) => (Math.abs(r.k_afo - k) < Math.abs(best.k_afo - k) ? r : best));
}

/** The largest lumped-parameter change of a minimally adapted point, else null. */
function parameterChange(result) {
  const a = result?.adaptation;
  return a?.mode === 'minimal' && typeof a.max_abs_change_pct === 'number' ? a.max_abs_change_pct : null;
}

/** A predicted output, with its spread over the periodic states around its gait in
 * brackets where there is one ("19.8 (18.5–22.8)"). */
function predicted(result, metric) {
  const value = num(result?.gait?.[metric.key], metric.digits);
  const band = result ? spreadOf(result, metric.key) : null;
  return band ? `${value} (${num(band[0], metric.digits)}–${num(band[1], metric.digits)})` : value;
}

/** Predicted outputs at the current and the proposed stiffness, beside the session's own
 * (the inverse mode's mean over its feasible cycles), so the model's baseline can be judged. */
function comparisonTable(current, proposed, sessionGait, calibrated) {
  const rows = GAIT_METRICS.filter((m) => m.key !== 'energy_j').map((m) => h('tr', {},
    h('th', { scope: 'row' }, `${m.label} (${m.unit})`),
    sessionGait ? h('td', {}, num(sessionGait[m.key]?.mean, m.digits)) : null,
    h('td', {}, predicted(current, m)),
    h('td', {}, predicted(proposed, m))));
  if (parameterChange(current) !== null || parameterChange(proposed) !== null) {
    rows.push(h('tr', { 'data-testid': 'whatif-parameter-change' },
      h('th', { scope: 'row' }, `Largest lumped-parameter change from the ${calibrated ? 'calibrated' : 'fitted'} set (%)`),
      sessionGait ? h('td', {}, '–') : null,
      h('td', {}, num(parameterChange(current), 0)),
      h('td', {}, num(parameterChange(proposed), 0))));
  }
  return h('table', { class: 'data compact', 'data-testid': 'whatif-compare' },
    h('caption', {}, sessionGait
      ? "Gait outputs: this session (the inverse mode's mean) and the model's prediction"
      : 'Predicted gait outputs',
    [current, proposed].some((r) => r && GAIT_METRICS.some((m) => spreadOf(r, m.key)))
      ? h('span', { class: 'muted', 'data-testid': 'whatif-spread-note' }, ' · in brackets: '
        + 'the middle 90 % of the periodic states (E ≤ 3) around each gait') : null),
    h('thead', {}, h('tr', {}, h('th', { scope: 'col' }, 'Output'),
      sessionGait ? h('th', { scope: 'col' }, 'This session') : null,
      h('th', { scope: 'col' }, `Current ${stiffnessLabel(current)}`),
      h('th', { scope: 'col' }, `Proposed ${stiffnessLabel(proposed)}`))),
    h('tbody', {}, rows));
}

/** Whether the points started from the what-if's calibration: only from a periodic one (the
 * server's rule, app.analysis.whatif.calibration_used). */
export function calibrationUsed(cal, used = undefined) {
  if (typeof used === 'boolean') return Boolean(cal) && used; // as the server stored it
  return Boolean(cal) && cal.periodic === true;
}

/** Where the lumped parameters came from, and how far the minimal adaptation moved them. */
function parametersNote(data, results) {
  const parts = [];
  if (data.lumped_parameters_source) parts.push(`Lumped parameters: ${data.lumped_parameters_source}`);
  const cal = data.calibration;
  const calibrated = calibrationUsed(cal, data.calibration_used);
  if (calibrated) {
    parts.push(`calibrated to this session's IMU at ${stiffnessText(cal.k_afo)} Nm/deg `
      + `(periodic, parameters changed by up to ${num(cal.max_abs_change_pct, 0)} %)`);
  } else if (cal) {
    // app.analysis.whatif.calibration_used: a calibration that found no periodic gait is not used
    parts.push(`the calibration to this session's IMU at ${stiffnessText(cal.k_afo)} Nm/deg `
      + 'found no periodic gait ('
      + (typeof cal.global_error === 'number' ? `smallest E ${num(cal.global_error, 1)}` : 'no cycle completed')
      + '), so it was not used: the points start from the fitted set');
  }
  if (data.adaptation === 'minimal') {
    const changes = results.map((r) => r.adaptation?.max_abs_change_pct)
      .filter((c) => typeof c === 'number');
    const most = changes.length ? Math.max(...changes) : null;
    const from = calibrated ? 'the calibrated set' : 'the fitted set';
    parts.push('at each stiffness adapted to the nearest periodic gait'
      + (most === null ? '' : ` (changed by up to ${num(most, 0)} % from ${from})`));
  }
  return parts.length ? h('p', { class: 'muted', 'data-testid': 'whatif-parameters' }, `${parts.join('; ')}.`) : null;
}

function hasTrajectory(result) {
  return result?.status === 'complete' && result.trajectory?.t_s?.length > 1;
}

/** "2.05, 3.075 Nm/deg": stiffnesses as the server's reasons name them. */
function stiffnessList(ks) {
  return `${ks.map(stiffnessText).join(', ')} Nm/deg`;
}

/** Why a recommendation is not decisive (app.analysis.whatif._separation): the stiffnesses
 * whose gaits overlap it on the objective (whiskers on the curves, the other periodic gaits'
 * too), and any stiffness where another periodic gait the cross-check found is better. */
function notDecisive(recommendation, others) {
  const overlap = recommendation.comparable_k_afo || [];
  const better = recommendation.better_k_afo || [];
  const parts = [];
  if (better.length) {
    parts.push(`another periodic gait the model can walk at ${stiffnessList(better)} is better on this `
      + 'objective than the recommended stiffness (listed below; which gait the patient would '
      + 'walk, the model cannot say)');
  }
  if (overlap.length) {
    parts.push('within the model\'s periodicity tolerance its gaits at '
      + `${stiffnessList([recommendation.k_afo, ...overlap])} overlap on this objective (whiskers on the `
      + `curves${others ? ', grey for the other periodic gaits' : ''})`);
  }
  return h('span', { class: 'warning', 'data-testid': 'recommendation-not-decisive' },
    ` · Not decisive: ${parts.join('; ') || 'see the reason'}.`);
}

/** The recommendation line: the choice and how many periodic candidates it was made from, or
 * why there is none. The rule is the server's (app.analysis.whatif.recommend: at least two
 * periodic gaits to choose between); its reason is shown as given. */
function recommendationLine(recommendation, results, hasRecommendation, nPeriodic, defaults,
  others = false) {
  const of = `${nPeriodic} of ${results.length} stiffnesses gave a periodic gait`;
  if (!hasRecommendation) {
    return h('p', { class: 'recommendation', 'data-testid': 'recommendation' },
      h('strong', {}, 'No stiffness recommended'),
      h('span', {}, ` · ${recommendation.reason || `${of}.`}`),
      nPeriodic < results.length
        ? h('span', { class: 'muted' }, ' Points without a periodic gait (hollow markers) are '
          + 'the model\'s best guess, not a prediction to choose from.') : null);
  }
  return h('p', { class: 'recommendation', 'data-testid': 'recommendation' },
    h('strong', {}, `Recommended stiffness: ${stiffnessText(recommendation.k_afo)} Nm/deg`
      + (defaults ? ' for a subject of this size (population defaults)' : '')),
    recommendation.objective ? ` (objective: ${recommendation.objective.replace(/_/g, ' ')})` : '',
    h('span', { 'data-testid': 'recommendation-candidates' },
      ` · chosen from ${nPeriodic} periodic candidates (${of})`),
    recommendation.decisive === false ? notDecisive(recommendation, others) : null,
    recommendation.reason ? h('span', { class: 'muted' }, ` · ${recommendation.reason}`) : null);
}

/** Under each objective, what the model would choose and whether it can decide it
 * (app.analysis.whatif.by_objective: the periodic gaits' spreads do not overlap); nothing for
 * an analysis from before it was stored. */
function objectivesNote(data) {
  const summary = data.by_objective;
  if (!summary) return null;
  const verdict = (s) => {
    if (s.k_afo === null || s.k_afo === undefined) return 'no recommendation';
    const k = `${stiffnessText(s.k_afo)} Nm/deg`;
    if (s.decisive === true) return `${k}, decisive`;
    if (s.decisive === false) {
      const why = [];
      if ((s.comparable_k_afo || []).length) why.push(`overlaps ${stiffnessList(s.comparable_k_afo)}`);
      if ((s.better_k_afo || []).length) {
        why.push(`another gait better at ${stiffnessList(s.better_k_afo)}`);
      }
      return `${k}, not decisive (${why.join('; ')})`;
    }
    return `${k}, decisiveness not known`;
  };
  return h('p', { class: 'muted', 'data-testid': 'whatif-by-objective' },
    'What the model can decide here: ',
    ...OBJECTIVES.filter(([key]) => summary[key]).flatMap(([key, label], i) => [
      i ? ' · ' : '', h('span', { 'data-objective': key }, `${label}: ${verdict(summary[key])}`)]),
    '.');
}

/** Other periodic gaits the sweep's cross-check found (app.analysis.whatif.alternative_gaits):
 * the model can walk two gaits at one stiffness, and the curves show one of them; or it says
 * that the check did not run (a patient's what-if adapts the parameters per stiffness). */
function alternativesNote(data) {
  const alternatives = data.alternative_gaits || [];
  if (!alternatives.length) {
    return data.cross_check && data.cross_check.checked === false
      ? h('p', { class: 'muted', 'data-testid': 'whatif-cross-check' },
        `Other periodic gaits at these stiffnesses: ${data.cross_check.reason}.`)
      : null;
  }
  const stiffness = (k) => `${stiffnessText(k)} Nm/deg`;
  // each other gait's spread (search.periodic_spread, probed as a point's), where measured
  const within = (o, key, digits) => {
    const band = bandOf(o, key);
    return band ? ` [${num(band[0], digits)}-${num(band[1], digits)}]` : '';
  };
  return h('div', { class: 'notice', role: 'note', 'data-testid': 'whatif-alternatives' },
    h('strong', {}, 'The model also has other periodic gaits. '),
    'Searched from a neighbouring stiffness\'s gait, these stiffnesses have a periodic gait '
    + 'besides the one plotted: ',
    h('ul', {}, alternatives.map((o) => h('li', {},
      `${stiffness(o.k_afo)}: SI step ${num(o.gait.si_step_length_pct, 1)} %`
      + `${within(o, 'si_step_length_pct', 1)}, SI swing `
      + `${num(o.gait.si_swing_time_pct, 1)} %${within(o, 'si_swing_time_pct', 1)}, `
      + `${num(o.gait.walking_speed_m_s, 2)} m/s${within(o, 'walking_speed_m_s', 2)} `
      + `(global error ${num(o.global_error, 2)})`
      + (o.point_periodic === false ? ' — where the point\'s own search found none' : '')))),
    'Which one the patient would walk, the model cannot say; whether a recommendation is '
    + 'decisive weighs them too.');
}

function resultsView(slot, data, currentK, sessionGait) {
  const results = [...data.results].sort((a, b) => a.k_afo - b.k_afo);
  const recommendation = data.recommendation || {};
  const current = nearest(results, currentK);
  const nPeriodic = results.filter(isPeriodic).length;
  const hasRecommendation = recommendation.k_afo !== null && recommendation.k_afo !== undefined;
  const defaults = usesDefaults(data);
  const recommended = (hasRecommendation && nearest(results, recommendation.k_afo)) || current || results[0];
  const slider = h('input', {
    type: 'range', min: 0, max: results.length - 1, step: 1,
    value: results.indexOf(recommended),
  });
  const sliderText = h('output', { class: 'slider-value' });
  const chartsBox = h('div', { class: 'tradeoff-grid' });
  const compareSlot = h('div');
  const tableSlot = h('div');
  let compare = null;
  const legend = h('ul', { class: 'marker-legend', 'data-testid': 'tradeoff-legend' },
    Object.entries(MARKER_STYLE).filter(([name]) => name !== 'recommended' || hasRecommendation)
      .map(([, s]) => h('li', {},
        h('span', { class: 'line-swatch', style: { borderTop: `3px ${s.dash.length ? 'dashed' : 'solid'} ${s.colour}` } }), s.label)),
    h('li', {}, h('span', { class: 'point-swatch filled' }), 'periodic gait'),
    nPeriodic < results.length
      ? h('li', { 'data-testid': 'legend-not-periodic' }, h('span', { class: 'point-swatch hollow' }),
        'no periodic gait found: the model\'s best guess') : null,
    (data.alternative_gaits || []).length
      ? h('li', { 'data-testid': 'legend-other-gait' }, h('span', { class: 'point-swatch other' }),
        'another periodic gait at that stiffness (see the note above)') : null,
    results.some((r) => GAIT_METRICS.some((m) => spreadOf(r, m.key)))
      ? h('li', { 'data-testid': 'legend-spread' }, h('span', { class: 'whisker-swatch' }),
        'whisker: the middle 90 % of the periodic states (E ≤ 3) around the gait; '
        + 'differences inside it the model cannot make') : null);
  mount(slot,
    defaults ? defaultsWarning() : null,
    recommendationLine(recommendation, results, hasRecommendation, nPeriodic, defaults,
      (data.alternative_gaits || []).length > 0),
    objectivesNote(data),
    alternativesNote(data),
    parametersNote(data, results),
    legend, chartsBox,
    h('div', { class: 'slider-row' }, field('Proposed AFO stiffness', slider), sliderText),
    tableSlot, compareSlot);
  const charts = tradeoffCharts(chartsBox, results, {
    recommended: hasRecommendation ? recommendation.k_afo : null,
    current: currentK ?? null,
    proposed: recommended.k_afo,
  }, data.alternative_gaits || []);
  function update() {
    const proposed = results[Number(slider.value)];
    const label = stiffnessLabel(proposed);
    sliderText.textContent = label;
    slider.setAttribute('aria-valuetext', label);
    charts.setMarkers({ proposed: proposed.k_afo });
    mount(tableSlot, comparisonTable(current, proposed, sessionGait, calibrationUsed(data.calibration, data.calibration_used)));
    compare?.destroy();
    compare = null;
    if (hasTrajectory(current) && hasTrajectory(proposed)) {
      // the titles say "not periodic, E = ..." too: such a gait is the search's best guess
      compare = sideBySide(
        { payload: current, title: `Current ${stiffnessLabel(current)}` },
        { payload: proposed, title: `Proposed ${stiffnessLabel(proposed)}` });
      mount(compareSlot, compare.root);
    } else {
      mount(compareSlot, h('p', { class: 'muted' },
        'No animation: the model found no complete cycle for one of the two stiffnesses.'));
    }
  }
  slider.addEventListener('input', update);
  update();
  return { destroy: () => { compare?.destroy(); charts.destroy(); } };
}

function defaultsWarning() {
  return h('div', { class: 'notice', role: 'note', 'data-testid': 'whatif-defaults-warning' },
    h('strong', {}, 'Population defaults, not this patient\'s fit. '),
    'This session has no feasible cycle, so these predictions use the model\'s default lumped '
    + 'parameters (calibrated on one subject and scaled to this patient\'s mass and leg '
    + 'length), not parameters fitted to '
    + 'the patient\'s gait. Treat them as illustrative, not as a recommendation for this patient.');
}

/** The panel for one session; returns {element, destroy}. `afo`: the AFO worn in the session
 * (its stiffness is the "current" one); `signal` aborts when the page is left. */
export function whatifPanel({ patient, session, summary, afo = null, signal = undefined }) {
  const currentK = typeof afo?.stiffness_nm_per_deg === 'number' ? afo.stiffness_nm_per_deg : null;
  const noFit = summary && summary.n_feasible === 0;
  // set when the API refused the session's fit as one of another body or AFO side than the
  // patient's record now gives (app.api.service.ANALYSED_FOR_ANOTHER_BODY): the clinician may
  // then run on the population defaults instead
  let defaultsAsked = false;
  const values = h('input', {
    name: 'stiffnesses', value: withCurrent(DEFAULT_STIFFNESSES, currentK).join(', '), inputmode: 'decimal',
  });
  const error = h('p', { class: 'form-error', role: 'alert' });
  const objective = h('select', { name: 'objective' },
    OBJECTIVES.map(([value, text]) => h('option', { value }, text)));
  const run = h('button', { type: 'submit', class: 'primary' }, 'Run what-if');
  const progressSlot = h('div');
  const resultSlot = h('div', { class: 'whatif-results' });
  let view = null;
  const controller = new AbortController();
  signal?.addEventListener('abort', () => controller.abort(), { once: true });
  const hint = `Comma-separated, 0–${K_AFO_MAX}; the clinical range is 0–8.2.`
    + (currentK === null ? ''
      : currentK > K_AFO_MAX
        ? ` The current ${num(currentK, 1)} Nm/deg is outside the model's range (0–${K_AFO_MAX}) and cannot be predicted.`
        : ` The current ${num(currentK, 1)} Nm/deg is always included.`);
  // the choices after a refusal: beside the alert, not inside it (read once, as buttons)
  const choices = h('div', { class: 'whatif-choices' });
  const form = h('form', { class: 'inline-form no-print', 'aria-label': 'What-if sweep' },
    field('AFO stiffnesses (Nm/deg)', values, hint),
    field('Recommend by', objective, OBJECTIVE_EVIDENCE), run, error, choices);
  form.addEventListener('submit', async (event) => {
    event.preventDefault();
    error.textContent = '';
    mount(choices);
    let stiffnesses;
    try { stiffnesses = withCurrent(parseStiffnesses(values.value), currentK); } catch (e) {
      error.textContent = e.message;
      values.focus();
      return;
    }
    run.disabled = true;
    let refused = false;
    const bar = progressBar('What-if progress');
    mount(progressSlot, bar.element);
    try {
      const started = await api.startWhatif(patient.id,
        { stiffnesses_nm_per_deg: stiffnesses, objective: objective.value, session_id: session.id,
          // no feasible cycle to fit: ask for the model's defaults explicitly (the API refuses
          // a session without fitted parameters rather than fall back silently)
          ...(noFit || defaultsAsked ? { lumped_parameters_basis: 'population_defaults' } : {}) });
      await waitForAnalysis(started.analysis_id, (a) => bar.update(a),
        { signal: controller.signal });
      const data = await api.whatif(started.analysis_id);
      if (controller.signal.aborted) return;
      view?.destroy();
      view = resultsView(resultSlot, data, currentK, summary?.gait);
      announce('What-if finished.');
    } catch (e) {
      if (e.name === 'AbortError' || controller.signal.aborted) return; // the page was left
      error.textContent = e.message;
      if (e.status === 422 && (e.body?.errors || []).some((x) => x.field === 'session_id'
          && x.message === ANALYSED_FOR_ANOTHER_BODY)) {
        const instead = h('button', { type: 'button', 'data-testid': 'whatif-use-defaults' },
          'Run on population defaults instead');
        instead.addEventListener('click', () => {
          defaultsAsked = true;
          form.requestSubmit();
        });
        mount(choices, instead, ' ', reanalyseButton(session.id, 'Re-analyse the session for the current record'));
        refused = true;
      }
    } finally {
      run.disabled = false;
      // focus back where the clinician acts next (a disabled button lost it to the page)
      if (refused) choices.querySelector('button')?.focus();
    }
  });
  const element = h('section', { class: 'card whatif', 'aria-labelledby': 'whatif-title' },
    h('h2', { id: 'whatif-title' }, 'What-if: AFO stiffness'),
    noFit
      ? h('p', { class: 'muted no-print' }, 'Predicts gait for each stiffness from the model\'s '
        + 'population-default lumped parameters, scaled to the patient\'s mass and leg length: '
        + 'this session has no feasible cycle to fit the '
        + 'patient\'s own (seed Section 5.1.1).')
      : h('p', { class: 'muted no-print' }, 'Predicts this patient\'s gait for each stiffness from the ' +
        'session\'s estimated lumped parameters (seed Section 5.1.1).'),
    session.analysed_for_another_body && !noFit
      ? h('p', { class: 'notice no-print', 'data-testid': 'whatif-other-body' },
        'This session\'s lumped parameters were fitted for another body or AFO side than the '
        + 'record now gives: analyse it again first (above), or run on the population defaults.')
      : null,
    form, progressSlot, resultSlot);
  return { element, destroy: () => { controller.abort(); view?.destroy(); } };
}
