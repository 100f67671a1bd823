"""Gait outputs: symmetry index (seed Eq. 3-1), walking speed, global error (Eq. 2-22)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

F_GLOBAL_ERROR_S = 0.1
"""The seed's scalar factor f in Eq. 2-22 (seconds)."""


def symmetry_index_pct(x_right: float, x_left: float) -> float:
    """SI = 2 |X_R - X_L| / (X_R + X_L) x 100 % (seed Eq. 3-1). NaN when the sum is not > 0."""
    return float(symmetry_indices_pct(np.array([x_right], float), np.array([x_left], float))[0])


def symmetry_indices_pct(x_right: np.ndarray, x_left: np.ndarray) -> np.ndarray:
    """:func:`symmetry_index_pct` of arrays, element by element."""
    total = x_right + x_left
    with np.errstate(divide="ignore", invalid="ignore"):
        si = 200.0 * np.abs(x_right - x_left) / total
    return np.where(total > 0.0, si, math.nan)


def walking_speed_m_s(step_length_left_m: float, step_length_right_m: float,
                      cycle_time_s: float) -> float:
    """Stride length (left + right step) over the cycle time."""
    return float(walking_speeds_m_s(np.array([step_length_left_m], float),
                                    np.array([step_length_right_m], float),
                                    np.array([cycle_time_s], float))[0])


def walking_speeds_m_s(step_length_left_m: np.ndarray, step_length_right_m: np.ndarray,
                       cycle_time_s: np.ndarray) -> np.ndarray:
    """:func:`walking_speed_m_s` of arrays, element by element."""
    with np.errstate(divide="ignore", invalid="ignore"):
        v = (step_length_left_m + step_length_right_m) / cycle_time_s
    return np.where(cycle_time_s > 0.0, v, math.nan)


def error_vectors(
    theta0_deg: Sequence[float], thetadot0_deg_s: Sequence[float],
    theta4_deg: Sequence[float], thetadot4_deg_s: Sequence[float],
) -> tuple[np.ndarray, np.ndarray]:
    """Seed Eq. 2-12..2-15: |theta(t0) - theta(t4)| (deg) and the rate errors (deg/s)."""
    e = np.abs(np.asarray(theta0_deg, float) - np.asarray(theta4_deg, float))
    ed = np.abs(np.asarray(thetadot0_deg_s, float) - np.asarray(thetadot4_deg_s, float))
    return e, ed


def global_error(e_theta_deg: npt.ArrayLike, e_thetadot_deg_s: npt.ArrayLike,
                 f_s: float = F_GLOBAL_ERROR_S) -> float:
    """Seed Eq. 2-22: E = ||e_theta|| + f ||e_thetadot||, angles in deg, rates in deg/s."""
    return float(np.linalg.norm(e_theta_deg) + f_s * np.linalg.norm(e_thetadot_deg_s))
