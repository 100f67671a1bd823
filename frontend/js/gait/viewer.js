// Gait viewer: the animated stick figure(s), their controls and (optionally) the joint-angle
// curves, all driven by one Player.
import { angleCharts } from '../charts/angles.js';
import { field, h } from '../dom.js';
import { clearanceNote, mm, swingPenetration } from './limitations.js';
import { Player } from './player.js';
import { startSideOf } from './startside.js';
import { normalisePhase, phaseCaption } from './phases.js';
import { StickFigure } from './stickfigure.js';

const SPEEDS = [0.1, 0.25, 0.5, 1, 2];

function duration(trajectory) {
  const t = trajectory.t_s;
  return t[t.length - 1] - t[0];
}

/** Play / pause / scrub / speed controls bound to `player`. */
function controls(player, label) {
  const playButton = h('button', { type: 'button', class: 'play', 'aria-pressed': 'false' }, 'Play');
  const scrub = h('input', {
    type: 'range', min: 0, max: player.duration, step: 0.001, value: 0, class: 'scrub',
    'aria-label': `${label}: time in the cycle (s)`,
  });
  const speed = h('select', { class: 'speed' },
    SPEEDS.map((s) => h('option', { value: s, selected: s === 0.25 }, `${s}x`)));
  const readout = h('output', { class: 'time-readout', for: scrub.id }, '0.000 s');
  playButton.addEventListener('click', () => player.toggle());
  scrub.addEventListener('input', () => {
    const time = Number(scrub.value); // read first: pausing re-renders the scrubber
    player.pause();
    player.seek(time);
  });
  speed.addEventListener('change', () => player.setSpeed(Number(speed.value)));
  player.setSpeed(0.25);
  player.subscribe((time, p) => {
    scrub.value = time;
    scrub.setAttribute('aria-valuetext', `${time.toFixed(3)} seconds`);
    readout.textContent = `${time.toFixed(3)} s / ${p.duration.toFixed(3)} s`;
    playButton.textContent = p.playing ? 'Pause' : 'Play';
    playButton.setAttribute('aria-pressed', String(p.playing));
  });
  return h('div', { class: 'player-controls', role: 'group', 'aria-label': `${label} playback` },
    playButton, scrub, readout, field('Speed', speed));
}

/** Keyboard shortcuts inside `root`: space/k play-pause, arrows step 10 ms, Home/End. */
function keyboard(root, player) {
  root.addEventListener('keydown', (event) => {
    const tag = event.target.tagName;
    if (tag === 'SELECT' || (tag === 'INPUT' && event.target.type !== 'range')) return;
    if (event.key === ' ' || event.key === 'k') {
      if (tag === 'BUTTON') return; // the button's own click handles it
      event.preventDefault();
      player.toggle();
    } else if (tag !== 'INPUT' && (event.key === 'ArrowRight' || event.key === 'ArrowLeft')) {
      event.preventDefault();
      player.pause();
      player.seek(player.time + (event.key === 'ArrowRight' ? 0.01 : -0.01));
    }
  });
}

/** Which leg wears the AFO and whose toe-off starts the cycle (from the payload's `afo_side`
 * and the start side), as text under the figure. */
function afoNote(afoSide, startSide) {
  const afo = afoSide === 'left' || afoSide === 'right' ? `AFO on the ${afoSide} leg`
    : afoSide === 'none' ? 'No AFO' : null;
  const start = startSide ? `cycle starts at the ${startSide} toe-off` : null;
  const text = [afo, start].filter(Boolean).join(' · ');
  return text ? h('p', { class: 'muted afo-side', 'data-testid': 'afo-side' }, text) : null;
}

/**
 * The model-limitation caption of a cycle whose swing foot passes below the ground (null when
 * it clears it): depths from the payload's `diagnostics` where it has them, else from the
 * trajectory as drawn (clearanceNote).
 */
export function limitationCaption(payload, startSide) {
  const estimate = swingPenetration(payload.anthropometry, payload.trajectory, startSide);
  const note = clearanceNote(estimate, payload.diagnostics);
  if (!note) return null;
  return h('p', {
    class: 'model-limitation', role: 'note', 'data-testid': 'model-limitation',
    dataset: { toeMm: note.toeMm, heelMm: note.heelMm, drawnToeMm: note.drawnToeMm, source: note.source },
  }, note.text);
}

