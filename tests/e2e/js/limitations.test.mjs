// The model-limitation captions (frontend/js/gait/limitations.js), on trajectories of known
// geometry (node --test).
import assert from 'node:assert/strict';
import { test } from 'node:test';

import {
  PERIODIC_E_MAX, clearanceNote, diagnosedDepths, isPeriodicGait, swingPenetration,
} from '../../../frontend/js/gait/limitations.js';

const A = { upper_leg_m: 0.41, lower_leg_m: 0.4, ankle_height_m: 0.07, foot_length_m: 0.22, heel_length_m: 0.05 };
const DEG = Math.PI / 180;
const LEG = A.upper_leg_m + A.lower_leg_m + A.ankle_height_m; // hip height over a flat foot

/**
 * A right swing of 0.4 s (then 0.1 s of double stance) with both legs straight below the hip
 * at leg height: the left foot flat on the ground, the right ankle plantarflexed by
 * `peakDeg` * sin(pi t / 0.4). Its toe is then 0.17 sin(a) - 0.07 (1 - cos(a)) below the ground.
 */
function plantarflexedSwing(peakDeg, swingAngles = null) {
  const t_s = []; const theta_deg = []; const phase = []; const hip_xy_m = [];
  for (let i = 0; i <= 50; i += 1) {
    const t = i / 100;
    const swing = t <= 0.4 + 1e-9;
    const a = swing ? peakDeg * Math.sin(Math.PI * t / 0.4) : 0;
    t_s.push(t);
    theta_deg.push([0, 0, 0, ...(swing && swingAngles ? swingAngles : [0, 0, -a])]);
    phase.push(swing ? 'swing_right' : 'double_stance_right_front');
    hip_xy_m.push([1.2 * t, LEG]);
  }
  return { t_s, theta_deg, phase, hip_xy_m };
}
const toeDepth = (deg) => 0.17 * Math.sin(deg * DEG) - 0.07 * (1 - Math.cos(deg * DEG));
const TAIL = " Step lengths and times are still computed from the feet's positions at heel strike.";

test('a plantarflexed swing: the toe depth, side and place in the swing from the geometry', () => {
  const est = swingPenetration(A, plantarflexedSwing(7), 'right');
  assert.ok(Math.abs(est.toe.depthM - toeDepth(7)) < 1e-12, `${est.toe.depthM}`);
  assert.equal(est.toe.side, 'right');
  assert.equal(est.toe.t, 0.2);
  assert.ok(est.toe.fraction > 0.45 && est.toe.fraction < 0.55);
  assert.equal(est.heel, null, 'a plantarflexed foot lifts its heel');
  const note = clearanceNote(est, undefined);
  assert.equal(note.text, 'Model limitation: the swing toe passes 20 mm below the floor at '
    + 'mid-swing (the model has no toe-clearance mechanism).' + TAIL);
  assert.equal(note.source, 'trajectory');
});

test('no caption when the swing foot clears the ground, nor for a toe at the ground at toe-off', () => {
  // knee flexed 40 deg, hip 20, foot flat: the swing foot 49 mm up
  assert.equal(clearanceNote(swingPenetration(A, plantarflexedSwing(0, [20, 40, 20]), 'right')), null);
  // 0.4 mm below rounds to 0 mm: not reported
  assert.equal(clearanceNote(swingPenetration(A, plantarflexedSwing(0.14), 'right')), null);
  // below the ground only in the first 50 ms after toe-off, as the model's measure skips
  const early = plantarflexedSwing(0);
  for (let i = 0; i <= 4; i += 1) early.theta_deg[i] = [0, 0, 0, 0, 0, -10];
  assert.equal(swingPenetration(A, early, 'right').toe, null);
  early.theta_deg[5] = [0, 0, 0, 0, 0, -10];
  assert.equal(swingPenetration(A, early, 'right').toe.t, 0.05);
});

