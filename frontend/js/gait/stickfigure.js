// Canvas renderer of the planar stick figure: both legs (thigh, shank, foot), a point-mass
// upper body at the hip, the ground line with 0.1 m ticks and the phase label. The ground
// under the line is shaded, and a foot the model puts below it is drawn there in the warning
// colour with its depth (docs/model.md 6: the model has no swing-foot clearance mechanism).
import { bodyPoints, followTransform, stateAt, trajectoryBounds } from './geometry.js';
import { isBelow, mm } from './limitations.js';
import { legPhases, phaseCaption } from './phases.js';

export const LEG_COLOURS = { left: '#1a5fb4', right: '#c64600' };
/** The below-ground part of a foot (fill at 40 % and outline), and its depth label. */
export const BELOW_GROUND_COLOUR = '#c0007a';
const GROUND = '#3d3d3d';
const EARTH = '#efede8';

export class StickFigure {
  /**
   * @param {HTMLCanvasElement} canvas
   * @param {object} payload {trajectory, anthropometry}
   * @param {string} startSide side whose toe-off starts the cycle
   */
  constructor(canvas, payload, startSide) {
    this.canvas = canvas;
    this.trajectory = payload.trajectory;
    this.anthropometry = payload.anthropometry;
    this.startSide = startSide;
    this.bounds = trajectoryBounds(this.anthropometry, this.trajectory.theta_deg,
      this.trajectory.hip_xy_m);
    this.bounds.maxY += 0.12; // room for the upper-body mass and the label
  }

  /** Draw the figure at `time` (seconds from the start of the cycle). */
  draw(time) {
    const canvas = this.canvas;
    const ratio = window.devicePixelRatio || 1;
    const width = canvas.clientWidth || 480;
    const height = canvas.clientHeight || 320;
    if (canvas.width !== Math.round(width * ratio)) canvas.width = Math.round(width * ratio);
    if (canvas.height !== Math.round(height * ratio)) canvas.height = Math.round(height * ratio);
    const ctx = canvas.getContext('2d');
    ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
    ctx.clearRect(0, 0, width, height);
    const state = stateAt(this.trajectory, time);
    const { toCanvas, scale } = followTransform(this.bounds, width, height, state.hip[0], 0.08);
    const points = bodyPoints(this.anthropometry, state.theta, state.hip);
    const label = this.trajectory.phase[state.index];
    this.drawGround(ctx, toCanvas, width, scale);
    const phases = legPhases(label, this.startSide);
    // The leg further from the viewer (right, by convention here) first.
    for (const side of ['right', 'left']) {
      this.drawLeg(ctx, toCanvas, points, side, scale, phases[side]);
    }
    const below = ['right', 'left']
      .map((side) => this.drawBelowGround(ctx, toCanvas, points, side, width, height, scale))
      .filter(Boolean);
    this.labelBelowGround(ctx, below, height);
    const [hx, hy] = toCanvas(points.hip);
    ctx.fillStyle = '#222';
    ctx.beginPath();
    ctx.arc(hx, hy, Math.max(5, 0.035 * scale), 0, 2 * Math.PI);
    ctx.fill();
    ctx.font = '600 15px system-ui, sans-serif';
    ctx.fillStyle = '#111';
    ctx.textBaseline = 'top';
    ctx.fillText(phaseCaption(label, this.startSide), 10, 8);
    ctx.font = '13px system-ui, sans-serif';
    ctx.fillText(`t = ${time.toFixed(3)} s`, 10, 28);
    return { label, points, below };
  }

  /**
   * The part of `side`'s foot below the ground, in the warning colour over the ground shading,
   * with a marker at its lowest point. Returns {side, depthM, at} (`at`: that point on the
   * canvas) or null when the foot is not (1 mm or more) below the ground.
   */
  drawBelowGround(ctx, toCanvas, p, side, width, height, scale) {
    const heel = p[`heel_${side}`];
    const toe = p[`toe_${side}`];
    const lowest = heel[1] <= toe[1] ? heel : toe;
    const depthM = -lowest[1];
    if (!isBelow(depthM)) return null;
    const [, gy] = toCanvas([0, 0]);
    const foot = [p[`ankle_${side}`], heel, toe].map(toCanvas);
    ctx.save();
    ctx.beginPath();
    ctx.rect(0, gy, width, height - gy);
    ctx.clip();
    ctx.beginPath();
    ctx.moveTo(...foot[0]);
    ctx.lineTo(...foot[1]);
    ctx.lineTo(...foot[2]);
    ctx.closePath();
    ctx.globalAlpha = 0.4;
    ctx.fillStyle = BELOW_GROUND_COLOUR;
    ctx.fill();
    ctx.globalAlpha = 1;
    ctx.strokeStyle = BELOW_GROUND_COLOUR;
    ctx.lineWidth = Math.max(2, 0.018 * scale);
    ctx.stroke();
    ctx.restore();
    const [lx, ly] = toCanvas(lowest);
    ctx.fillStyle = BELOW_GROUND_COLOUR;
    ctx.beginPath();
    ctx.arc(lx, ly, 3.5, 0, 2 * Math.PI);
    ctx.fill();
    return { side, depthM, at: [lx, ly] };
  }

