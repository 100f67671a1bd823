// What-if trade-off curves: gait outputs against AFO stiffness, with the recommended, the
// current and the proposed stiffness marked.
import { h } from '../dom.js';
import { num } from '../format.js';
import { LEG_COLOURS } from '../gait/stickfigure.js';
import { axis, makeChart, markersPlugin } from './base.js';

const PANELS = [
  { title: 'Symmetry index (%)', series: [
    { key: 'si_step_length_pct', label: 'SI step length', colour: '#5e3c99' },
    { key: 'si_swing_time_pct', label: 'SI swing time', colour: '#0b7d6e', dash: [6, 4] }] },
  { title: 'Walking speed (m/s)', series: [
    { key: 'walking_speed_m_s', label: 'Walking speed', colour: '#333' }] },
  { title: 'Step length (m)', series: [
    { key: 'step_length_left_m', label: 'Left', colour: LEG_COLOURS.left },
    { key: 'step_length_right_m', label: 'Right', colour: LEG_COLOURS.right, dash: [6, 4] }] },
  { title: 'Swing time (s)', series: [
    { key: 'swing_time_left_s', label: 'Left', colour: LEG_COLOURS.left },
    { key: 'swing_time_right_s', label: 'Right', colour: LEG_COLOURS.right, dash: [6, 4] }] },
];

export const MARKER_STYLE = {
  recommended: { colour: '#1b7a2f', dash: [], label: 'recommended' },
  current: { colour: '#555', dash: [4, 4], label: 'current' },
  proposed: { colour: '#b0006e', dash: [2, 3], label: 'proposed' },
};

/** Gait output of one what-if result, null when its cycle did not complete. */
function output(result, key) {
  if (result.status && result.status !== 'complete') return null;
  const v = result.gait?.[key];
  return Number.isFinite(v) ? v : null;
}

/** A point the search found a periodic gait for: a complete cycle whose `periodic` is true. A
 * point without the flag is of unknown periodicity and is not counted as periodic (no line
 * through it, a hollow marker, not a candidate). */
export function isPeriodic(result) {
  return (!result.status || result.status === 'complete') && result.periodic === true;
}

/** What a stiffness's label adds about its gait: '' for a periodic one, "no complete cycle",
 * "not periodic, E = 12.3", or "periodicity not reported" for a point without the flag (the
 * service always sends it; a document from elsewhere may not). */
export function periodicityNote(result) {
  if (result.status && result.status !== 'complete') return 'no complete cycle';
  if (result.periodic === true) return '';
  if (result.periodic === false) {
    return `not periodic, E = ${num(result.global_error ?? result.search?.global_error, 1)}`;
  }
  return 'periodicity not reported';
}

/** [low, high] of an output in a gait document's `search.periodic_spread` (the middle 90 %
 * of the periodic states around the gait), else null: a what-if point's or one of the
 * cross-check's other gaits'. */
export function bandOf(doc, key) {
  const band = doc?.search?.periodic_spread?.[key];
  return Array.isArray(band) && band.every(Number.isFinite) ? band : null;
}

/** A periodic point's spread of an output (:func:`bandOf`), else null. */
export function spreadOf(result, key) {
  return isPeriodic(result) ? bandOf(result, key) : null;
}

/** uPlot plugin: a vertical whisker with caps at each {x, lo, hi, colour, dx} (dx: a shift in
 * CSS pixels, so another gait's whisker stands beside the point's at the same stiffness). */
function whiskersPlugin(whiskers) {
  return {
    hooks: {
      draw: [(u) => {
        const { ctx } = u;
        const ratio = window.devicePixelRatio || 1;
        ctx.save();
        ctx.setLineDash([]);
        ctx.lineWidth = 1.5 * ratio;
        for (const w of whiskers) {
          const x = u.valToPos(w.x, 'x', true) + (w.dx || 0) * ratio;
          const y0 = u.valToPos(w.lo, 'y', true);
          const y1 = u.valToPos(w.hi, 'y', true);
          ctx.strokeStyle = w.colour;
          ctx.globalAlpha = 0.6;
          ctx.beginPath();
          ctx.moveTo(x, y0); ctx.lineTo(x, y1);
          ctx.moveTo(x - 4 * ratio, y0); ctx.lineTo(x + 4 * ratio, y0);
          ctx.moveTo(x - 4 * ratio, y1); ctx.lineTo(x + 4 * ratio, y1);
          ctx.stroke();
        }
        ctx.restore();
      }],
    },
  };
}

