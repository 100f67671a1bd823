// Trend plots over a patient's sessions: SI of step length and of swing time (with the seed's
// normal bands) and walking speed.
import { h } from '../dom.js';
import { NORMAL_BANDS, nText, num } from '../format.js';
import { axis, horizontalBandPlugin, makeChart } from './base.js';

const TRENDS = [
  { key: 'si_step_length_pct', title: 'SI step length (%)', band: NORMAL_BANDS.si_step_length_pct },
  { key: 'si_swing_time_pct', title: 'SI swing time (%)', band: NORMAL_BANDS.si_swing_time_pct },
  { key: 'walking_speed_m_s', title: 'Walking speed (m/s)' },
];

const DAY = 86400;
/** Session dates: ticks a day apart at least, labelled as dates (sessions are per day). */
const DATE_AXIS = {
  incrs: [DAY, 2 * DAY, 7 * DAY, 14 * DAY, 30 * DAY, 91 * DAY, 182 * DAY, 365 * DAY],
  values: (u, ticks) => ticks.map((t) => {
    const d = new Date(t * 1000);
    return `${d.getFullYear()}-${String(d.getMonth() + 1).padStart(2, '0')}-${String(d.getDate()).padStart(2, '0')}`;
  }),
  space: 80,
};

/** Value of a metric in one trend point: flat, or {mean} or under `gait`. */
export function metricValue(point, key) {
  const raw = point[key] ?? point.gait?.[key] ?? point.summary?.gait?.[key];
  if (raw === null || raw === undefined) return null;
  return typeof raw === 'object' ? (raw.mean ?? null) : raw;
}

/** Seconds since the epoch of a trend point's recording date; NaN without one (the API says
 * `recorded_at: null` then, and its `date` is the upload's, not when the patient walked). */
export function pointTime(point) {
  if (point.recorded_at === null) return NaN;
  const iso = point.recorded_at || point.date || point.uploaded_at;
  return new Date(iso).getTime() / 1000;
}

/** The SD of a metric in a trend point (flat `key_sd`, or {sd}), or null. */
function metricSd(point, key) {
  const sd = point[`${key}_sd`] ?? point.gait?.[key]?.sd;
  return typeof sd === 'number' ? sd : null;
}

/** The legend's text for the point under the cursor: mean ± SD and n. */
function pointText(point, key, digits) {
  const mean = metricValue(point, key);
  if (mean === null) return '–';
  const sd = metricSd(point, key);
  const n = nText(point.n_feasible);
  return `${num(mean, digits)}${sd === null ? '' : ` ± ${num(sd, digits)}`}${n ? ` (${n})` : ''}`;
}

/** Draw the trend charts in `container`; returns {destroy()}. */
export function trendCharts(container, points) {
  const sorted = [...points].filter((p) => Number.isFinite(pointTime(p)))
    .sort((a, b) => pointTime(a) - pointTime(b));
  const undated = points.length - sorted.length;
  if (undated) {
    container.append(h('p', { class: 'muted', 'data-testid': 'trends-undated' },
      `${undated} analysed session${undated === 1 ? '' : 's'} without a recording date not ` +
      'plotted (no date to place them at; listed under Sessions).'));
  }
  const xs = sorted.map(pointTime);
  const charts = [];
  // A single session (or several on one day) gets a few days either side, not years.
  const span = xs.length ? xs[xs.length - 1] - xs[0] : 0;
  const xScale = xs.length && span < 4 * DAY
    ? { time: true, range: [xs[0] - 2 * DAY, xs[xs.length - 1] + 2 * DAY] } : { time: true };
  for (const trend of TRENDS) {
    const ys = sorted.map((p) => metricValue(p, trend.key));
    const cell = h('figure', { class: 'trend-chart', dataset: { metric: trend.key } },
      h('figcaption', {}, trend.title,
        trend.band ? h('span', { class: 'muted' }, ` · normal ${trend.band[0]}–${trend.band[1]} %`) : null,
        ys.some((y) => y !== null) ? null
          : h('span', { class: 'muted', 'data-testid': 'trend-empty' }, undated
            ? ' · no session with a recording date and a feasible cycle to plot'
            : ' · no feasible cycle in any session yet')));
    container.append(cell);
    const finite = ys.filter((y) => y !== null);
    const yMax = Math.max(trend.band ? trend.band[1] * 1.5 : 0, ...finite.map((y) => y * 1.15), 0.1);
    const plugins = trend.band
      ? [horizontalBandPlugin(trend.band[0], trend.band[1], 'rgba(30, 140, 60, 0.16)')] : [];
    const digits = trend.key === 'walking_speed_m_s' ? 2 : 1;
    const chart = makeChart(cell, {
      // the point under the cursor: its date, mean ± SD and the number of feasible cycles
      legend: { show: true, live: true },
      scales: {
        x: xScale,
        y: { range: [0, yMax] },
      },
      axes: [axis('', DATE_AXIS), axis(trend.title.replace(/ \(.*/, ''), { size: 48 })],
      series: [{ label: 'Date', value: (u, v) => (v === null ? '–' : DATE_AXIS.values(u, [v])[0]) }, {
        label: trend.title.replace(/ \(.*/, ''), stroke: '#1a5fb4', width: 2,
        value: (u, v, si, idx) => (idx === null || idx === undefined ? '–'
          : pointText(sorted[idx], trend.key, digits)),
        points: { show: true, size: 7, fill: '#1a5fb4' },
      }],
      plugins,
    }, [xs, ys], 170);
    chart.root.setAttribute('aria-label', `${trend.title} over sessions`);
    charts.push(chart);
  }
  return {
    destroy() {
      for (const c of charts) { c.disconnect(); c.destroy(); }
    },
  };
}
