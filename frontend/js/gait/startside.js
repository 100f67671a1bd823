// Which leg's toe-off starts a cycle: from the payload when it says, else from the geometry.
import { inferStartSide } from './geometry.js';
import { normalisePhase } from './phases.js';

export function startSideOf(payload) {
  const stated = payload.start_side || payload.trajectory?.start_side;
  if (stated === 'left' || stated === 'right') return stated;
  return inferStartSide(payload.anthropometry, payload.trajectory,
    (label) => normalisePhase(label) === 'SW');
}
