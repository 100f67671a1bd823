"""Numbers of docs/model.md: the pilot's sensitivity grid, the Table 2-7 states and AFO
conditions, the 50th-percentile male sensitivity analysis (Table 2-6 form), the what-if sweep.

    .venv/bin/python scripts/model_report.py [--out docs/figures/model_report.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from app.analysis.whatif import run_whatif
from app.errors import InputError
from app.model import kernel as K  # noqa: N812
from app.model.anthropometry import anthropometry_from_stature, pilot_subject
from app.model.cycle import run_forward
from app.model.parameters import DEFAULT_LUMPED_PARAMETERS, ModelOptions
from app.model.params_vector import parameter_vector
from app.model.search import SENSITIVITY_GRID, batch_errors, fast_search, grid_states
from app.model.state import chapter2_arrays, initial_state_front_leg_straight

TABLE_2_7 = {  # seed predicted states (front hip, back hip, back knee, rates), k_AFO
    "NAFO": ((19, -19, 32, -150, 150, 200), 0.0),
    "AFO1": ((11, -11, 34, -100, 150, 250), 3.4),
    "AFO2": ((11, -9, 35, -100, 150, 250), 6.9),
}
NAMES = ("theta_11", "theta_21", "theta_22", "thetadot_11", "thetadot_21", "thetadot_22")


def _stats(x: np.ndarray) -> list[float]:
    return [float(np.mean(x)), float(np.std(x, ddof=1)) if len(x) > 1 else 0.0,
            float(np.min(x)), float(np.max(x))]


def contributions(X: np.ndarray, y: np.ndarray) -> list[float]:
    """Percent of the variance of y explained by each input in turn (sequential, type I sums
    of squares of a linear regression in the seed's input order)."""
    total = float(np.sum((y - y.mean()) ** 2))
    if total <= 0:
        return [0.0] * X.shape[1]
    out = []
    prev = 0.0
    for j in range(1, X.shape[1] + 1):
        A = np.column_stack([np.ones(len(y)), X[:, :j]])
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        ss = float(np.sum((A @ coef - y.mean()) ** 2))
        out.append(100.0 * (ss - prev) / total)
        prev = ss
    return out


def grid_summary(a, k_afo: float, side: str) -> tuple[dict, np.ndarray, np.ndarray]:
    P = parameter_vector(a, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=k_afo, afo_side=side,
                         options=ModelOptions())
    states = grid_states(SENSITIVITY_GRID)
    t = time.perf_counter()
    E, RES, TH, THD = batch_errors(P, a, states, "right")
    _, _, geometric = chapter2_arrays(a, *states.T, start_side="right")
    # a Chapter 2 state needs the back toe on the ground (Eq. 2-16*); with the seed's neutral
    # swing ankle the kernel does not check it, so it is applied here (as grid_search does)
    ok = (RES[:, K.R_STATUS] == 1.0) & geometric
    sl = RES[:, K.R_SL + 1]  # right step (the start leg's swing), as the seed's S_L
    sw = RES[:, K.R_T + 1] - RES[:, K.R_T]
    st = RES[:, K.R_T + 4] - RES[:, K.R_T + 1]
    ratio = sl / a.stature_m
    plausible = ok & (ratio >= 0.20) & (ratio <= 0.45) & (sw >= 0.25) & (sw <= 0.55)
    feasible = int(np.sum(geometric))
    summary = {
        "states": len(states), "seconds": time.perf_counter() - t,
        "geometrically_feasible": feasible, "complete": int(ok.sum()),
        "complete_and_plausible": int(plausible.sum()),
        "min_E": float(E.min()) if np.isfinite(E.min()) else None,
        "best_state": states[int(np.argmin(E))].tolist(),
    }
    if ok.any():
        summary.update(
            step_length_over_stature=_stats(ratio[ok]), swing_time_s=_stats(sw[ok]),
            stance_time_s=_stats(st[ok]), step_length_m=_stats(sl[ok]))
        end = RES[ok][:, K.R_TH_END:K.R_TH_END + 6]
        endd = RES[ok][:, K.R_THD_END:K.R_THD_END + 6]
        e_th = np.abs(np.degrees(end - TH[ok]))
        e_thd = np.abs(np.degrees(endd - THD[ok]))
        summary["error_theta_deg"] = {f"e{n}": _stats(e_th[:, i]) for i, n in
                                      enumerate(("11", "12", "13", "21", "22", "23"))}
        summary["error_thetadot_deg_s"] = {f"e{n}": _stats(e_thd[:, i]) for i, n in
                                           enumerate(("11", "12", "13", "21", "22", "23"))}
        X = states[ok]
        summary["contribution_pct"] = {
            "step_length": dict(zip(NAMES, contributions(X, sl[ok]), strict=True)),
            "swing_time": dict(zip(NAMES, contributions(X, sw[ok]), strict=True)),
            "stance_time": dict(zip(NAMES, contributions(X, st[ok]), strict=True)),
        }
    reasons: dict[str, int] = {}
    for r, g in zip(RES[~ok], geometric[~ok], strict=True):
        key = K.REASONS[int(r[K.R_REASON])] if g else K.REASONS[1]
        reasons[key] = reasons.get(key, 0) + 1
    summary["failures"] = reasons
    return summary, E, RES


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs/figures/model_report.json")
    ap.add_argument("--no-whatif", action="store_true")
    args = ap.parse_args()
    out: dict = {}
    pilot = pilot_subject()
    out["pilot_sensitivity_grid"], _, _ = grid_summary(pilot, 0.0, "none")
    print("pilot grid", out["pilot_sensitivity_grid"]["complete"], flush=True)
    male50 = anthropometry_from_stature(1.763, 86.4, "male")
    out["male50_sensitivity_grid"], _, _ = grid_summary(male50, 0.0, "none")
    print("male50 grid", out["male50_sensitivity_grid"]["complete"], flush=True)
    seeded = {}
    for name, (state, k) in TABLE_2_7.items():
        side = "left" if k > 0 else "none"
        entry: dict = {"seed_state": state, "k_afo": k}
        try:
            init = initial_state_front_leg_straight(
                pilot, front_hip_deg=state[0], back_hip_deg=state[1], back_knee_deg=state[2],
                front_hip_rate_deg_s=state[3], back_hip_rate_deg_s=state[4],
                back_knee_rate_deg_s=state[5])
            r = run_forward(pilot, DEFAULT_LUMPED_PARAMETERS, init, k_afo_nm_per_deg=k,
                            afo_side=side, options=ModelOptions())
            entry.update(status=r.status, phase=r.phase, reason=r.reason,
                         global_error=r.global_error,
                         gait={g: v for g, v in r.gait.items() if isinstance(v, float)})
        except InputError as exc:
            entry.update(status="rejected", reason=str(exc))
        t = time.perf_counter()
        found = fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=k,
                            afo_side=side)
        if "prev" in seeded:  # also continue from the previous condition's state
            warm = fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=k,
                               afo_side=side, seeds=np.array(seeded["prev"], float)[None, :],
                               warm=True, max_evaluations=1200)
            if warm.global_error < found.global_error:
                found = warm
        f = run_forward(pilot, DEFAULT_LUMPED_PARAMETERS, found.initial_state,
                        k_afo_nm_per_deg=k, afo_side=side, options=ModelOptions())
        d = f.to_dict(include_trajectory=False)
        entry["search"] = {**found.to_dict(), "seconds": time.perf_counter() - t,
                           "gait": {g: v for g, v in d["gait"].items()
                                    if isinstance(v, (float, int))},
                           "error_vectors": d["error_vectors"],
                           "initial_state": d["initial_state"],
                           "min_front_vertical_force_n":
                               d["diagnostics"]["min_front_vertical_force_n"],
                           "min_swing_toe_clearance_m":
                               d["diagnostics"]["min_swing_toe_clearance_m"]}
        seeded["prev"] = found.reduced.tolist()
        out[f"table_2_7_{name}"] = entry
        print(name, found.global_error, flush=True)
    if not args.no_whatif:
        t = time.perf_counter()
        w = run_whatif(pilot, DEFAULT_LUMPED_PARAMETERS, afo_side="left",
                       include_trajectory=False)
        out["whatif"] = {"seconds": time.perf_counter() - t, "trade_off": w["trade_off"],
                         "recommendation": w["recommendation"]}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
