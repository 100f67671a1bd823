"""Initial states at toe-off from the reduced initial conditions.

Geometry (x forward, y up, ground y = 0; angles from the downward vertical): thigh absolute
angle = hip angle theta_i1, shank absolute angle phi_S = theta_i1 - theta_i2 (seed text: shank
= hip - knee), foot pitch psi = phi_S + theta_i3 (toe up positive; 0 = flat at neutral ankle).
The ankle is ``h`` above the sole, the toe ``l_toe`` in front of the ankle's projection.

Chapter 2 (seed Eq. 2-16..2-21, corrected): the front leg is straight with its foot flat
(theta_f2 = 0, theta_f3 = -theta_f1, Eq. 2-17..2-19), so the hip is at height
``h + (L1 + L2) cos theta_f1``; the back toe is on the ground, which fixes the back ankle:

    h + (L1 + L2) cos theta_f1 - L1 cos theta_b1 - L2 cos(theta_b1 - theta_b2)
        = h cos psi_b - l_toe sin psi_b,        psi_b = theta_b1 - theta_b2 + theta_b3   (2-16*)

(the seed prints ``- L1 cos theta_21`` on the right side, i.e. the thigh term with the wrong
sign, and writes the toe term with the opposite pitch sign). Its rate follows by
differentiation (the back toe's vertical velocity is zero).

Chapter 3 (seed Eq. 3-4..3-10, corrected): the back leg is the IMU side with shank pitch
theta = theta_b2 - theta_b1 (Eq. 3-7), back hip theta_b1 and back ankle theta_b3 given; the
front leg is straight with the foot flat (Eq. 3-4..3-6) and its hip angle follows from the
same height balance (Eq. 3-9 corrected: plus sign on the thigh term, no extra ``- L4``):

    (L1 + L2) cos theta_f1 = L1 cos theta_b1 + L2 cos(theta) + h cos psi_b - l_toe sin psi_b - h
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from app.errors import InputError
from app.model.anthropometry import Anthropometry

SIDE_INDEX = {"left": 0, "right": 1}

MAX_JOINT_RATE_DEG_S = 1500.0
"""Largest joint rate (deg/s) of an initial state, given or derived.