/**
 * Draw the trade-off charts in `container` for `results` (sorted by k_afo). A periodic point
 * with a spread (`spreadOf`) gets a whisker over it: how far the gaits that are periodic by the
 * same tolerance (E <= 3) differ, so a difference between stiffnesses smaller than the
 * whiskers is not one the model can make. Points without a
 * periodic gait get hollow markers and no line (a second series per output); the other
 * periodic gaits the what-if's cross-check found (`alternatives`, the document's
 * `alternative_gaits`) grey-filled markers at their stiffness, no line (a third), with a grey
 * whisker of their own spread beside the point's where it was probed.
 * `markers` = {recommended, current, proposed} stiffness values; returns {setMarkers, destroy}.
 */
const OTHER_GAIT_WHISKER = '#888';

export function tradeoffCharts(container, results, markers, alternatives = []) {
  const sorted = [...results].sort((a, b) => a.k_afo - b.k_afo);
  const ks = sorted.map((r) => r.k_afo);
  const guesses = sorted.some((r) => !isPeriodic(r) && PANELS.some((p) => p.series.some(
    (s) => output(r, s.key) !== null)));
  // one other gait per stiffness on the charts (the lowest E; the note lists them all)
  const other = new Map();
  for (const o of alternatives) {
    const seen = other.get(o.k_afo);
    if (!seen || o.global_error < seen.global_error) other.set(o.k_afo, o);
  }
  const others = other.size > 0;
  const markerList = Object.entries(MARKER_STYLE).map(([name, style]) => ({ name, ...style, x: markers[name] }));
  const charts = PANELS.map((panel) => {
    const whiskers = panel.series.flatMap((s) => [...sorted.map((r) => {
      const band = spreadOf(r, s.key);
      return band ? { x: r.k_afo, lo: band[0], hi: band[1], colour: s.colour } : null;
    }), ...[...other.values()].map((o) => {
      // the other periodic gait's own spread (probed as a point's), grey, beside the point's
      const band = bandOf(o, s.key);
      return band ? { x: o.k_afo, lo: band[0], hi: band[1], colour: OTHER_GAIT_WHISKER, dx: 6 }
        : null;
    })].filter(Boolean));
    const cell = h('figure', { class: 'tradeoff-chart', 'data-whiskers': String(whiskers.length) },
      h('figcaption', {}, panel.title));
    container.append(cell);
    return makeChart(cell, {
      legend: { show: true, live: false },
      cursor: { drag: { x: false, y: false } },
      scales: {
        x: { time: false },
        // the y range covers the whiskers as well as the points
        y: { range: (u, lo, hi) => {
          const all = [lo, hi, ...whiskers.flatMap((w) => [w.lo, w.hi])].filter(Number.isFinite);
          if (!all.length) return [0, 1];
          const a = Math.min(...all);
          const b = Math.max(...all);
          const pad = (b - a) * 0.08 || Math.abs(a) * 0.1 || 1;
          return [a - pad, b + pad];
        } },
      },
      axes: [axis('k_AFO (Nm/deg)', { size: 40 }), axis(panel.title.replace(/ \(.*/, ''), { size: 50 })],
      series: [{ label: 'k_AFO' }, ...panel.series.flatMap((s) => [{
        label: s.label, stroke: s.colour, width: 2, dash: s.dash,
        points: { show: true, size: 6, fill: s.colour },
      }, ...(guesses ? [{
        // no periodic gait found: hollow markers, no line through them
        label: `${s.label} (not periodic)`, stroke: s.colour, width: 2, paths: () => null,
        points: { show: true, size: 9, width: 2, stroke: s.colour, fill: '#fff' },
      }] : []), ...(others ? [{
        // another periodic gait at this stiffness (the cross-check's): grey fill, no line
        label: `${s.label} (other periodic gait)`, stroke: s.colour, width: 2, paths: () => null,
        points: { show: true, size: 8, width: 2, stroke: s.colour, fill: '#bbb' },
      }] : [])])],
      plugins: [whiskersPlugin(whiskers), markersPlugin(markerList)],
    }, [ks, ...panel.series.flatMap((s) => [
      // the line joins periodic points only; a non-periodic point is the model's best guess
      sorted.map((r) => (isPeriodic(r) ? output(r, s.key) : null)),
      ...(guesses ? [sorted.map((r) => (isPeriodic(r) ? null : output(r, s.key)))] : []),
      ...(others ? [sorted.map((r) => {
        const v = other.get(r.k_afo)?.gait?.[s.key];
        return Number.isFinite(v) ? v : null;
      })] : []),
    ])], 190);
  });
  return {
    setMarkers(next) {
      for (const m of markerList) if (m.name in next) m.x = next[m.name];
      for (const c of charts) c.redraw(false, false);
    },
    destroy() {
      for (const c of charts) { c.disconnect(); c.destroy(); }
    },
  };
}