test('a stance foot is not a swing foot: bare SW/SS labels follow the start side', () => {
  const traj = plantarflexedSwing(7);
  traj.phase = traj.phase.map((p) => (p === 'swing_right' ? 'SS' : 'DS'));
  // 'SS' of the start leg (right) means the left leg swings: its flat foot is on the ground
  assert.equal(swingPenetration(A, traj, 'right').toe, null);
  assert.equal(swingPenetration(A, traj, 'left').toe.side, 'right');
});

test('the diagnostics are stated when present; the drawn depth is added when shallower', () => {
  const est = swingPenetration(A, plantarflexedSwing(7), 'right');
  // the model's 21 mm (every integration step) over the drawn 20 mm (10 ms samples)
  const close = clearanceNote(est, { min_swing_toe_clearance_m: -0.0213,
    heel_height_before_strike_m: [-0.0138, null] });
  assert.equal(close.text, 'Model limitation: the swing toe passes 21 mm below the floor at '
    + 'mid-swing and the heel 14 mm at heel strike (the model has no toe-clearance mechanism).' + TAIL);
  assert.equal(close.source, 'diagnostics');
  const deeper = clearanceNote(est, { min_swing_toe_clearance_m: -0.026 });
  assert.match(deeper.text, /toe passes 26 mm below .* The animation's samples show 20 mm\./);
  // a drawing deeper than the diagnostic: the text never says less than the figure shows
  assert.match(clearanceNote(est, { min_swing_toe_clearance_m: 0.004 }).text, /passes 20 mm below/);
  // a clearing toe whose heel strikes from below the ground
  const clear = swingPenetration(A, plantarflexedSwing(0, [20, 40, 20]), 'right');
  assert.equal(clearanceNote(clear, { min_swing_toe_clearance_m: 0.01,
    heel_height_before_strike_m: [-0.003, -0.0001] }).text,
  'Model limitation: the swing heel passes 3 mm below the floor at heel strike (the model has '
    + 'no toe-clearance mechanism).' + TAIL);
  assert.equal(clearanceNote(clear, { min_swing_toe_clearance_m: 0.01,
    heel_height_before_strike_m: [0.0, -0.0002] }), null);
});

test('diagnosedDepths reads the forward result and tolerates missing fields', () => {
  assert.deepEqual(diagnosedDepths(undefined), { toe: null, heel: null });
  // a session cycle analysed before its result kept the diagnostics: the route says null
  assert.deepEqual(diagnosedDepths(null), { toe: null, heel: null });
  assert.deepEqual(diagnosedDepths({ min_swing_toe_clearance_m: null,
    heel_height_before_strike_m: [null, null] }), { toe: null, heel: null });
  assert.deepEqual(diagnosedDepths({ min_swing_toe_clearance_m: -0.02,
    heel_height_before_strike_m: [-0.01, -0.013] }), { toe: 0.02, heel: 0.013 });
});

test('periodic: the document says so, else E against the search threshold', () => {
  assert.equal(PERIODIC_E_MAX, 3);
  assert.equal(isPeriodicGait({ status: 'complete', periodic: false, global_error: 0.5 }), false);
  assert.equal(isPeriodicGait({ status: 'complete', periodic: true, global_error: 9 }), true);
  assert.equal(isPeriodicGait({ status: 'complete', global_error: 3.0 }), true);
  // an explicit initial state: no search ran, periodic null, judged by E
  assert.equal(isPeriodicGait({ status: 'complete', periodic: null, global_error: 0.5 }), true);
  assert.equal(isPeriodicGait({ status: 'complete', periodic: null, global_error: 36 }), false);
  assert.equal(isPeriodicGait({ status: 'complete', global_error: 3.01 }), false);
  assert.equal(isPeriodicGait({ status: 'complete', global_error: null }), false);
  assert.equal(isPeriodicGait({ status: 'incomplete', global_error: 0.1 }), false);
});