  /** The depth of each foot below the ground beside its marker, stacked so that two never
   * overlap and kept inside the canvas. */
  labelBelowGround(ctx, below, height) {
    ctx.font = '600 12px system-ui, sans-serif';
    ctx.textBaseline = 'top';
    ctx.textAlign = 'left';
    ctx.fillStyle = BELOW_GROUND_COLOUR;
    ctx.strokeStyle = '#fff';
    ctx.lineWidth = 3;
    ctx.lineJoin = 'round';
    const line = 14;
    const sorted = [...below].sort((a, b) => a.at[1] - b.at[1]);
    let next = -Infinity;
    sorted.forEach((b, i) => {
      const y = Math.min(Math.max(b.at[1] + 4, next), height - (sorted.length - i) * line);
      next = y + line;
      const text = `${b.side === 'left' ? 'L' : 'R'} ${mm(b.depthM)} mm below`;
      ctx.strokeText(text, b.at[0] + 6, y); // a white halo keeps it legible over the feet
      ctx.fillText(text, b.at[0] + 6, y);
    });
  }

  drawGround(ctx, toCanvas, width, scale) {
    const [x0, gy] = toCanvas([0, 0]);
    ctx.fillStyle = EARTH;
    ctx.fillRect(0, gy, width, ctx.canvas.height);
    ctx.strokeStyle = GROUND;
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.moveTo(0, gy);
    ctx.lineTo(width, gy);
    ctx.stroke();
    ctx.lineWidth = 1;
    // Ticks every 0.1 m over the visible ground (they scroll when the view follows the hip).
    const first = Math.floor(-x0 / scale * 10) / 10;
    for (let x = first; x <= first + width / scale + 0.2; x += 0.1) {
      const [cx] = toCanvas([x, 0]);
      ctx.beginPath();
      ctx.moveTo(cx, gy);
      ctx.lineTo(cx - 6, gy + 8);
      ctx.stroke();
    }
  }

  drawLeg(ctx, toCanvas, p, side, scale, phase) {
    const chain = [p.hip, p[`knee_${side}`], p[`ankle_${side}`]].map(toCanvas);
    const foot = [p[`ankle_${side}`], p[`heel_${side}`], p[`toe_${side}`]].map(toCanvas);
    ctx.strokeStyle = LEG_COLOURS[side];
    ctx.fillStyle = LEG_COLOURS[side];
    ctx.lineCap = 'round';
    ctx.lineJoin = 'round';
    ctx.lineWidth = Math.max(3, 0.025 * scale);
    ctx.globalAlpha = side === 'right' ? 0.85 : 1;
    ctx.beginPath();
    ctx.moveTo(...chain[0]);
    ctx.lineTo(...chain[1]);
    ctx.lineTo(...chain[2]);
    ctx.stroke();
    ctx.lineWidth = Math.max(2, 0.018 * scale);
    ctx.beginPath();
    ctx.moveTo(...foot[0]);
    ctx.lineTo(...foot[1]);
    ctx.lineTo(...foot[2]);
    ctx.closePath();
    ctx.stroke();
    for (const joint of [chain[1], chain[2]]) {
      ctx.beginPath();
      ctx.arc(joint[0], joint[1], Math.max(3, 0.014 * scale), 0, 2 * Math.PI);
      ctx.fill();
    }
    ctx.globalAlpha = 1;
    ctx.font = '600 12px system-ui, sans-serif';
    ctx.textBaseline = 'middle';
    // Left label up and to the right of its knee, right label down and to the left, so the
    // two do not collide when the knees pass each other.
    const tag = `${side === 'left' ? 'L' : 'R'}${phase ? ` ${phase}` : ''}`;
    const left = side === 'left';
    ctx.textAlign = left ? 'left' : 'right';
    ctx.fillText(tag, chain[1][0] + (left ? 9 : -9), chain[1][1] + (left ? -9 : 9));
    ctx.textAlign = 'left';
  }
}
