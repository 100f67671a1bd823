// Planar stick-figure geometry of the PPCLMP model (seed Fig. 2-2), world frame: x forward,
// y up, ground at y = 0, lengths in metres, joint angles in degrees (model-notes conventions):
//   hip   = thigh from the downward vertical, flexion (thigh forward) positive;
//   knee  = flexion positive, so the shank's absolute angle is hip - knee;
//   ankle = dorsiflexion positive, 0 with the foot perpendicular to the shank, so the foot's
//           pitch (toes up, counter-clockwise) is (hip - knee) + ankle.
// The ankle joint sits `ankle_height_m` above the sole; the heel is `heel_length_m` behind the
// ankle along the sole and the toe `foot_length_m - heel_length_m` in front of it.

const DEG = Math.PI / 180;

/** Unit vector pointing "down" a segment whose absolute angle from the downward vertical is a. */
function down(angleDeg) {
  const a = angleDeg * DEG;
  return [Math.sin(a), -Math.cos(a)];
}

function add(p, v, scale) {
  return [p[0] + v[0] * scale, p[1] + v[1] * scale];
}

/** Points of one leg from the hip position and that leg's (hip, knee, ankle) angles. */
export function legPoints(hip, angles, anthropometry) {
  const [hipDeg, kneeDeg, ankleDeg] = angles;
  const a = anthropometry;
  const thigh = hipDeg;
  const shank = hipDeg - kneeDeg;
  const footPitch = (shank + ankleDeg) * DEG;
  const knee = add(hip, down(thigh), a.upper_leg_m);
  const ankle = add(knee, down(shank), a.lower_leg_m);
  const forward = [Math.cos(footPitch), Math.sin(footPitch)];
  const footDown = [Math.sin(footPitch), -Math.cos(footPitch)];
  const sole = add(ankle, footDown, a.ankle_height_m);
  const heel = add(sole, forward, -a.heel_length_m);
  const toe = add(sole, forward, a.foot_length_m - a.heel_length_m);
  return { hip, knee, ankle, heel, toe };
}

/**
 * All body points for one sample: `theta` is the six-angle state (theta_11..theta_23, degrees),
 * `hipXY` the hip position [x, y] in metres. Mirrors app.model.kinematics.body_points.
 */
export function bodyPoints(anthropometry, theta, hipXY) {
  const left = legPoints(hipXY, theta.slice(0, 3), anthropometry);
  const right = legPoints(hipXY, theta.slice(3, 6), anthropometry);
  return {
    hip: hipXY,
    knee_left: left.knee, ankle_left: left.ankle, heel_left: left.heel, toe_left: left.toe,
    knee_right: right.knee, ankle_right: right.ankle, heel_right: right.heel,
    toe_right: right.toe,
  };
}

/** Axis-aligned bounds {minX, maxX, minY, maxY} of every point over a whole trajectory. */
export function trajectoryBounds(anthropometry, thetaDeg, hipXY) {
  const bounds = { minX: Infinity, maxX: -Infinity, minY: 0, maxY: -Infinity };
  for (let i = 0; i < thetaDeg.length; i += 1) {
    const points = bodyPoints(anthropometry, thetaDeg[i], hipXY[i]);
    for (const [x, y] of Object.values(points)) {
      bounds.minX = Math.min(bounds.minX, x);
      bounds.maxX = Math.max(bounds.maxX, x);
      bounds.minY = Math.min(bounds.minY, y);
      bounds.maxY = Math.max(bounds.maxY, y);
    }
  }
  return bounds;
}

/**
 * A world-to-canvas transform that fits `bounds` (plus `marginM` metres each side) into a
 * width x height canvas with equal scale on both axes; y flipped so up is up.
 */
export function fitTransform(bounds, width, height, marginM = 0.1) {
  const spanX = bounds.maxX - bounds.minX + 2 * marginM;
  const spanY = bounds.maxY - bounds.minY + 2 * marginM;
  const scale = Math.min(width / spanX, height / spanY);
  const offsetX = (width - spanX * scale) / 2 - (bounds.minX - marginM) * scale;
  const offsetY = height - (height - spanY * scale) / 2 + (bounds.minY - marginM) * scale;
  return {
    scale,
    toCanvas: ([x, y]) => [offsetX + x * scale, offsetY - y * scale],
  };
}

/**
 * Transform that keeps the figure large: the vertical extent fills the canvas; when the
 * whole walk is wider than the canvas at that scale, the view follows `centreX` (the hip).
 */
export function followTransform(bounds, width, height, centreX, marginM = 0.08) {
  const spanY = bounds.maxY - bounds.minY + 2 * marginM;
  const scale = height / spanY;
  const spanX = bounds.maxX - bounds.minX + 2 * marginM;
  if (spanX * scale <= width) return fitTransform(bounds, width, height, marginM);
  const offsetX = width / 2 - centreX * scale;
  const offsetY = height + (bounds.minY - marginM) * scale;
  return { scale, toCanvas: ([x, y]) => [offsetX + x * scale, offsetY - y * scale] };
}

/** Index of the last sample with t <= time (binary search; t ascending). */
export function sampleIndexAt(tS, time) {
  let lo = 0;
  let hi = tS.length - 1;
  if (time <= tS[0]) return 0;
  if (time >= tS[hi]) return hi;
  while (hi - lo > 1) {
    const mid = (lo + hi) >> 1;
    if (tS[mid] <= time) lo = mid;
    else hi = mid;
  }
  return lo;
}

/** Linear interpolation of the state and hip position at `time`. */
export function stateAt(trajectory, time) {
  const { t_s: tS, theta_deg: theta, hip_xy_m: hipXY } = trajectory;
  const i = sampleIndexAt(tS, time);
  const j = Math.min(i + 1, tS.length - 1);
  const span = tS[j] - tS[i];
  const w = span > 0 ? Math.min(1, Math.max(0, (time - tS[i]) / span)) : 0;
  const lerp = (a, b) => a.map((v, k) => v + (b[k] - v) * w);
  return { index: i, theta: lerp(theta[i], theta[j]), hip: lerp(hipXY[i], hipXY[j]) };
}

/**
 * The side whose toe-off starts the cycle, when the trajectory does not say: during the first
 * SW block that leg's foot is off the ground, so its lowest foot point is the higher one.
 */
export function inferStartSide(anthropometry, trajectory, isSwing) {
  const { theta_deg: theta, hip_xy_m: hipXY, phase } = trajectory;
  const swing = [];
  for (let i = 0; i < phase.length; i += 1) {
    if (isSwing(phase[i])) swing.push(i);
    else if (swing.length) break;
  }
  if (!swing.length) return 'right';
  const i = swing[Math.floor(swing.length / 2)];
  const p = bodyPoints(anthropometry, theta[i], hipXY[i]);
  const lowest = (side) => Math.min(p[`heel_${side}`][1], p[`toe_${side}`][1]);
  return lowest('left') > lowest('right') ? 'left' : 'right';
}
