// The forward model's known limits as the dashboard states them (docs/model.md section 6): the
// swing foot passes below the ground (the model has no swing-foot clearance mechanism), and a
// search may end on a non-periodic gait (its smallest E). Pure functions (node tests).
import { bodyPoints } from './geometry.js';
import { legPhases, phaseBlocks } from './phases.js';

/** The largest global error E of a periodic gait: app.model.search.PERIODIC_E_MAX (a test
 * checks that the two agree). The verdict is the document's own `periodic` where it says (the
 * what-if points, the simulate document after a search); this is the fallback for documents
 * without it (stored before the simulate document carried it) and the demo's explanation. */
export const PERIODIC_E_MAX = 3.0;

/** The model measures clearance from this long after each toe-off on (app/model/kernel.py):
 * the toe that just pushed off is still at the ground then. */
export const SWING_SETTLE_S = 0.05;

/** Depths are shown in whole millimetres; one that rounds to 0 mm is not reported. */
export const mm = (metres) => Math.round(metres * 1000);

/** True when a depth (m, positive below the ground) is worth reporting (>= 1 mm rounded). */
export const isBelow = (depthM) => typeof depthM === 'number' && mm(depthM) >= 1;

/**
 * The deepest points of the swinging feet below the ground (y = 0) over a trajectory, from the
 * foot points the figure draws: {toe, heel}, each {depthM, side, t, index, fraction} (depth
 * positive below the ground; fraction = where in that leg's swing, 0 toe-off .. 1 heel strike)
 * or null when that point stays on or above the ground in every swing after its first
 * SWING_SETTLE_S.
 */
export function swingPenetration(anthropometry, trajectory, startSide) {
  const { t_s: tS, theta_deg: theta, hip_xy_m: hipXY, phase } = trajectory;
  const deepest = { toe: null, heel: null };
  for (const side of ['left', 'right']) {
    const swings = phaseBlocks(tS, phase, side, startSide).filter((b) => b.phase === 'SW');
    for (let i = 0; i < tS.length; i += 1) {
      if (legPhases(phase[i], startSide)[side] !== 'SW') continue;
      const block = swings.find((b) => tS[i] >= b.t0 && tS[i] <= b.t1);
      if (!block || tS[i] < block.t0 + SWING_SETTLE_S) continue;
      const points = bodyPoints(anthropometry, theta[i], hipXY[i]);
      for (const part of ['toe', 'heel']) {
        const depthM = -points[`${part}_${side}`][1];
        if (depthM > 0 && (!deepest[part] || depthM > deepest[part].depthM)) {
          const fraction = (tS[i] - block.t0) / (block.t1 - block.t0);
          deepest[part] = { depthM, side, t: tS[i], index: i, fraction };
        }
      }
    }
  }
  return deepest;
}

/** The forward pass's own clearance diagnostics as depths below the ground (m, positive
 * below), or null where the document does not carry them: toe = -min_swing_toe_clearance_m,
 * heel = -(lowest heel_height_before_strike_m). */
export function diagnosedDepths(diagnostics) {
  const d = diagnostics || {};
  const clearance = d.min_swing_toe_clearance_m;
  const heels = (d.heel_height_before_strike_m || []).filter((h) => typeof h === 'number');
  return {
    toe: typeof clearance === 'number' ? -clearance : null,
    heel: heels.length ? -Math.min(...heels) : null,
  };
}

function whenInSwing(fraction) {
  if (typeof fraction !== 'number') return 'during the swing';
  if (fraction < 0.3) return 'early in the swing';
  if (fraction > 0.7) return 'late in the swing';
  return 'at mid-swing';
}

/**
 * The caption about the swing foot below the ground, or null when it clears the ground.
 * `estimate` is swingPenetration's answer (what the animation draws); `diagnostics` the forward
 * result's, when the payload has them. Their depths are the model's own, measured at every
 * integration step rather than only at the drawn samples, so they are stated, with the drawn
 * depth added when that is 2 mm or more shallower; a drawn depth deeper than the diagnostic is
 * stated instead (the figure must not show more than the text says). Returns {text, toeMm,
 * heelMm, drawnToeMm, source: 'diagnostics' | 'trajectory'}.
 */
export function clearanceNote(estimate, diagnostics) {
  const diagnosed = diagnosedDepths(diagnostics);
  const source = diagnosed.toe !== null ? 'diagnostics' : 'trajectory';
  const drawnToe = estimate?.toe?.depthM ?? 0;
  const drawnHeel = estimate?.heel?.depthM ?? 0;
  const toe = Math.max(diagnosed.toe ?? 0, drawnToe);
  const heel = Math.max(diagnosed.heel ?? 0, drawnHeel);
  if (!isBelow(toe) && !isBelow(heel)) return null;
  const parts = ['Model limitation: '];
  // the diagnostic's heel is its height at the strike; the drawn one its lowest in the swing
  const heelWhen = diagnosed.heel !== null && diagnosed.heel >= drawnHeel ? 'at heel strike'
    : whenInSwing(estimate?.heel?.fraction);
  if (isBelow(toe)) {
    parts.push(`the swing toe passes ${mm(toe)} mm below the floor ${whenInSwing(estimate?.toe?.fraction)}`);
    if (isBelow(heel)) parts.push(` and the heel ${mm(heel)} mm ${heelWhen}`);
  } else {
    parts.push(`the swing heel passes ${mm(heel)} mm below the floor ${heelWhen}`);
  }
  parts.push(' (the model has no toe-clearance mechanism).');
  if (isBelow(toe) && mm(toe) - mm(drawnToe) >= 2) {
    parts.push(` The animation's samples show ${mm(drawnToe)} mm.`);
  }
  parts.push(" Step lengths and times are still computed from the feet's positions at heel strike.");
  return { text: parts.join(''), toeMm: mm(toe), heelMm: mm(heel), drawnToeMm: mm(drawnToe), source };
}

/** Whether a forward result is a periodic gait: its own `periodic` when it says (what-if
 * points, the simulate document of a search), else a complete cycle with global error
 * E <= PERIODIC_E_MAX (a simulate document from before it carried `periodic`, or one from an
 * explicit initial state, whose `periodic` is null). */
export function isPeriodicGait(result) {
  if (!result || (result.status && result.status !== 'complete')) return false;
  if (typeof result.periodic === 'boolean') return result.periodic;
  return typeof result.global_error === 'number' && result.global_error <= PERIODIC_E_MAX;
}
