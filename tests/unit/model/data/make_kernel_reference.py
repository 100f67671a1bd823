"""Write kernel_reference.npz: compiled-kernel results of fixed initial states, the reference
of tests/unit/model/test_kernel_reference.py (the kernel speed work must not change them).

Generated once with the kernel before the speed work (commit 2d3b49a):

    PYTHONPATH=. .venv/bin/python tests/unit/model/data/make_kernel_reference.py

States: 50 of the Table 2-5 simulation grid (every 211th state run, then 20 complete cycles,
20 incomplete feasible ones and 10 geometrically infeasible ones, evenly spaced), run by
``run_batch`` under five model configurations; one recorded forward pass (the trajectory
arrays of ``run_cycle``); and the grid search of a small grid (minimum E, its state, the count
of complete cycles).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.model import kernel as K  # noqa: N812
from app.model.anthropometry import pilot_subject
from app.model.parameters import LumpedParameters, ModelOptions
from app.model.params_vector import parameter_vector
from app.model.search import SIMULATION_GRID, grid_search, grid_states
from app.model.state import chapter2_arrays, initial_state_front_leg_straight

OUT = Path(__file__).with_name("kernel_reference.npz")
SMALL_GRID = ((10, 30, 5), (-10, -30, -10), (20, 40, 10), (-100, -200, -50), (100, 150, 50),
              (100, 300, 100))

CONFIGS = {
    "default": (0.0, "none", "right", {}),
    "afo_left_6.9": (6.9, "left", "right", {}),
    "afo_right_3.4_start_left": (3.4, "right", "left", {}),
    "heel_rocker_continuity_between": (0.0, "none", "right",
                                       {"heel_strike": "heel_rocker", "impact": "continuity",
                                        "hip_torque": "between_legs"}),
    "seed_structure": (0.0, "none", "right", "seed"),
}


REFERENCE_STATE = {"front_hip_deg": 18.47, "back_hip_deg": -22.19, "back_knee_deg": 24.36,
                   "front_hip_rate_deg_s": -121.3, "back_hip_rate_deg_s": 212.6,
                   "back_knee_rate_deg_s": 233.3}
"""The recorded pass's initial state (app.model.cycle.DEFAULT_REDUCED_STATE at 2d3b49a)."""
GENERATED_WITH = {"swing_knee_rest_deg": 30.0, "swing_ankle_tau_s": 0.05, "impact": "plastic",
                  "max_phase_time_s": 1.5, "continuity_hip_metric": "metres"}
"""The default options when the reference was made (commit 2d3b49a); pinned so that later
changes of the defaults do not change what the reference means."""


def options_of(spec: dict | str) -> ModelOptions:
    return ModelOptions.seed_structure(max_phase_time_s=1.5, continuity_hip_metric="metres") \
        if spec == "seed" else \
        ModelOptions(**{**GENERATED_WITH, **spec})


def pick(idx: np.ndarray, n: int) -> np.ndarray:
    return idx[np.linspace(0, len(idx) - 1, n).round().astype(int)]


REFERENCE_LUMPED = LumpedParameters(
    k_112=140.0, k_122=20.0, r_132=1.5, k_113=20.0, k_123=8.0,
    k_212=140.0, k_222=20.0, r_232=1.5, k_213=20.0, k_223=8.0)
"""The lumped parameters the reference was recorded with (the defaults of 2d3b49a; pinned
here so that a change of the shipped defaults does not invalidate the kernel reference)."""


def run(a, P, reduced: np.ndarray, start_side: str) -> np.ndarray:
    TH, THD, _ = chapter2_arrays(a, *reduced.T, start_side=start_side)
    RES = np.zeros((len(reduced), K.NRES))
    K.run_batch(P, TH, THD, 1 if start_side == "right" else 0, RES)
    return RES


REC_NAMES = ("t", "th", "thd", "hip", "phase", "f")
"""The recorded arrays of ``run_cycle``, in its argument order."""


def record(a, P: np.ndarray) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """One recorded pass from :data:`REFERENCE_STATE`: (result vector, recorded arrays)."""
    init = initial_state_front_leg_straight(a, **REFERENCE_STATE)
    nmax = 3400
    rec = (np.zeros(nmax), np.zeros((nmax, 6)), np.zeros((nmax, 6)), np.zeros((nmax, 2)),
           np.zeros(nmax, np.int64), np.zeros((nmax, 2)))
    res = np.zeros(K.NRES)
    K.run_cycle(P, np.radians(init.theta_deg), np.radians(init.thetadot_deg_s), 1, *rec, res)
    return res, rec


def main() -> None:
    a = pilot_subject()
    lp = REFERENCE_LUMPED
    P = parameter_vector(a, lp, k_afo_nm_per_deg=0.0, afo_side="none", options=options_of({}))
    sample = grid_states(SIMULATION_GRID)[::211]
    _, _, ok = chapter2_arrays(a, *sample.T, start_side="right")
    RES = run(a, P, sample, "right")
    done = RES[:, K.R_STATUS] == 1.0
    chosen = np.concatenate([pick(np.where(done)[0], 20), pick(np.where(ok & ~done)[0], 20),
                             pick(np.where(~ok)[0], 10)])
    states = sample[chosen]
    out: dict[str, np.ndarray] = {"states": states}
    for name, (k, afo, start, spec) in CONFIGS.items():
        Pc = parameter_vector(a, lp, k_afo_nm_per_deg=k, afo_side=afo, options=options_of(spec))
        out[f"res/{name}"] = run(a, Pc, states, start)
    # one recorded forward pass (the run_forward path)
    res, rec = record(a, P)
    n = int(res[K.R_NREC])
    out["rec/res"] = res
    for name, arr in zip(REC_NAMES, rec, strict=True):
        out[f"rec/{name}"] = arr[:n]
    g = grid_search(a, lp, grid=SMALL_GRID, options=options_of({}))
    out["grid/best_e"] = np.array(g.global_error)
    out["grid/best_state"] = g.reduced
    out["grid/complete_cycles"] = np.array(g.details["complete_cycles"])
    np.savez_compressed(OUT, **out)
    print(f"{OUT}: {len(states)} states, statuses {RES[chosen, K.R_STATUS].tolist()}, "
          f"{n} recorded steps, small-grid min E {g.global_error:.6f}")


if __name__ == "__main__":
    main()
