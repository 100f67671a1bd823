"""What an IMU on the AFO calf records, from planar segment kinematics (a forward IMU model).

Input: time, the shank's absolute angle from the downward vertical (``phi = hip - knee``, the
ankle forward of the knee positive) and the sensor point's world position (x forward, y up),
optionally a heading for turns. Output: an :class:`ImuSession` in the seed's sensor frame
(Fig. 3-1): shank pitch ``theta = -phi`` (Eq. 3-7 sign), sensor z along the shank towards the
knee ``(sin theta, cos theta)``, sensor x anterior ``(cos theta, -sin theta)``. With the sensor
rotation ``R = Rz(heading) Ry(theta)``:

- accelerometer = ``Ry(theta)^T (a + g e_up)`` (specific force; +g on z when standing),
- gyroscope = ``(-sin theta psi', theta', cos theta psi')`` (deg/s),
- orientation = BNO055-style Euler (yaw, pitch, roll) or the quaternion of ``R``,

plus white noise, constant bias, gyroscope bias random walk and quantisation (BNO055 LSBs).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from app.errors import InputError
from app.imu.session import ImuSession, SessionMetadata, euler_to_quaternion

G_M_S2 = 9.80665


@dataclass(frozen=True)
class SegmentKinematics:
    """Planar kinematics of the instrumented shank on a (possibly non-uniform) time base."""

    t_s: np.ndarray
    shank_angle_deg: np.ndarray
    """Absolute shank angle from the downward vertical, ankle forward positive (hip - knee)."""
    sensor_xy_m: np.ndarray
    """(n, 2) world position of the sensor point: x forward, y up."""
    heading_deg: np.ndarray | None = None
    """Walking direction (rotation about world up), for turns; 0 when absent."""
    shank_rate_deg_s: np.ndarray | None = None
    """The shank angle's rate (deg/s) where the source knows it (the forward model's joint
    rates); None: differentiated from the angle. A gyroscope measures the rate itself, and a
    numerical derivative of a sampled angle is biased where the angular acceleration jumps (at
    toe-off by ~(jump x step)/4: 20 deg/s for 16 000 deg/s^2 on a 5 ms grid)."""

    def __post_init__(self) -> None:
        n = len(self.t_s)
        if n < 3:
            raise InputError("kinematics need at least 3 samples", field="t_s")
        if np.any(np.diff(self.t_s) <= 0):
            raise InputError("kinematics time must increase", field="t_s")
        if len(self.shank_angle_deg) != n or np.shape(self.sensor_xy_m) != (n, 2):
            raise InputError("kinematics arrays must share the time base", field="sensor_xy_m")
        if self.heading_deg is not None and len(self.heading_deg) != n:
            raise InputError("heading must share the time base", field="heading_deg")
        if self.shank_rate_deg_s is not None and len(self.shank_rate_deg_s) != n:
            raise InputError("the shank rate must share the time base", field="shank_rate_deg_s")

    def angle_rate_deg_s(self) -> np.ndarray:
        """The shank angle's rate: :attr:`shank_rate_deg_s`, or the angle's derivative."""
        if self.shank_rate_deg_s is not None:
            return np.asarray(self.shank_rate_deg_s, dtype=float)
        return _derivative(self.t_s, np.asarray(self.shank_angle_deg, dtype=float))


@dataclass(frozen=True)
class ImuNoise:
    """Sensor imperfections (defaults: a BNO055-class IMU)."""

    acc_noise_m_s2: float = 0.05
    gyr_noise_deg_s: float = 0.5
    acc_bias_m_s2: float = 0.1
    """Standard deviation of the constant accelerometer bias, per axis."""
    gyr_bias_deg_s: float = 1.0
    """Standard deviation of the constant gyroscope bias, per axis."""
    gyr_bias_walk_deg_s_per_sqrt_s: float = 0.01
    orientation_noise_deg: float = 0.5
    quantize: bool = True
    """Round to BNO055 LSBs: 0.01 m/s^2, 1/16 deg/s, 1/16 deg."""

    @staticmethod
    def none() -> ImuNoise:
        """A perfect sensor."""
        return ImuNoise(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False)

    def scaled(self, factor: float) -> ImuNoise:
        """All noise and bias figures times ``factor``."""
        return replace(
            self,
            acc_noise_m_s2=self.acc_noise_m_s2 * factor,
            gyr_noise_deg_s=self.gyr_noise_deg_s * factor,
            acc_bias_m_s2=self.acc_bias_m_s2 * factor,
            gyr_bias_deg_s=self.gyr_bias_deg_s * factor,
            gyr_bias_walk_deg_s_per_sqrt_s=self.gyr_bias_walk_deg_s_per_sqrt_s * factor,
            orientation_noise_deg=self.orientation_noise_deg * factor,
        )


def _derivative(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.gradient(y, t, axis=0, edge_order=2)


def prepend_standing(
    kin: SegmentKinematics, *, standing_s: float, transition_s: float = 1.0
) -> SegmentKinematics:
    """Add a quiet-standing stretch (shank vertical) and a smooth move into the first sample.

    The transition is a quintic from rest to the first sample's angle, position and velocity,
    so the accelerometer and gyroscope see no jump. ``standing_s`` may be 0.
    """
    if standing_s < 0 or transition_s <= 0:
        raise InputError("standing_s must be >= 0 and transition_s > 0", field="standing_s")
    t0 = float(kin.t_s[0])
    dt = float(np.median(np.diff(kin.t_s)))
    n_tr = max(round(transition_s / dt), 2)
    n_st = round(standing_s / dt)
    tau = np.arange(1, n_tr + 1)[::-1] * dt  # time before the first sample
    s = 1.0 - tau / (n_tr * dt)  # 0 at the start of the transition, -> 1 at the first sample
    T = n_tr * dt

    def quintic_coefficients(p0: float, p1: float, v1: float) -> tuple[float, float, float]:
        # rest at s=0 (position p0, zero velocity and acceleration); p1, v1, zero accel at s=1:
        # h(s) = a3 s^3 + a4 s^4 + a5 s^5 with h(1)=d, h'(1)=v, h''(1)=0
        d = p1 - p0
        v = v1 * T
        return 10 * d - 4 * v, -15 * d + 7 * v, 6 * d - 3 * v

    def quintic(p0: float, p1: float, v1: float) -> np.ndarray:
        a3, a4, a5 = quintic_coefficients(p0, p1, v1)
        return p0 + a3 * s**3 + a4 * s**4 + a5 * s**5

    def quintic_rate(p0: float, p1: float, v1: float) -> np.ndarray:
        a3, a4, a5 = quintic_coefficients(p0, p1, v1)
        return (3 * a3 * s**2 + 4 * a4 * s**3 + 5 * a5 * s**4) / T

    ang = np.asarray(kin.shank_angle_deg, dtype=float)
    xy = np.asarray(kin.sensor_xy_m, dtype=float)
    rate = kin.angle_rate_deg_s()
    v_ang = float(rate[0])
    v_xy = _derivative(kin.t_s, xy)[0]
    # standing: shank vertical, the sensor at the same height above the ankle as when walking
    length = _sensor_height_estimate(kin)
    x_stand = xy[0, 0] - v_xy[0] * T * 0.5
    tr_ang = quintic(0.0, ang[0], v_ang)
    tr_x = quintic(x_stand, xy[0, 0], v_xy[0])
    tr_y = quintic(length, xy[0, 1], v_xy[1])
    st_t = t0 - T - np.arange(n_st, 0, -1) * dt
    head = kin.heading_deg
    return SegmentKinematics(
        t_s=np.concatenate([st_t, t0 - tau, kin.t_s]),
        shank_angle_deg=np.concatenate([np.zeros(n_st), tr_ang, ang]),
        sensor_xy_m=np.vstack(
            [
                np.column_stack([np.full(n_st, x_stand), np.full(n_st, length)]),
                np.column_stack([tr_x, tr_y]),
                xy,
            ]
        ),
        heading_deg=None if head is None else np.concatenate([np.full(n_st + n_tr, head[0]), head]),
        shank_rate_deg_s=None if kin.shank_rate_deg_s is None else np.concatenate(
            [np.zeros(n_st), quintic_rate(0.0, ang[0], v_ang), rate]),
    )


def _sensor_height_estimate(kin: SegmentKinematics) -> float:
    """Standing sensor height: the highest the sensor point gets while walking."""
    return float(np.max(kin.sensor_xy_m[:, 1]))


def imu_from_kinematics(
    kin: SegmentKinematics,
    *,
    sample_rate_hz: float = 100.0,
    noise: ImuNoise | None = None,
    rng: np.random.Generator | None = None,
    orientation: str | None = "euler",
    metadata: SessionMetadata | None = None,
    source_name: str = "synthetic",
) -> ImuSession:
    """Sample what a calf IMU would record along ``kin`` (see the module docstring).

    ``orientation``: ``"euler"`` (yaw/pitch/roll columns), ``"quaternion"`` or ``None``.
    """
    if orientation not in ("euler", "quaternion", None):
        raise InputError("orientation must be euler, quaternion or None", field="orientation")
    if sample_rate_hz <= 0:
        raise InputError("sample_rate_hz must be positive", field="sample_rate_hz")
    noise = noise or ImuNoise()
    rng = rng or np.random.default_rng(0)
    t_in = np.asarray(kin.t_s, dtype=float)
    theta_in = -np.asarray(kin.shank_angle_deg, dtype=float)  # pitch, Eq. 3-7 sign
    xy_in = np.asarray(kin.sensor_xy_m, dtype=float)
    head_in = np.zeros_like(t_in) if kin.heading_deg is None else np.asarray(kin.heading_deg, float)
    acc_in = _derivative(t_in, _derivative(t_in, xy_in))
    rate_in = -kin.angle_rate_deg_s()
    head_rate_in = _derivative(t_in, head_in)

    n = int(np.floor((t_in[-1] - t_in[0]) * sample_rate_hz + 1e-9)) + 1
    t = t_in[0] + np.arange(n) / sample_rate_hz
    theta = np.interp(t, t_in, theta_in)
    rate = np.interp(t, t_in, rate_in)
    head = np.interp(t, t_in, head_in)
    head_rate = np.interp(t, t_in, head_rate_in)
    ax = np.interp(t, t_in, acc_in[:, 0])
    ay = np.interp(t, t_in, acc_in[:, 1]) + G_M_S2
    th = np.radians(theta)
    c, s = np.cos(th), np.sin(th)
    acc = np.column_stack([c * ax - s * ay, np.zeros(n), s * ax + c * ay])
    gyr = np.column_stack([-s * head_rate, rate, c * head_rate])

    acc = (
        acc
        + rng.normal(0.0, noise.acc_bias_m_s2, 3)
        + rng.normal(0.0, noise.acc_noise_m_s2, (n, 3))
    )
    walk = np.cumsum(
        rng.normal(0.0, noise.gyr_bias_walk_deg_s_per_sqrt_s / np.sqrt(sample_rate_hz), (n, 3)),
        axis=0,
    )
    gyr = (
        gyr
        + rng.normal(0.0, noise.gyr_bias_deg_s, 3)
        + walk
        + rng.normal(0.0, noise.gyr_noise_deg_s, (n, 3))
    )
    euler = quat = None
    if orientation is not None:
        o = noise.orientation_noise_deg
        yaw = (head + rng.normal(0.0, o, n) + 180.0) % 360.0 - 180.0
        pitch = theta + rng.normal(0.0, o, n)
        roll = rng.normal(0.0, o, n)
        if orientation == "euler":
            euler = np.column_stack([yaw, pitch, roll])
        else:
            quat = euler_to_quaternion(yaw, pitch, roll)
    if noise.quantize:
        acc = np.round(acc / 0.01) * 0.01
        gyr = np.round(gyr * 16.0) / 16.0
        if euler is not None:
            euler = np.round(euler * 16.0) / 16.0
        if quat is not None:
            quat = np.round(quat * 2.0**14) / 2.0**14
            quat = quat / np.linalg.norm(quat, axis=1)[:, None]
    meta = metadata or SessionMetadata(sample_rate_hz=sample_rate_hz, placement="afo_calf")
    return ImuSession(
        t_s=t - t[0],
        acc_m_s2=acc,
        gyr_deg_s=gyr,
        euler_deg=euler,
        quat_wxyz=quat,
        metadata=meta,
        source_name=source_name,
    )


CSV_FLOAT_FORMAT = {"t_s": "%.4f", "acc": "%.4f", "gyr": "%.4f", "euler": "%.4f", "quat": "%.6f"}


def session_to_csv(session: ImuSession) -> str:
    """The canonical CSV form of a session (metadata as ``# key: value`` lines)."""
    meta = session.metadata.to_dict()
    lines = [f"# {k}: {v}" for k, v in meta.items() if v is not None]
    names = [
        "t_s",
        "acc_x_m_s2",
        "acc_y_m_s2",
        "acc_z_m_s2",
        "gyr_x_deg_s",
        "gyr_y_deg_s",
        "gyr_z_deg_s",
    ]
    blocks = [session.t_s[:, None], session.acc_m_s2, session.gyr_deg_s]
    fmts = ["%.4f"] * 7
    if session.mag_uT is not None:
        names += ["mag_x_uT", "mag_y_uT", "mag_z_uT"]
        blocks.append(session.mag_uT)
        fmts += ["%.3f"] * 3
    if session.euler_deg is not None:
        names += ["yaw_deg", "pitch_deg", "roll_deg"]
        blocks.append(session.euler_deg)
        fmts += ["%.4f"] * 3
    if session.quat_wxyz is not None:
        names += ["qw", "qx", "qy", "qz"]
        blocks.append(session.quat_wxyz)
        fmts += ["%.6f"] * 4
    data = np.hstack(blocks)
    fmt = ",".join(fmts)
    body = "\n".join(fmt % tuple(row) for row in data)
    return "\n".join([*lines, ",".join(names), body]) + "\n"


def session_to_json(session: ImuSession, *, rows: bool = False) -> dict:
    """The JSON form of a session (channels as arrays, or as rows)."""
    channels: dict[str, np.ndarray] = {"t_s": session.t_s}
    for j, a in enumerate("xyz"):
        channels[f"acc_{a}_m_s2"] = session.acc_m_s2[:, j]
    for j, a in enumerate("xyz"):
        channels[f"gyr_{a}_deg_s"] = session.gyr_deg_s[:, j]
    if session.mag_uT is not None:
        for j, a in enumerate("xyz"):
            channels[f"mag_{a}_uT"] = session.mag_uT[:, j]
    if session.euler_deg is not None:
        for j, name in enumerate(("yaw_deg", "pitch_deg", "roll_deg")):
            channels[name] = session.euler_deg[:, j]
    if session.quat_wxyz is not None:
        for j, name in enumerate(("qw", "qx", "qy", "qz")):
            channels[name] = session.quat_wxyz[:, j]
    meta = {k: v for k, v in session.metadata.to_dict().items() if v is not None}
    doc: dict = {"format": "afogait-imu-session", "version": 1, "metadata": meta}
    if rows:
        doc["columns"] = list(channels)
        doc["rows"] = np.column_stack(list(channels.values())).tolist()
    else:
        doc["channels"] = {k: v.tolist() for k, v in channels.items()}
    return doc


@dataclass(frozen=True)
class AnalyticWalk:
    """Kinematics of a closed-form walking shank, with its exact events (for tests, bench)."""

    kinematics: SegmentKinematics
    to_t_s: np.ndarray
    hs_t_s: np.ndarray
    pitch_to_deg: np.ndarray
    pitch_hs_deg: np.ndarray
    turning: np.ndarray
    """Per cycle (TO_k -> TO_k+1): True when the walker turns during it."""


def analytic_walk(
    n_cycles: int,
    *,
    swing_s: float = 0.40,
    stance_s: float = 0.65,
    pitch_to_deg: float = 50.0,
    pitch_hs_deg: float = -15.0,
    rate_to_deg_s: float = 150.0,
    rate_hs_deg_s: float = 120.0,
    jitter: float = 0.05,
    turn_cycles: tuple[int, ...] = (),
    turn_deg_per_cycle: float = 60.0,
    sensor_above_ankle_m: float = 0.30,
    sensor_behind_shank_m: float = 0.05,
    ankle_height_m: float = 0.08,
    dt_s: float = 0.002,
    rng: np.random.Generator | None = None,
) -> AnalyticWalk:
    """A periodic-ish walk whose shank pitch rate has its local minima exactly at TO and HS.

    The forward-swing rate ``s = -dtheta/dt`` is a raised-cosine blend in each phase: it starts
    and ends each phase at ``-rate_to`` (TO) or ``-rate_hs`` (HS) with zero slope, and peaks at
    mid-swing; the peak (swing) and plateau (stance) heights follow from the pitch change of the
    phase. The ankle is pinned in stance and travels one stride in swing; the sensor sits
    ``sensor_above_ankle_m`` up the shank and ``sensor_behind_shank_m`` behind it (AFO calf).
    """
    rng = rng or np.random.default_rng(0)
    if n_cycles < 1:
        raise InputError("n_cycles must be >= 1", field="n_cycles")

    def jit(x: float) -> float:
        return float(x * (1.0 + jitter * rng.standard_normal()))

    m_to, m_hs = -rate_to_deg_s, -rate_hs_deg_s
    th_to = [jit(pitch_to_deg) for _ in range(n_cycles + 1)]
    ts, ss = [], []
    to_t, hs_t, th_hs_list = [], [], []
    t0 = 0.0
    for k in range(n_cycles):
        t_sw, t_st = jit(swing_s), jit(stance_s)
        th_hs = pitch_hs_deg + jitter * 10.0 * rng.standard_normal()
        for dur, a, b, dtheta in (
            (t_sw, m_to, m_hs, th_hs - th_to[k]),
            (t_st, m_hs, m_to, th_to[k + 1] - th_hs),
        ):
            mid = 0.5 * (a + b)
            peak = -2.0 * dtheta / dur - mid  # so that -integral(s) = dtheta
            n = max(round(dur / dt_s), 4)
            tau = np.arange(n) * (dur / n)
            u = np.pi * tau / dur
            s = a + (b - a) * (1 - np.cos(u)) / 2 + (peak - mid) * np.sin(u) ** 2
            ts.append(t0 + tau)
            ss.append(s)
            if a == m_to:
                to_t.append(t0)
            else:
                hs_t.append(t0)
                th_hs_list.append(th_hs)
            t0 += dur
    to_t.append(t0)
    t = np.concatenate([*ts, [t0]])
    s = np.concatenate([*ss, [m_to]])
    # pitch: integrate -s with the trapezoid rule, anchored at the first TO
    theta = th_to[0] - np.concatenate([[0.0], np.cumsum(0.5 * (s[1:] + s[:-1]) * np.diff(t))])
    th = np.radians(theta)
    # ankle: pinned in stance, min-jerk forward one stride in swing with a small lift
    to_arr, hs_arr = np.asarray(to_t), np.asarray(hs_t)
    ankle = np.zeros((t.size, 2))
    ankle[:, 1] = ankle_height_m
    x_a = 0.0
    stride = 1.3
    for k in range(n_cycles):
        in_sw = (t >= to_arr[k]) & (t < hs_arr[k])
        u = (t[in_sw] - to_arr[k]) / (hs_arr[k] - to_arr[k])
        ankle[in_sw, 0] = x_a + stride * (10 * u**3 - 15 * u**4 + 6 * u**5)
        ankle[in_sw, 1] = ankle_height_m + 0.05 * np.sin(np.pi * u) ** 2
        x_a += stride
        in_st = (t >= hs_arr[k]) & (t <= to_arr[k + 1])
        ankle[in_st, 0] = x_a
    z_dir = np.column_stack([np.sin(th), np.cos(th)])
    x_dir = np.column_stack([np.cos(th), -np.sin(th)])
    sensor = ankle + sensor_above_ankle_m * z_dir - sensor_behind_shank_m * x_dir
    heading = np.zeros_like(t)
    turning = np.zeros(n_cycles, dtype=bool)
    for k in turn_cycles:
        if 0 <= k < n_cycles:
            turning[k] = True
    rate = np.zeros_like(t)
    for j in np.flatnonzero(turning):
        inside = (t >= to_arr[j]) & (t < to_arr[j + 1])
        rate[inside] = turn_deg_per_cycle / (to_arr[j + 1] - to_arr[j])
    heading = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])
    kin = SegmentKinematics(t_s=t, shank_angle_deg=-theta, sensor_xy_m=sensor, heading_deg=heading)
    return AnalyticWalk(
        kinematics=kin,
        to_t_s=to_arr,
        hs_t_s=hs_arr,
        pitch_to_deg=np.asarray(th_to),
        pitch_hs_deg=np.asarray(th_hs_list),
        turning=turning,
    )
