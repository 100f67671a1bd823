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


def sensitivity_inputs(start_side: str = "right") -> tuple[str, ...]:
    """:data:`SENSITIVITY_INPUTS` named for a cycle from ``start_side``'s toe-off (that leg is
    the back leg): from the left toe-off the front hip is theta_21 and the back leg's are
    theta_11, theta_12."""
    if start_side == "right":
        return SENSITIVITY_INPUTS
    return ("theta_21", "theta_11", "theta_12", "thetadot_21", "thetadot_11", "thetadot_12")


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
    """Every state of a sensitivity grid run once (cycle from ``start_side``'s toe-off)."""

    states: np.ndarray
    """n x 6 reduced initial states (deg, deg/s) in :func:`sensitivity_inputs` order."""
    geometric: np.ndarray
    """The back toe can be on the ground (Eq. 2-16*); other states are not run."""
    complete: np.ndarray
    """Geometrically feasible and the whole cycle completed (the seed's "valid")."""
    global_error: np.ndarray
    """E (Eq. 2-22), inf where not complete."""
    initial_step_length_m: np.ndarray
    """Heel to heel at t0 (the seed's S_L of Table 2-6)."""
    step_length_m: np.ndarray
    """The start leg's step at its heel strike, heel to heel; NaN before it."""
    swing_time_s: np.ndarray
    """The start leg's swing, t1 - t0; NaN where the first heel strike was not reached."""
    stance_time_s: np.ndarray
    """The start leg's stance, t4 - t1; NaN where not complete."""
    results: np.ndarray
    """The kernel's result rows (``app.model.kernel`` R_* slots)."""
    theta0_rad: np.ndarray
    thetadot0_rad: np.ndarray
    """The full initial states (n x 6, rad and rad/s, seed order; Eq. 2-17..2-21)."""
    stature_m: float
    start_side: str = "right"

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
    start_side: str = "right",
) -> SensitivityRun:
    """Run every state of ``grid`` (default: Table 2-5's sensitivity grid, 6,480 states) from
    ``start_side``'s toe-off (the seed's sensitivity analysis: the right)."""
    P = parameter_vector(a, params, k_afo_nm_per_deg=k_afo_nm_per_deg, afo_side=afo_side,
                         options=options or ModelOptions())
    states = grid_states(grid)
    E, RES, TH, THD = batch_errors(P, a, states, start_side)
    _, _, geometric = chapter2_arrays(a, *states.T, start_side=start_side)
    # with the seed's neutral swing ankle the kernel does not check Eq. 2-16*; apply it here
    complete = (RES[:, K.R_STATUS] == 1.0) & geometric
    t0, t1, t4 = RES[:, K.R_T], RES[:, K.R_T + 1], RES[:, K.R_T + 4]
    reached = geometric & (t1 > t0)
    swing = np.where(reached, t1 - t0, np.nan)
    step = np.where(reached, RES[:, K.R_SL + SIDE_NAMES.index(start_side)], np.nan)
    stance = np.where(complete, t4 - t1, np.nan)
    return SensitivityRun(
        states=states, geometric=geometric, complete=complete,
        global_error=np.where(complete, E, np.inf),
        initial_step_length_m=initial_step_length_m(a, TH, start_side),
        step_length_m=step, swing_time_s=swing, stance_time_s=stance, results=RES,
        theta0_rad=TH, thetadot0_rad=THD, stature_m=a.stature_m, start_side=start_side)


ERROR_COMPONENTS = ("11", "12", "13", "21", "22", "23")
"""Joint labels of the error vectors (Eq. 2-12, 2-13): side 1-2, joint 1-3."""


def _stats(x: np.ndarray) -> list[float] | None:
    """[mean, SD, min, max] (Table 2-6's statistics), None when empty."""
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return None
    return [float(np.mean(x)), float(np.std(x, ddof=1)) if x.size > 1 else 0.0,
            float(np.min(x)), float(np.max(x))]