/** Record on the canvas which feet are below the ground in the frame just drawn (tests and
 * tools read it; the figure shows it in the warning colour). */
function markBelow(canvas, below) {
  canvas.dataset.belowGround = below.map((b) => `${b.side}:${mm(b.depthM)}`).join(' ');
}

/**
 * One cycle's figure, controls and curves. `payload` = {trajectory, anthropometry}.
 * Returns {root, player, destroy()}.
 */
export function gaitViewer(payload, { title = 'Predicted gait', curves = true } = {}) {
  const player = new Player(duration(payload.trajectory));
  const startSide = startSideOf(payload);
  const canvas = h('canvas', {
    class: 'stick-figure', role: 'img', tabindex: 0,
    'aria-label': `${title}: animated stick figure, left leg blue, right leg orange; ` +
      'Space plays or pauses, arrow keys step',
  });
  const caption = h('p', { class: 'phase-caption', 'data-testid': 'phase-label' }, '');
  const afo = afoNote(payload.afo_side, startSide);
  const limitation = limitationCaption(payload, startSide);
  const figure = new StickFigure(canvas, payload, startSide);
  const curvesBox = h('div', { class: 'curves' });
  const root = h('section', { class: 'gait-viewer', 'aria-label': title },
    h('div', { class: 'figure-box' }, canvas, caption, afo, limitation, controls(player, title)),
    curves ? curvesBox : null);
  keyboard(root, player);
  let charts = null;
  const t0 = payload.trajectory.t_s[0];
  const draw = (time) => {
    const { label, below } = figure.draw(t0 + time);
    markBelow(canvas, below);
    caption.textContent = `Phase: ${phaseCaption(label, startSide)}`;
    caption.dataset.phase = normalisePhase(label) ?? '';
    caption.dataset.label = label ?? '';
    charts?.setTime(t0 + time);
  };
  // Redraw when the canvas changes size (window resize, print layout) even while paused.
  const resize = new ResizeObserver(() => draw(player.time));
  // Charts need the box laid out first.
  requestAnimationFrame(() => {
    if (curves) charts = angleCharts(curvesBox, payload.trajectory, startSide, (t) => {
      player.pause();
      player.seek(t - t0);
    });
    player.subscribe(draw);
    resize.observe(canvas);
  });
  return {
    root, player,
    destroy() {
      resize.disconnect();
      player.destroy();
      charts?.destroy();
    },
  };
}

/**
 * Two cycles side by side under one set of controls (current vs proposed stiffness). Each
 * figure loops over its own cycle time.
 */
export function sideBySide(left, right) {
  const player = new Player(Math.max(duration(left.payload.trajectory),
    duration(right.payload.trajectory)));
  const panes = [left, right].map(({ payload, title }) => {
    const canvas = h('canvas', { class: 'stick-figure', role: 'img', 'aria-label': `${title}: animated stick figure` });
    const caption = h('p', { class: 'phase-caption' }, '');
    const side = startSideOf(payload);
    const figure = new StickFigure(canvas, payload, side);
    const d = duration(payload.trajectory);
    const t0 = payload.trajectory.t_s[0];
    return {
      element: h('figure', { class: 'compare-pane' }, h('figcaption', {}, title), canvas, caption,
        limitationCaption(payload, side)),
      draw(time) {
        const { label, below } = figure.draw(t0 + (d > 0 ? time % d : 0));
        markBelow(canvas, below);
        caption.textContent = `Phase: ${phaseCaption(label, side)}`;
      },
    };
  });
  const resize = new ResizeObserver(() => panes.forEach((p) => p.draw(player.time)));
  panes.forEach((p) => resize.observe(p.element));
  const root = h('section', { class: 'gait-compare', 'aria-label': 'Current and proposed gait' },
    h('div', { class: 'compare-row' }, panes.map((p) => p.element)),
    controls(player, 'Comparison'));
  keyboard(root, player);
  requestAnimationFrame(() => player.subscribe((time) => panes.forEach((p) => p.draw(time))));
  return { root, player, destroy: () => { resize.disconnect(); player.destroy(); } };
}
