"""Shank pitch angle and rate from an adaptive Kalman filter (seed Section 3.2.2, Fig. 3-2).

State ``x = [theta, b]``: shank pitch (seed Eq. 3-7 sign: knee - hip, positive with the shank's
top forward) and the gyroscope's pitch-axis bias. The gyroscope ``gyr_y`` drives the
prediction, ``theta_k+1 = theta_k + ((gyr_k + gyr_k+1) / 2 - b_k) dt`` (trapezoid: no
half-sample lag), and the bias is a random walk. The
measurement is the device's pitch (BNO055 Euler pitch or quaternion) when the session has one,
otherwise the accelerometer inclination ``atan2(-acc_x, acc_z)`` of the specific force less the
sensor's acceleration in a rotation about the ankle (``PitchFilterConfig.ankle_offset_m``). The
filter is adaptive in the measurement noise: an accelerometer angle is trusted less while the
specific force departs from gravity (the largest departure within 0.1 s), while the shank
rotates fast and while it accelerates angularly (the seed's reference [109] adapts to the same
redundancy), and a sample whose innovation exceeds a gate is down-weighted.
``correct_stride_tilt`` (applied by the pipeline, which knows the strides) then removes the
offset that makes the stride-mean world-frame specific force lean. A
Rauch-Tung-Striebel pass smooths the estimate (the session is processed offline), so the angle
at an event does not lag. The rate is ``gyr_y - b``: the seed's "Kalman-filter processed" rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from app.imu.session import ImuSession
from app.numba_cache import use_versioned_numba_cache

G_M_S2 = 9.80665


@dataclass(frozen=True)
class PitchFilterConfig:
    """Noise figures of the filter (defaults suit a BNO055-class IMU at 50-200 Hz)."""

    gyro_noise_deg_s: float = 1.0
    """White noise of the pitch-axis rate, per sample."""
    bias_walk_deg_s_per_sqrt_s: float = 0.02
    """Random walk of the gyroscope bias."""
    orientation_noise_deg: float = 1.5
    """Noise of the device's pitch output."""
    orientation_gate_deg: float = 10.0
    """An orientation innovation beyond this has its variance scaled up by (innov/gate)^2."""
    accel_noise_deg: float = 2.0
    """Noise of the accelerometer inclination at rest."""
    accel_force_deg_per_m_s2: float = 8.0
    """Extra standard deviation per m/s^2 that |specific force| departs from g (adaptive)."""
    accel_rate_deg_per_deg_s: float = 0.15
    """Extra standard deviation per deg/s of shank rate (tangential/centripetal terms)."""
    accel_angacc_deg_per_deg_s2: float = 0.015
    """Extra SD per deg/s^2 of shank angular acceleration: what is left of the tangential term
    r alpha (it tilts the measured gravity by r alpha / g, 0.031 deg per deg/s^2 at r = 0.3 m)
    after the ankle-rotation correction, for a rotation centre 0.15 m off the assumed one
    (a rolling foot, another strap position)."""
    accel_force_window_s: float = 0.1
    """The force departure ``| |a| - g |`` is the largest one within this distance (seconds)
    of the sample, so that a specific force that crosses g while the sensor accelerates
    hard is not taken for a quiet instant (on the forward model at 6.9 N m/deg |a| crosses g
    at toe-off while the inclination is 80 deg off); 0: the sample's own."""
    accel_gate_deg: float = 5.0
    """An accelerometer innovation beyond this has its variance scaled by (innov/gate)^2
    (as for the orientation); 0: off."""
    ankle_offset_m: tuple[float, float] | None = (0.30, 0.05)
    """Where the sensor sits relative to the ankle, (up the shank, behind the shank axis), in
    metres: the accelerometer is first corrected for the tangential and centripetal
    acceleration of a rotation about the ankle (exact in foot-flat stance, where the ankle is
    still; default: a calf strap 0.30 m above the ankle, 5 cm behind the shank, as in
    docs/imu.md); None: no correction."""
    initial_bias_sd_deg_s: float = 5.0
    smooth: bool = True
    """Run the backward Rauch-Tung-Striebel pass (recommended offline)."""


DEFAULT_FILTER = PitchFilterConfig()


