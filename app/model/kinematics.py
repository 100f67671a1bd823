"""Forward kinematics of the planar link system: stick-figure points from joint angles.

Conventions (docs/model.md): x forward, y up, ground y = 0; thigh absolute angle = hip angle
theta_i1 (from the downward vertical, forward positive), shank absolute angle = theta_i1 -
theta_i2, foot pitch = shank angle + theta_i3 (toe up positive). The unit vector from a
proximal to a distal joint at absolute angle phi is (sin phi, -cos phi).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from app.model.anthropometry import Anthropometry

SIDE_NAMES = ("left", "right")


def body_points(
    anthropometry: Anthropometry,
    theta_deg: Sequence[float] | np.ndarray,
    hip_xy_m: Sequence[float] | np.ndarray,
) -> dict[str, np.ndarray]:
    """2-D points ``hip, knee_left, ankle_left, heel_left, toe_left`` (and right) in metres.

    ``theta_deg`` is one state (6) or a trajectory (n x 6) in seed order; ``hip_xy_m`` is (2,)
    or (n x 2). Each returned value has shape (2,) or (n, 2)."""
    th = np.radians(np.asarray(theta_deg, dtype=float))
    hip = np.asarray(hip_xy_m, dtype=float)
    single = th.ndim == 1
    th = np.atleast_2d(th)
    hip = np.atleast_2d(hip)
    a = anthropometry
    out: dict[str, np.ndarray] = {"hip": hip.copy()}
    for s, name in enumerate(SIDE_NAMES):
        phi_t = th[:, 3 * s]
        phi_s = phi_t - th[:, 3 * s + 1]
        psi = phi_s + th[:, 3 * s + 2]
        knee = hip + a.upper_leg_m * np.stack([np.sin(phi_t), -np.cos(phi_t)], axis=1)
        ankle = knee + a.lower_leg_m * np.stack([np.sin(phi_s), -np.cos(phi_s)], axis=1)
        c, sn = np.cos(psi), np.sin(psi)
        h = a.ankle_height_m

        def foot_point(fx: float, fy: float, ankle=ankle, c=c, sn=sn) -> np.ndarray:
            return ankle + np.stack([fx * c - fy * sn, fx * sn + fy * c], axis=1)

        out[f"knee_{name}"] = knee
        out[f"ankle_{name}"] = ankle
        out[f"heel_{name}"] = foot_point(-a.heel_length_m, -h)
        out[f"toe_{name}"] = foot_point(a.toe_length_m, -h)
    if single:
        return {k: v[0] for k, v in out.items()}
    return out


def leg_reach_m(anthropometry: Anthropometry) -> float:
    """Distance from the ankle to the toe (the back foot's reach in Eq. 2-16)."""
    return math.hypot(anthropometry.toe_length_m, anthropometry.ankle_height_m)
