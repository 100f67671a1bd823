// Gait phases of one PPCLMP cycle (seed Fig. 2-3). The model labels each sample with a phase
// name that says which leg does what ("swing_right", "double_stance_left_front", ...); bare
// labels (SW, DS, SS) are read as the phase of the leg whose toe-off starts the cycle. While one
// leg swings (SW) the other is in single stance (SS); in double stance (DS) both feet are down.

export const PHASES = ['SW', 'DS', 'SS'];
export const PHASE_NAMES = { SW: 'swing', DS: 'double stance', SS: 'single stance' };
const OPPOSITE = { SW: 'SS', SS: 'SW', DS: 'DS' };

/** Normalise a phase label ("sw", "swing", "SW_left"...) to SW, DS or SS (or null). */
export function normalisePhase(label) {
  if (label === null || label === undefined) return null;
  const s = String(label).toUpperCase();
  if (s.startsWith('SW') || s.startsWith('SWING')) return 'SW';
  if (s.startsWith('DS') || s.startsWith('DOUBLE')) return 'DS';
  if (s.startsWith('SS') || s.startsWith('SINGLE') || s.startsWith('STANCE')) return 'SS';
  return null;
}

/** The side a label names for its phase ("swing_left" -> left), or null. */
function namedSide(label) {
  const match = /^(?:sw|swing|ss|single[_ ]?stance|stance)[_ -]?(left|right)\b/i.exec(String(label));
  return match ? match[1].toLowerCase() : null;
}

/** Phase of each leg given the cycle's label and the side whose toe-off starts the cycle. */
export function legPhases(label, startSide = 'right') {
  const own = normalisePhase(label);
  if (!own) return { left: null, right: null };
  if (own === 'DS') return { left: 'DS', right: 'DS' };
  const other = OPPOSITE[own];
  const side = namedSide(label) ?? startSide;
  return side === 'left' ? { left: own, right: other } : { left: other, right: own };
}

/**
 * Contiguous phase blocks of one side: [{phase, t0, t1}], each block ending where the next
 * begins so the shading covers the whole cycle.
 */
export function phaseBlocks(tS, labels, side, startSide = 'right') {
  const blocks = [];
  for (let i = 0; i < tS.length; i += 1) {
    const phase = legPhases(labels[i], startSide)[side];
    const last = blocks[blocks.length - 1];
    if (last && last.phase === phase) last.t1 = tS[i];
    else {
      if (last) last.t1 = tS[i];
      blocks.push({ phase, t0: tS[i], t1: tS[i] });
    }
  }
  return blocks.filter((b) => b.phase !== null && b.t1 > b.t0);
}

/** Text for the phase label of the animation, e.g. "SW left · SS right". */
export function phaseCaption(label, startSide = 'right') {
  const phases = legPhases(label, startSide);
  if (!phases.left) return '–';
  if (phases.left === 'DS') return 'DS (both feet on the ground)';
  return `${phases.left} left · ${phases.right} right`;
}