@dataclass(frozen=True)
class PitchEstimate:
    """Filtered shank pitch on the session's time base."""

    t_s: np.ndarray
    pitch_deg: np.ndarray
    pitch_rate_deg_s: np.ndarray
    gyro_bias_deg_s: np.ndarray
    pitch_sd_deg: np.ndarray
    source: str
    """``orientation`` (device pitch) or ``accelerometer`` (inclination)."""


def accelerometer_pitch_deg(acc_m_s2: np.ndarray) -> np.ndarray:
    """Inclination of the sensor z axis in the sagittal plane: atan2(-a_x, a_z), degrees.

    At rest the specific force is +g along world up: a_x = -g sin(theta), a_z = g cos(theta).
    """
    acc = np.asarray(acc_m_s2, dtype=float)
    return np.degrees(np.arctan2(-acc[:, 0], acc[:, 2]))


def estimate_pitch(session: ImuSession, config: PitchFilterConfig | None = None) -> PitchEstimate:
    """Shank pitch angle and rate for every sample of ``session`` (adaptive KF + RTS)."""
    cfg = config or DEFAULT_FILTER
    t = np.asarray(session.t_s, dtype=float)
    gyr = np.radians(np.asarray(session.gyr_deg_s[:, 1], dtype=float))
    device_pitch = session.orientation_pitch_deg()
    if device_pitch is not None:
        z = np.radians(device_pitch)
        r = np.full(t.shape, math.radians(cfg.orientation_noise_deg) ** 2)
        gate = math.radians(cfg.orientation_gate_deg)
        source = "orientation"
    else:
        acc = np.asarray(session.acc_m_s2, dtype=float)
        if cfg.ankle_offset_m is not None and t.size > 2:
            acc = acc - _rotation_about_ankle(t, gyr, cfg.ankle_offset_m)
        z = np.radians(accelerometer_pitch_deg(acc))
        force_dev = np.abs(np.linalg.norm(acc, axis=1) - G_M_S2)
        if cfg.accel_force_window_s > 0.0 and t.size > 1:
            half = round(cfg.accel_force_window_s / float(np.median(np.diff(t))))
            force_dev = _running_max(force_dev, half)
        gy = np.asarray(session.gyr_deg_s[:, 1], dtype=float)
        ang_acc = np.abs(np.gradient(gy, t)) if t.size > 2 else np.zeros_like(gy)
        sd_deg = np.sqrt(
            cfg.accel_noise_deg**2
            + (cfg.accel_force_deg_per_m_s2 * force_dev) ** 2
            + (cfg.accel_rate_deg_per_deg_s * np.abs(gy)) ** 2
            + (cfg.accel_angacc_deg_per_deg_s2 * ang_acc) ** 2
        )
        r = np.radians(sd_deg) ** 2
        gate = math.radians(cfg.accel_gate_deg)
        source = "accelerometer"
    q_theta = math.radians(cfg.gyro_noise_deg_s) ** 2
    q_bias = math.radians(cfg.bias_walk_deg_s_per_sqrt_s) ** 2
    theta, bias, var = _kalman_rts(
        t,
        gyr,
        z,
        r,
        gate,
        q_theta,
        q_bias,
        math.radians(cfg.initial_bias_sd_deg_s) ** 2,
        cfg.smooth,
    )
    return PitchEstimate(
        t_s=t,
        pitch_deg=np.degrees(theta),
        pitch_rate_deg_s=np.degrees(gyr - bias),
        gyro_bias_deg_s=np.degrees(bias),
        pitch_sd_deg=np.degrees(np.sqrt(var)),
        source=source,
    )


def stride_tilt_deg(
    t_s: np.ndarray, acc_m_s2: np.ndarray, pitch_deg: np.ndarray, start: int, stop: int
) -> float:
    """Tilt of the stride-mean specific force in the world frame (degrees), samples [start, stop].

    Over a stride of steady walking the sensor ends with the velocity it started with, so the
    mean of its world-frame specific force is gravity alone, vertical; rotated into the world
    with a pitch estimate that is off by a constant d, that mean leans by d (the sign of the
    returned angle is the sign of the pitch error). Independent of where the shank rotates.
    """
    th = np.radians(np.asarray(pitch_deg[start : stop + 1], dtype=float))
    f = np.asarray(acc_m_s2[start : stop + 1], dtype=float)
    fx = f[:, 0] * np.cos(th) + f[:, 2] * np.sin(th)  # world forward
    fy = -f[:, 0] * np.sin(th) + f[:, 2] * np.cos(th)  # world up
    dt = np.diff(np.asarray(t_s[start : stop + 1], dtype=float))
    mx = float(np.sum(0.5 * (fx[1:] + fx[:-1]) * dt))
    my = float(np.sum(0.5 * (fy[1:] + fy[:-1]) * dt))
    return math.degrees(math.atan2(mx, my))