Joint rates in walking stay below about 500 deg/s (the knee in swing; the ankle peaks at
250-400 deg/s at push-off). The same bound applies to the rates a caller gives
(``complete_state``) and to the back-ankle rate Eq. 2-16* derives: without it, states near the
vertical ankle-toe line (the constraint's singular configuration) received rates of up to 1e9
deg/s, which the search could exploit and the IMU synthesiser then rejected."""
MAX_JOINT_RATE_RAD_S = math.radians(MAX_JOINT_RATE_DEG_S)


@dataclass(frozen=True)
class InitialState:
    """Six joint angles (deg) and rates (deg/s) in seed order (theta_11 .. theta_23)."""

    theta_deg: tuple[float, ...]
    thetadot_deg_s: tuple[float, ...]
    start_side: str

    def to_dict(self) -> dict:
        return {
            "theta_deg": [float(x) for x in self.theta_deg],
            "thetadot_deg_s": [float(x) for x in self.thetadot_deg_s],
        }


def _side(name: str, field: str) -> int:
    if name not in SIDE_INDEX:
        raise InputError(f"{name!r} is not one of 'left', 'right'", field=field)
    return SIDE_INDEX[name]


def back_ankle_from_geometry(
    a: Anthropometry,
    theta_f1: np.ndarray,
    theta_b1: np.ndarray,
    theta_b2: np.ndarray,
    thetadot_f1: np.ndarray,
    thetadot_b1: np.ndarray,
    thetadot_b2: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Back ankle angle and rate (rad) that put the back toe on the ground (Eq. 2-16*).

    Vectorised. Returns (theta_b3, thetadot_b3, feasible); feasible is False where the toe
    cannot reach the ground or the ankle rate would exceed ``MAX_JOINT_RATE_DEG_S``."""
    L1, L2, h, lt = a.upper_leg_m, a.lower_leg_m, a.ankle_height_m, a.toe_length_m
    phi_s = theta_b1 - theta_b2
    y_hip = h + (L1 + L2) * np.cos(theta_f1)
    y_ankle = y_hip - L1 * np.cos(theta_b1) - L2 * np.cos(phi_s)
    reach = math.hypot(lt, h)
    ratio = -y_ankle / reach
    feasible = np.abs(ratio) <= 1.0
    delta = math.atan2(h, lt)
    psi = delta + np.arcsin(np.clip(ratio, -1.0, 1.0))
    ydot_hip = -(L1 + L2) * np.sin(theta_f1) * thetadot_f1
    phid_s = thetadot_b1 - thetadot_b2
    ydot_ankle = ydot_hip + L1 * np.sin(theta_b1) * thetadot_b1 + L2 * np.sin(phi_s) * phid_s
    # denom = reach * cos(psi - delta) = reach * sqrt(1 - ratio**2): it vanishes when the
    # ankle-toe line is vertical, where the toe constraint fixes no ankle rate (a singular
    # configuration, not a walking one). States whose back-ankle rate exceeds the bound are
    # rejected as infeasible rather than given rates that grow without limit near it.
    denom = lt * np.cos(psi) + h * np.sin(psi)
    regular = np.abs(denom) > 1e-12
    psid = np.where(regular, -ydot_ankle, 0.0) / np.where(regular, denom, 1.0)
    thetadot_b3 = psid - phid_s
    feasible = feasible & regular & (np.abs(thetadot_b3) <= MAX_JOINT_RATE_RAD_S)
    return psi - phi_s, thetadot_b3, feasible


def foot_pitch_coordinates(a: Anthropometry, reduced_deg: np.ndarray) -> np.ndarray:
    """The search coordinates of a Chapter 2 reduced state (n x 6, deg, deg/s): (front hip,
    back hip, back foot pitch psi_b, their rates), psi_b = theta_b1 - theta_b2 + theta_b3 from
    Eq. 2-16*. Rows that are not feasible get NaN. Inverse: :func:`reduced_from_foot_pitch`.

    Why: at the model's toe-off the back foot is pitched about 60 deg, within 7-10 deg of the
    vertical ankle-toe line, where Eq. 2-16* amplifies the back knee into the back ankle: 0.05
    deg of back knee moves the derived back-ankle rate by about 45 deg/s. With the foot pitch
    as a coordinate the back knee is the derived quantity, and it is well conditioned there."""
    R = np.atleast_2d(np.asarray(reduced_deg, float))
    TH, THD, ok = chapter2_arrays(a, *R.T, start_side="right")
    b = 3 * SIDE_INDEX["right"]  # the start side's leg is the back leg
    Z = np.column_stack([
        R[:, 0], R[:, 1], np.degrees(TH[:, b] - TH[:, b + 1] + TH[:, b + 2]),
        R[:, 3], R[:, 4], np.degrees(THD[:, b] - THD[:, b + 1] + THD[:, b + 2]),
    ])
    Z[~ok] = np.nan
    return Z


def reduced_from_foot_pitch(
    a: Anthropometry, coords_deg: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The Chapter 2 reduced state (n x 6, deg, deg/s) from :func:`foot_pitch_coordinates`,
    and which rows are feasible (the back shank reaches from the knee to the ankle that puts
    the toe on the ground, leaning back; the rates are then those of Eq. 2-16* differentiated,
    so ``chapter2_arrays`` returns the same foot pitch and rate)."""
    Z = np.atleast_2d(np.asarray(coords_deg, float))
    L1, L2, h, lt = a.upper_leg_m, a.lower_leg_m, a.ankle_height_m, a.toe_length_m
    tf1, tb1, psi, df1, db1, psid = (np.radians(Z[:, i]) for i in range(6))
    y_hip = h + (L1 + L2) * np.cos(tf1)
    y_ankle = h * np.cos(psi) - lt * np.sin(psi)  # the toe on the ground (Eq. 2-16*)
    c = (y_hip - L1 * np.cos(tb1) - y_ankle) / L2
    phi_s = -np.arccos(np.clip(c, -1.0, 1.0))  # back shank leaning back
    ydot_hip = -(L1 + L2) * np.sin(tf1) * df1
    ydot_ankle = -(h * np.sin(psi) + lt * np.cos(psi)) * psid
    sin_s = np.sin(phi_s)
    ok = (np.abs(c) <= 1.0) & (np.abs(sin_s) > 1e-6)
    with np.errstate(divide="ignore", invalid="ignore"):
        phid_s = np.where(ok, (ydot_ankle - ydot_hip - L1 * np.sin(tb1) * db1)
                          / np.where(ok, L2 * sin_s, 1.0), 0.0)
    X = np.column_stack([Z[:, 0], Z[:, 1], np.degrees(tb1 - phi_s), Z[:, 3], Z[:, 4],
                         np.degrees(db1 - phid_s)])
    return X, ok


def chapter2_arrays(
    a: Anthropometry,
    theta_f1_deg: npt.ArrayLike,
    theta_b1_deg: npt.ArrayLike,
    theta_b2_deg: npt.ArrayLike,
    thetadot_f1_deg_s: npt.ArrayLike,
    thetadot_b1_deg_s: npt.ArrayLike,
    thetadot_b2_deg_s: npt.ArrayLike,
    *,
    start_side: str = "right",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised Eq. 2-20/2-21: (TH (n x 6) rad, THD (n x 6) rad/s, feasible) in seed order.

    The start side's leg is the back leg (its toe-off starts the cycle); the other leg is the
    straight, flat-footed front leg."""
    b = _side(start_side, "start_side")
    f = 1 - b
    r = np.radians
    tf1 = np.atleast_1d(r(np.asarray(theta_f1_deg, float)))
    tb1 = np.atleast_1d(r(np.asarray(theta_b1_deg, float)))
    tb2 = np.atleast_1d(r(np.asarray(theta_b2_deg, float)))
    df1 = np.atleast_1d(r(np.asarray(thetadot_f1_deg_s, float)))
    db1 = np.atleast_1d(r(np.asarray(thetadot_b1_deg_s, float)))
    db2 = np.atleast_1d(r(np.asarray(thetadot_b2_deg_s, float)))
    tf1, tb1, tb2, df1, db1, db2 = np.broadcast_arrays(tf1, tb1, tb2, df1, db1, db2)
    tb3, db3, ok = back_ankle_from_geometry(a, tf1, tb1, tb2, df1, db1, db2)
    n = tf1.shape[0]
    TH = np.zeros((n, 6))
    THD = np.zeros((n, 6))
    TH[:, 3 * f] = tf1
    TH[:, 3 * f + 2] = -tf1
    THD[:, 3 * f] = df1
    THD[:, 3 * f + 2] = -df1
    TH[:, 3 * b] = tb1
    TH[:, 3 * b + 1] = tb2
    TH[:, 3 * b + 2] = tb3
    THD[:, 3 * b] = db1
    THD[:, 3 * b + 1] = db2
    THD[:, 3 * b + 2] = db3
    return TH, THD, ok


def initial_state_front_leg_straight(
    a: Anthropometry,
    *,
    front_hip_deg: float,
    back_hip_deg: float,
    back_knee_deg: float,
    front_hip_rate_deg_s: float,
    back_hip_rate_deg_s: float,
    back_knee_rate_deg_s: float,
    start_side: str = "right",
) -> InitialState:
    """Seed Eq. 2-17..2-21 (Chapter 2 convention): the reduced state at the start leg's toe-off.

    With ``start_side="right"`` (the seed's Chapter 2 cycle) front = left, so the arguments are
    theta_11, theta_21, theta_22 and their rates. Raises InputError when the back toe cannot
    reach the ground (Eq. 2-16* infeasible)."""
    TH, THD, ok = chapter2_arrays(
        a,
        [front_hip_deg],
        [back_hip_deg],
        [back_knee_deg],
        [front_hip_rate_deg_s],
        [back_hip_rate_deg_s],
        [back_knee_rate_deg_s],
        start_side=start_side,
    )
    if not ok[0]:
        back_ankle_rate_deg_s = math.degrees(THD[0, 3 * SIDE_INDEX[start_side] + 2])
        raise InputError(
            _infeasible_message(
                a, front_hip_deg, back_hip_deg, back_knee_deg, back_ankle_rate_deg_s
            ),
            field="theta_deg",
        )
    return InitialState(
        tuple(float(x) for x in np.degrees(TH[0])),
        tuple(float(x) for x in np.degrees(THD[0])),
        start_side=start_side,
    )


def _infeasible_message(
    a: Anthropometry, tf1: float, tb1: float, tb2: float, back_ankle_rate_deg_s: float
) -> str:
    L1, L2, h = a.upper_leg_m, a.lower_leg_m, a.ankle_height_m
    r = math.radians
    y_ankle = h + (L1 + L2) * math.cos(r(tf1)) - L1 * math.cos(r(tb1)) - L2 * math.cos(r(tb1 - tb2))
    reach = math.hypot(a.toe_length_m, h)
    if abs(y_ankle) <= reach:
        return (
            f"initial state infeasible (Eq. 2-16): keeping the back toe on the ground needs a "
            f"back-ankle rate of {back_ankle_rate_deg_s:.0f} deg/s, beyond the "
            f"{MAX_JOINT_RATE_DEG_S:g} deg/s bound (the ankle-toe line is nearly vertical)"
        )
    return (
        f"initial geometry infeasible (Eq. 2-16): the back ankle would be {y_ankle:.3f} m above "
        f"the ground but the foot reaches at most {reach:.3f} m (ankle to toe)"
    )


def complete_state(
    a: Anthropometry,
    theta_deg: list[float],
    thetadot_deg_s: list[float],
    *,
    start_side: str = "right",
) -> InitialState:
    """A full six-angle state (e.g. from ``--initial``): the dependent entries (front knee
    and ankle, Eq. 2-17..2-19; back ankle, Eq. 2-16*) are recomputed from the geometry."""
    for name, v in (("theta_deg", theta_deg), ("thetadot_deg_s", thetadot_deg_s)):
        if not isinstance(v, (list, tuple)) or len(v) != 6:
            raise InputError("must be a list of six numbers (theta_11 .. theta_23)", field=name)
        for x in v:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise InputError("must be a list of six finite numbers", field=name)
    b = _side(start_side, "start_side")
    f = 1 - b
    lim = {"hip": (-60.0, 60.0), "knee": (-5.0, 90.0)}
    for side in (f, b):
        hip = theta_deg[3 * side]
        if not lim["hip"][0] <= hip <= lim["hip"][1]:
            raise InputError(
                f"hip angle {hip!r} deg is outside [-60, 60] deg", field=f"theta_deg[{3 * side}]"
            )
    knee = theta_deg[3 * b + 1]
    if not lim["knee"][0] <= knee <= lim["knee"][1]:
        raise InputError(
            f"back knee angle {knee!r} deg is outside [-5, 90] deg",
            field=f"theta_deg[{3 * b + 1}]",
        )
    for i, x in enumerate(thetadot_deg_s):
        if abs(x) > MAX_JOINT_RATE_DEG_S:
            raise InputError(
                f"rate {x!r} deg/s is outside [-{MAX_JOINT_RATE_DEG_S:g}, "
                f"{MAX_JOINT_RATE_DEG_S:g}] deg/s",
                field=f"thetadot_deg_s[{i}]",
            )
    TH, THD, ok = chapter2_arrays(
        a,
        [theta_deg[3 * f]],
        [theta_deg[3 * b]],
        [theta_deg[3 * b + 1]],
        [thetadot_deg_s[3 * f]],
        [thetadot_deg_s[3 * b]],
        [thetadot_deg_s[3 * b + 1]],
        start_side=start_side,
    )
    if not ok[0]:
        raise InputError(
            _infeasible_message(
                a,
                theta_deg[3 * f],
                theta_deg[3 * b],
                theta_deg[3 * b + 1],
                math.degrees(THD[0, 3 * b + 2]),
            ),
            field="theta_deg",
        )
    return InitialState(tuple(np.degrees(TH[0])), tuple(np.degrees(THD[0])), start_side)


def initial_state_from_shank_pitch(
    a: Anthropometry,
    *,
    shank_pitch_deg: float,
    shank_pitch_rate_deg_s: float,
    back_hip_deg: float,
    back_hip_rate_deg_s: float,
    back_ankle_deg: float,
    back_ankle_rate_deg_s: float,
    back_side: str = "left",
) -> InitialState:
    """Chapter 3 convention (seed Eq. 3-4..3-10, corrected) at the IMU side's toe-off.

    ``back_side`` is the IMU/AFO side (its toe-off starts the cycle). Shank pitch = knee - hip
    (Eq. 3-7), positive with the shank's top leaning forward. Raises InputError when the
    front foot cannot reach the ground."""
    b = _side(back_side, "back_side")
    f = 1 - b
    L1, L2, h, lt = a.upper_leg_m, a.lower_leg_m, a.ankle_height_m, a.toe_length_m
    r = math.radians
    pitch, pitchd = r(shank_pitch_deg), r(shank_pitch_rate_deg_s)
    tb1, db1 = r(back_hip_deg), r(back_hip_rate_deg_s)
    tb3, db3 = r(back_ankle_deg), r(back_ankle_rate_deg_s)
    tb2, db2 = pitch + tb1, pitchd + db1
    phi_s, phid_s = -pitch, -pitchd  # shank absolute angle = hip - knee
    psi, psid = phi_s + tb3, phid_s + db3
    # hip height with the back toe on the ground
    y_hip = L1 * math.cos(tb1) + L2 * math.cos(phi_s) + h * math.cos(psi) - lt * math.sin(psi)
    c = (y_hip - h) / (L1 + L2)
    if not -1.0 <= c <= 1.0:
        raise InputError(
            f"initial geometry infeasible (Eq. 3-9): the hip would be {y_hip:.3f} m high, the "
            f"straight front leg reaches {L1 + L2 + h:.3f} m",
            field="shank_pitch_deg",
        )
    tf1 = math.acos(c)  # front leg forward (positive hip flexion)
    ydot_hip = (
        -L1 * math.sin(tb1) * db1
        - L2 * math.sin(phi_s) * phid_s
        - (h * math.sin(psi) + lt * math.cos(psi)) * psid
    )
    s = math.sin(tf1)
    df1 = -ydot_hip / ((L1 + L2) * s) if abs(s) > 1e-9 else 0.0
    if abs(df1) > MAX_JOINT_RATE_RAD_S:
        raise InputError(
            f"initial state infeasible (Eq. 3-9): keeping the front foot on the ground needs a "
            f"front-hip rate of {math.degrees(df1):.0f} deg/s, beyond the "
            f"{MAX_JOINT_RATE_DEG_S:g} deg/s bound (the front leg is nearly vertical)",
            field="shank_pitch_rate_deg_s",
        )
    th = [0.0] * 6
    thd = [0.0] * 6
    th[3 * f], th[3 * f + 1], th[3 * f + 2] = tf1, 0.0, -tf1
    thd[3 * f], thd[3 * f + 1], thd[3 * f + 2] = df1, 0.0, -df1
    th[3 * b], th[3 * b + 1], th[3 * b + 2] = tb1, tb2, tb3
    thd[3 * b], thd[3 * b + 1], thd[3 * b + 2] = db1, db2, db3
    return InitialState(
        tuple(math.degrees(x) for x in th),
        tuple(math.degrees(x) for x in thd),
        start_side=back_side,
    )
