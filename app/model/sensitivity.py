"""The sensitivity analysis of seed Section 2.2.7 (Table 2-5 grid, Table 2-6 contributions).

The seed ran every combination of its sensitivity grid, kept the complete gaits and regressed
each output on the six initial-state inputs ("a series of regressions ... to examine the
contributions of variations in each input"). :func:`sequential_contributions_pct` reads that as
sequential (type I) sums of squares of one linear regression per output, the inputs entered in
the seed's order; with the grid's orthogonal factors it is close to each input's own R^2.

**The seed's step length S_L in Table 2-6 is the initial geometry's step** ("the step length was
determined by the initial geometry of the gait because the step length is a spatial
parameter", Section 2.2.7): its contributions (67 / 21 / 12 % from the three initial angles,
0 from every rate) add up to 100 %, which only a function of the angles alone does. The
model's step at the next heel strike is a dynamic outcome; both are reported
(:attr:`SensitivityRun.initial_step_length_m`, :attr:`SensitivityRun.step_length_m`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.model import kernel as K  # noqa: N812
from app.model.anthropometry import Anthropometry
from app.model.kinematics import SIDE_NAMES, body_points
from app.model.parameters import LumpedParameters, ModelOptions
from app.model.params_vector import parameter_vector
from app.model.search import (
    PLAUSIBLE_STEP_OVER_STATURE,
    PLAUSIBLE_SWING_S,
    SENSITIVITY_GRID,
    batch_errors,
    grid_states,
)
from app.model.state import chapter2_arrays

SENSITIVITY_INPUTS = ("theta_11", "theta_21", "theta_22", "thetadot_11", "thetadot_21",
                      "thetadot_22")
"""The six reduced initial-state inputs of Table 2-5, in the seed's order (front hip, back hip,
back knee; their rates), for a cycle from the right toe-off (left leg in front)."""


def sequential_contributions_pct(X: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Percent of the variance of ``y`` explained by each column of ``X`` in turn: sequential
    (type I) sums of squares of a linear regression, columns entered in order. The entries sum
    to the full regression's R^2 (x 100). Zeros when ``y`` does not vary."""
    X = np.asarray(X, dtype=float)
    y = np.asarray(y, dtype=float)
    total = float(np.sum((y - y.mean()) ** 2))
    out = np.zeros(X.shape[1])
    if total <= 0.0 or len(y) < 2:
        return out
    explained_before = 0.0
    for j in range(1, X.shape[1] + 1):
        A = np.column_stack([np.ones(len(y)), X[:, :j]])
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        explained = float(np.sum((A @ coef - y.mean()) ** 2))
        out[j - 1] = 100.0 * (explained - explained_before) / total
        explained_before = explained
    return out


def initial_step_length_m(a: Anthropometry, theta_rad: np.ndarray, start_side: str = "right"
                          ) -> np.ndarray:
    """Heel-to-heel distance at t0 (front leg's heel minus the back leg's, x forward) of
    Chapter 2 initial states (n x 6, rad, seed order; the start side's leg is the back leg)."""
    th = np.atleast_2d(np.asarray(theta_rad, dtype=float))
    back = SIDE_NAMES.index(start_side)
    front = 1 - back
    pts = body_points(a, np.degrees(th), np.zeros((th.shape[0], 2)))
    return pts[f"heel_{SIDE_NAMES[front]}"][:, 0] - pts[f"heel_{SIDE_NAMES[back]}"][:, 0]


@dataclass(frozen=True)
class SensitivityRun:
    """Every state of a sensitivity grid run once (cycle from the right toe-off)."""

    states: np.ndarray
    """n x 6 reduced initial states (deg, deg/s) in :data:`SENSITIVITY_INPUTS` order."""
    geometric: np.ndarray
    """The back toe can be on the ground (Eq. 2-16*); other states are not run."""
    complete: np.ndarray
    """Geometrically feasible and the whole cycle completed (the seed's "valid")."""
    global_error: np.ndarray
    """E (Eq. 2-22), inf where not complete."""
    initial_step_length_m: np.ndarray
    """Heel to heel at t0 (the seed's S_L of Table 2-6)."""
    step_length_m: np.ndarray
    """The right (start) leg's step at its heel strike, heel to heel; NaN before it."""
    swing_time_s: np.ndarray
    """The right (start) leg's swing, t1 - t0; NaN where the first heel strike was not reached."""
    stance_time_s: np.ndarray
    """The right leg's stance, t4 - t1; NaN where not complete."""
    results: np.ndarray
    """The kernel's result rows (``app.model.kernel`` R_* slots)."""
    stature_m: float

    @property
    def plausible(self) -> np.ndarray:
        """Complete cycles inside issue 2's bands (step / stature 0.20-0.45, swing 0.25-0.55 s;
        the step and swing of the start leg, as the seed's S_L and T_SW)."""
        (s_lo, s_hi), (w_lo, w_hi) = PLAUSIBLE_STEP_OVER_STATURE, PLAUSIBLE_SWING_S
        with np.errstate(invalid="ignore"):
            ratio = self.step_length_m / self.stature_m
            return (self.complete & (ratio >= s_lo) & (ratio <= s_hi)
                    & (self.swing_time_s >= w_lo) & (self.swing_time_s <= w_hi))

    @property
    def first_swing(self) -> np.ndarray:
        """Geometrically feasible states whose first swing ended in a heel strike."""
        return self.geometric & np.isfinite(self.swing_time_s)


def run_sensitivity_grid(
    a: Anthropometry,
    params: LumpedParameters,
    *,
    k_afo_nm_per_deg: float = 0.0,
    afo_side: str = "none",
    options: ModelOptions | None = None,
    grid: tuple[tuple[float, float, float], ...] = SENSITIVITY_GRID,
) -> SensitivityRun:
    """Run every state of ``grid`` (default: Table 2-5's sensitivity grid, 6,480 states) from
    the right toe-off, as the seed's sensitivity analysis does."""
    P = parameter_vector(a, params, k_afo_nm_per_deg=k_afo_nm_per_deg, afo_side=afo_side,
                         options=options or ModelOptions())
    states = grid_states(grid)
    E, RES, TH, _ = batch_errors(P, a, states, "right")
    _, _, geometric = chapter2_arrays(a, *states.T, start_side="right")
    # with the seed's neutral swing ankle the kernel does not check Eq. 2-16*; apply it here
    complete = (RES[:, K.R_STATUS] == 1.0) & geometric
    t0, t1, t4 = RES[:, K.R_T], RES[:, K.R_T + 1], RES[:, K.R_T + 4]
    reached = geometric & (t1 > t0)
    swing = np.where(reached, t1 - t0, np.nan)
    step = np.where(reached, RES[:, K.R_SL + 1], np.nan)
    stance = np.where(complete, t4 - t1, np.nan)
    return SensitivityRun(
        states=states, geometric=geometric, complete=complete,
        global_error=np.where(complete, E, np.inf),
        initial_step_length_m=initial_step_length_m(a, TH, "right"),
        step_length_m=step, swing_time_s=swing, stance_time_s=stance, results=RES,
        stature_m=a.stature_m)