def sensitivity_table(run: SensitivityRun) -> dict:
    """Seed Table 2-6 of a run: counts, the statistics (mean, SD, min, max) of the error
    vectors (Eq. 2-12, 2-13, absolute, deg and deg/s) and gait outputs over the complete
    cycles, and the percent contribution of each input to each of them; failures by reason.

    Beside the seed's outputs: ``initial_step_length`` over every geometrically feasible state
    (the seed's S_L depends on the geometry alone) and ``first_swing``, the swing time over every
    state whose first swing ended in a heel strike (complete or not: more states, and less
    confounded inputs, than the complete cycles)."""
    states, ok, geometric, RES = run.states, run.complete, run.geometric, run.results
    sl, sw, st, sl0 = (run.step_length_m, run.swing_time_s, run.stance_time_s,
                       run.initial_step_length_m)
    E = run.global_error

    def contributions(mask: np.ndarray, y: np.ndarray) -> dict[str, float]:
        values = sequential_contributions_pct(states[mask], y[mask])
        return dict(zip(inputs, values.tolist(), strict=True))

    inputs = sensitivity_inputs(run.start_side)
    table: dict = {
        "states": len(states),
        "geometrically_feasible": int(geometric.sum()),
        "complete": int(ok.sum()),
        "complete_pct": 100.0 * float(ok.sum()) / len(states),
        "complete_and_plausible": int(run.plausible.sum()),
        "min_E": float(E.min()) if np.isfinite(E.min()) else None,
        "best_state": states[int(np.argmin(E))].tolist() if np.isfinite(E.min()) else None,
        "start_side": run.start_side,
        "inputs": list(inputs),
        "statistics_format": "mean, sd, min, max",
    }
    first = run.first_swing
    table["initial_step_length"] = {
        "note": "heel to heel at t0: the seed's S_L of Table 2-6 (the initial geometry)",
        "over_geometrically_feasible": {"n": int(geometric.sum()),
                                        "step_length_m": _stats(sl0[geometric]),
                                        "contribution_pct": contributions(geometric, sl0)},
    }
    table["first_swing"] = {
        "note": "states whose first swing ended in a heel strike (complete or not)",
        "n": int(first.sum()), "swing_time_s": _stats(sw[first]),
        "contribution_pct": {"swing_time": contributions(first, sw),
                             "step_length_at_heel_strike": contributions(first, sl)},
    }
    if ok.any():
        stature = run.stature_m
        table.update(
            step_length_over_stature=_stats(sl[ok] / stature), swing_time_s=_stats(sw[ok]),
            stance_time_s=_stats(st[ok]), step_length_m=_stats(sl[ok]),
            initial_step_length_m=_stats(sl0[ok]),
            initial_step_length_over_stature=_stats(sl0[ok] / stature))
        # absolute error vectors (Eq. 2-12, 2-13): end state minus initial state
        e_th = np.abs(np.degrees(RES[:, K.R_TH_END:K.R_TH_END + 6] - run.theta0_rad))
        e_thd = np.abs(np.degrees(RES[:, K.R_THD_END:K.R_THD_END + 6] - run.thetadot0_rad))
        table["error_theta_deg"] = {f"e{n}": _stats(e_th[ok, i])
                                    for i, n in enumerate(ERROR_COMPONENTS)}
        table["error_thetadot_deg_s"] = {f"e{n}": _stats(e_thd[ok, i])
                                         for i, n in enumerate(ERROR_COMPONENTS)}
        table["contribution_pct"] = {
            "step_length": contributions(ok, sl),
            "initial_step_length": contributions(ok, sl0),
            "swing_time": contributions(ok, sw),
            "stance_time": contributions(ok, st),
            **{f"error_theta_e{n}": contributions(ok, e_th[:, i])
               for i, n in enumerate(ERROR_COMPONENTS)},
            **{f"error_thetadot_e{n}": contributions(ok, e_thd[:, i])
               for i, n in enumerate(ERROR_COMPONENTS)},
        }
    reasons: dict[str, int] = {}
    for r, g in zip(RES[~ok], geometric[~ok], strict=True):
        key = K.REASONS[int(r[K.R_REASON])] if g else K.REASONS[1]
        reasons[key] = reasons.get(key, 0) + 1
    table["failures"] = reasons
    return table
