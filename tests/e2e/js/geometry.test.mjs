// Stick-figure geometry and phase logic of the dashboard (node --test).
import assert from 'node:assert/strict';
import { test } from 'node:test';

import {
  bodyPoints, fitTransform, inferStartSide, legPoints, sampleIndexAt, stateAt, trajectoryBounds,
} from '../../../frontend/js/gait/geometry.js';
import { legPhases, normalisePhase, phaseBlocks, phaseCaption } from '../../../frontend/js/gait/phases.js';

const A = { upper_leg_m: 0.41, lower_leg_m: 0.4, ankle_height_m: 0.07, foot_length_m: 0.22, heel_length_m: 0.05 };
const close = (a, b, tol = 1e-12) => assert.ok(Math.abs(a - b) <= tol, `${a} != ${b}`);
const dist = (p, q) => Math.hypot(p[0] - q[0], p[1] - q[1]);

test('standing: hip height is the sum of the leg links and the foot is flat on the ground', () => {
  const hip = [0, A.upper_leg_m + A.lower_leg_m + A.ankle_height_m];
  const p = legPoints(hip, [0, 0, 0], A);
  close(p.knee[0], 0); close(p.knee[1], hip[1] - 0.41);
  close(p.ankle[1], 0.07);
  close(p.heel[1], 0); close(p.toe[1], 0);
  close(p.heel[0], -0.05); close(p.toe[0], 0.17);
});

test('hip flexion moves the knee forward; knee flexion bends the shank back', () => {
  const hip = [0, 1];
  const flexed = legPoints(hip, [30, 0, 0], A);
  close(flexed.knee[0], 0.41 * Math.sin(Math.PI / 6));
  assert.ok(flexed.ankle[0] > flexed.knee[0]);
  const bent = legPoints(hip, [0, 60, 0], A);
  close(bent.knee[0], 0);
  close(bent.ankle[0], -0.4 * Math.sin(Math.PI / 3));
});

test('shank angle = hip - knee; foot pitch = shank + ankle (dorsiflexion raises the toe)', () => {
  const hip = [0.3, 0.9];
  for (const [h, k, a] of [[20, 35, -10], [-15, 5, 12], [10, 60, 0]]) {
    const p = legPoints(hip, [h, k, a], A);
    const shank = Math.atan2(p.ankle[0] - p.knee[0], p.knee[1] - p.ankle[1]) * 180 / Math.PI;
    close(shank, h - k, 1e-9);
    const foot = Math.atan2(p.toe[1] - p.heel[1], p.toe[0] - p.heel[0]) * 180 / Math.PI;
    close(foot, h - k + a, 1e-9);
    close(dist(hip, p.knee), 0.41, 1e-12);
    close(dist(p.knee, p.ankle), 0.4, 1e-12);
    close(dist(p.heel, p.toe), 0.22, 1e-12);
  }
  const up = legPoints(hip, [0, 0, 10], A);
  const down = legPoints(hip, [0, 0, -10], A);
  assert.ok(up.toe[1] > down.toe[1]);
});

test('bodyPoints: left from columns 0-2, right from 3-5', () => {
  const p = bodyPoints(A, [20, 0, 0, -20, 30, 5], [0, 0.85]);
  assert.ok(p.knee_left[0] > 0 && p.knee_right[0] < 0);
  assert.deepEqual(Object.keys(p).sort(), ['ankle_left', 'ankle_right', 'heel_left', 'heel_right',
    'hip', 'knee_left', 'knee_right', 'toe_left', 'toe_right']);
});

test('bounds, transform and interpolation', () => {
  const traj = { t_s: [0, 0.1, 0.2], theta_deg: [[0, 0, 0, 0, 0, 0], [10, 20, 0, -10, 0, 0], [20, 0, 0, -20, 0, 0]],
    hip_xy_m: [[0, 0.88], [0.1, 0.87], [0.2, 0.86]], phase: ['SW', 'SW', 'DS'] };
  const b = trajectoryBounds(A, traj.theta_deg, traj.hip_xy_m);
  close(b.maxY, 0.88); assert.ok(b.minY <= 0);
  const { toCanvas, scale } = fitTransform(b, 400, 300, 0.1);
  const [cx, cy] = toCanvas([b.minX, b.minY]);
  assert.ok(cx >= 0 && cy <= 300 && scale > 0);
  assert.ok(toCanvas([0, 1])[1] < toCanvas([0, 0])[1], 'up is up on the canvas');
  assert.equal(sampleIndexAt(traj.t_s, 0.15), 1);
  assert.equal(sampleIndexAt(traj.t_s, 5), 2);
  const s = stateAt(traj, 0.05);
  close(s.theta[0], 5); close(s.hip[0], 0.05);
});

test('phases: normalisation, leg phases, blocks and caption', () => {
  assert.equal(normalisePhase('swing'), 'SW');
  assert.equal(normalisePhase('ds'), 'DS');
  assert.equal(normalisePhase('SS'), 'SS');
  assert.equal(normalisePhase('x'), null);
  assert.deepEqual(legPhases('SW', 'right'), { left: 'SS', right: 'SW' });
  assert.deepEqual(legPhases('SS', 'left'), { left: 'SS', right: 'SW' });
  assert.deepEqual(legPhases('DS', 'left'), { left: 'DS', right: 'DS' });
  const t = [0, 0.1, 0.2, 0.3, 0.4, 0.5];
  const labels = ['SW', 'SW', 'DS', 'SS', 'SS', 'DS'];
  const blocks = phaseBlocks(t, labels, 'left', 'right');
  assert.deepEqual(blocks.map((b) => [b.phase, b.t0, b.t1]),
    [['SS', 0, 0.2], ['DS', 0.2, 0.3], ['SW', 0.3, 0.5]]);
  assert.match(phaseCaption('SW', 'left'), /SW left · SS right/);
  assert.match(phaseCaption('DS', 'left'), /DS/);
});

test('start side inferred from the swinging foot', () => {
  const hip = [0, 0.85];
  // Left leg flexed at the knee (foot up) during SW, right leg straight on the ground.
  const traj = { t_s: [0, 0.1, 0.2], phase: ['SW', 'SW', 'DS'], hip_xy_m: [hip, hip, hip],
    theta_deg: [[10, 50, 0, -5, 0, 0], [15, 40, 0, -8, 0, 0], [20, 0, 0, -20, 0, 0]] };
  assert.equal(inferStartSide(A, traj, (l) => l === 'SW'), 'left');
  const mirrored = { ...traj, theta_deg: traj.theta_deg.map((r) => [...r.slice(3), ...r.slice(0, 3)]) };
  assert.equal(inferStartSide(A, mirrored, (l) => l === 'SW'), 'right');
});

test('phase names of the model say which leg swings', () => {
  assert.deepEqual(legPhases('swing_left', 'right'), { left: 'SW', right: 'SS' });
  assert.deepEqual(legPhases('swing_right', 'left'), { left: 'SS', right: 'SW' });
  assert.deepEqual(legPhases('single_stance_left', 'right'), { left: 'SS', right: 'SW' });
  assert.deepEqual(legPhases('double_stance_left_front', 'right'), { left: 'DS', right: 'DS' });
  const t = [0, 0.1, 0.2, 0.3];
  const labels = ['swing_right', 'double_stance_right_front', 'swing_left', 'swing_left'];
  assert.deepEqual(phaseBlocks(t, labels, 'right').map((b) => b.phase), ['SW', 'DS', 'SS']);
  assert.match(phaseCaption('swing_left'), /SW left · SS right/);
});