def correct_stride_tilt(
    estimate: PitchEstimate,
    acc_m_s2: np.ndarray,
    stride_bounds_s: list[tuple[float, float]],
    *,
    median_of: int = 5,
) -> PitchEstimate:
    """Remove the slowly varying pitch offset that the accelerometer inclination leaves.

    ``stride_bounds_s``: consecutive (start, end) times of walking strides (the pipeline uses
    mid-stance to mid-stance), in bouts (a stride whose start is not the previous one's end
    begins a new bout). Each stride gives ``stride_tilt_deg``; the offset at a stride's centre
    is the median over ``median_of`` neighbouring strides of the same bout (one stride that
    speeds up or slows down, as at gait initiation, does not set it), interpolated between
    centres and held beyond the first and last. The rate is unchanged. With no stride, the
    estimate is returned as it is.
    """
    if not stride_bounds_s:
        return estimate
    t = estimate.t_s
    tilts, centres, bout = [], [], []
    b = 0
    for k, (a_s, e_s) in enumerate(stride_bounds_s):
        if k and abs(stride_bounds_s[k - 1][1] - a_s) > 1e-9:
            b += 1
        i, j = np.searchsorted(t, [a_s, e_s])
        j = min(int(j), t.size - 1)
        if j - int(i) < 3:
            continue
        tilts.append(stride_tilt_deg(t, acc_m_s2, estimate.pitch_deg, int(i), j))
        centres.append(0.5 * (a_s + e_s))
        bout.append(b)
    if not tilts:
        return estimate
    tilt = np.asarray(tilts)
    bout_a = np.asarray(bout)
    half = max(median_of // 2, 0)
    offset = np.empty_like(tilt)
    for k in range(tilt.size):
        same = np.flatnonzero(bout_a == bout_a[k])
        lo = max(int(np.searchsorted(same, k)) - half, 0)
        sel = same[lo : lo + 2 * half + 1]
        offset[k] = float(np.median(tilt[sel]))
    correction = np.interp(t, np.asarray(centres), offset)
    return PitchEstimate(
        t_s=t,
        pitch_deg=estimate.pitch_deg - correction,
        pitch_rate_deg_s=estimate.pitch_rate_deg_s,
        gyro_bias_deg_s=estimate.gyro_bias_deg_s,
        pitch_sd_deg=estimate.pitch_sd_deg,
        source=estimate.source,
    )


def _rotation_about_ankle(
    t: np.ndarray, w_rad_s: np.ndarray, offset_m: tuple[float, float]
) -> np.ndarray:
    """Sensor-frame acceleration (x, y, z) of the sensor point rotating about a fixed ankle.

    r = (-behind, 0, up) from the ankle in the sensor frame; a = alpha x r - w^2 r with the
    rotation about +y at the pitch rate (Dejnabadi et al. 2005 move the accelerometer to the
    joint centre the same way)."""
    up, behind = offset_m
    rx, rz = -float(behind), float(up)
    alpha = np.gradient(w_rad_s, t)
    w2 = w_rad_s**2
    out = np.zeros((t.size, 3))
    out[:, 0] = alpha * rz - w2 * rx
    out[:, 2] = -alpha * rx - w2 * rz
    return out


def _running_max(x: np.ndarray, half: int) -> np.ndarray:
    """Maximum of x over [k - half, k + half] for every k."""
    if half <= 0:
        return x
    from scipy.ndimage import maximum_filter1d

    return maximum_filter1d(x, size=2 * half + 1, mode="nearest")


use_versioned_numba_cache()  # before the first @njit: one cache per version of the sources


@njit(cache=True)
def _kalman_rts(t, gyr, z, r, gate, q_theta, q_bias, p_bias0, smooth):  # pragma: no cover
    # Compiled by numba; exercised through estimate_pitch in the tests.
    n = t.shape[0]
    xf = np.empty((n, 2))
    pf = np.empty((n, 3))  # P00, P01, P11 after the update
    xp = np.empty((n, 2))
    pp = np.empty((n, 3))  # predicted
    th = z[0]
    b = 0.0
    p00 = r[0]
    p01 = 0.0
    p11 = p_bias0
    for k in range(n):
        if k > 0:
            dt = t[k] - t[k - 1]
            th = th + (0.5 * (gyr[k - 1] + gyr[k]) - b) * dt
            # F = [[1, -dt], [0, 1]]; Q = diag(q_theta dt^2 per sample-noise, q_bias dt)
            n00 = p00 - 2.0 * dt * p01 + dt * dt * p11 + q_theta * dt * dt
            n01 = p01 - dt * p11
            n11 = p11 + q_bias * dt
            p00, p01, p11 = n00, n01, n11
        xp[k, 0] = th
        xp[k, 1] = b
        pp[k, 0] = p00
        pp[k, 1] = p01
        pp[k, 2] = p11
        innov = z[k] - th
        # keep the innovation on the principal branch of the angle
        innov = (innov + math.pi) % (2.0 * math.pi) - math.pi
        rk = r[k]
        # the gate widens while the state itself is uncertain (start, long gaps)
        g = max(gate, 3.0 * math.sqrt(p00))
        if gate > 0.0 and abs(innov) > g:
            rk = rk * (innov / g) ** 2
        s = p00 + rk
        k0 = p00 / s
        k1 = p01 / s
        th = th + k0 * innov
        b = b + k1 * innov
        u00 = (1.0 - k0) * p00
        u01 = (1.0 - k0) * p01
        u11 = p11 - k1 * p01
        p00, p01, p11 = u00, u01, u11
        xf[k, 0] = th
        xf[k, 1] = b
        pf[k, 0] = p00
        pf[k, 1] = p01
        pf[k, 2] = p11
    theta = xf[:, 0].copy()
    bias = xf[:, 1].copy()
    var = pf[:, 0].copy()
    if not smooth:
        return theta, bias, var
    s_th = xf[n - 1, 0]
    s_b = xf[n - 1, 1]
    s00 = pf[n - 1, 0]
    s01 = pf[n - 1, 1]
    s11 = pf[n - 1, 2]
    for k in range(n - 2, -1, -1):
        dt = t[k + 1] - t[k]
        # C = P_f F^T P_p(k+1)^-1
        a00 = pf[k, 0]
        a01 = pf[k, 1]
        a11 = pf[k, 2]
        # P_f F^T with F^T = [[1, 0], [-dt, 1]]
        m00 = a00 - dt * a01
        m01 = a01
        m10 = a01 - dt * a11
        m11 = a11
        b00 = pp[k + 1, 0]
        b01 = pp[k + 1, 1]
        b11 = pp[k + 1, 2]
        det = b00 * b11 - b01 * b01
        i00 = b11 / det
        i01 = -b01 / det
        i11 = b00 / det
        c00 = m00 * i00 + m01 * i01
        c01 = m00 * i01 + m01 * i11
        c10 = m10 * i00 + m11 * i01
        c11 = m10 * i01 + m11 * i11
        d0 = s_th - xp[k + 1, 0]
        d1 = s_b - xp[k + 1, 1]
        n_th = xf[k, 0] + c00 * d0 + c01 * d1
        n_b = xf[k, 1] + c10 * d0 + c11 * d1
        e00 = s00 - b00
        e01 = s01 - b01
        e11 = s11 - b11
        # P_s = P_f + C (P_s(k+1) - P_p(k+1)) C^T
        t00 = c00 * e00 + c01 * e01
        t01 = c00 * e01 + c01 * e11
        t10 = c10 * e00 + c11 * e01
        t11 = c10 * e01 + c11 * e11
        s00 = a00 + t00 * c00 + t01 * c01
        s01 = a01 + t00 * c10 + t01 * c11
        s11 = a11 + t10 * c10 + t11 * c11
        s_th = n_th
        s_b = n_b
        theta[k] = s_th
        bias[k] = s_b
        var[k] = s00
    return theta, bias, var
