// Joint-angle curves of one cycle, hip / knee / ankle x left / right, shaded by each side's
// phase (seed Figs. 2-6..2-8), with a time cursor that follows the animation.
import { h } from '../dom.js';
import { PHASE_NAMES, phaseBlocks } from '../gait/phases.js';
import { LEG_COLOURS } from '../gait/stickfigure.js';
import { PHASE_FILL, axis, blocksPlugin, makeChart } from './base.js';

const JOINTS = [
  { name: 'Hip', unit: 'flexion +', offset: 0 },
  { name: 'Knee', unit: 'flexion +', offset: 1 },
  { name: 'Ankle', unit: 'dorsiflexion +', offset: 2 },
];
const SIDES = [{ side: 'left', base: 0 }, { side: 'right', base: 3 }];

/** Legend of the phase shading. */
export function phaseLegend() {
  return h('ul', { class: 'phase-legend', 'aria-label': 'Phase shading' },
    Object.entries(PHASE_NAMES).map(([key, name]) => h('li', {},
      h('span', { class: 'swatch', style: { background: PHASE_FILL[key] } }),
      `${key} ${name}`)));
}

/**
 * Build the six charts in `container`; returns {setTime(t), destroy()}.
 * `onSeek(t)` is called when the user clicks a chart.
 */
export function angleCharts(container, trajectory, startSide, onSeek) {
  const tS = trajectory.t_s;
  const charts = [];
  const cursors = [];
  const grid = h('div', { class: 'angle-grid' });
  container.append(phaseLegend(), grid);
  for (const joint of JOINTS) {
    for (const { side, base } of SIDES) {
      const column = base + joint.offset;
      const values = trajectory.theta_deg.map((row) => row[column]);
      const blocks = phaseBlocks(tS, trajectory.phase, side, startSide)
        .map((b) => ({ ...b, fill: PHASE_FILL[b.phase] }));
      const title = `${joint.name} ${side} (deg, ${joint.unit})`;
      const cell = h('figure', { class: 'angle-chart', dataset: { joint: joint.name.toLowerCase(), side } },
        h('figcaption', {}, title));
      grid.append(cell);
      const chart = makeChart(cell, {
        legend: { show: false },
        cursor: { drag: { x: false, y: false }, points: { show: false } },
        scales: { x: { time: false } },
        axes: [axis('t (s)', { size: 36 }), axis('deg', { size: 44, space: 18 })],
        series: [{}, { label: title, stroke: LEG_COLOURS[side], width: 2 }],
        plugins: [blocksPlugin(blocks)],
      }, [tS, values], 160);
      chart.root.setAttribute('aria-label', `${title} over the cycle`);
      chart.over.addEventListener('click', (event) => {
        const rect = chart.over.getBoundingClientRect();
        onSeek?.(chart.posToVal(event.clientX - rect.left, 'x'));
      });
      const line = h('div', { class: 'time-cursor', 'aria-hidden': 'true' });
      chart.over.append(line);
      charts.push(chart);
      cursors.push(line);
    }
  }
  return {
    charts,
    setTime(t) {
      charts.forEach((chart, i) => {
        cursors[i].style.transform = `translateX(${chart.valToPos(t, 'x')}px)`;
      });
    },
    destroy() {
      for (const chart of charts) {
        chart.disconnect();
        chart.destroy();
      }
    },
  };
}
