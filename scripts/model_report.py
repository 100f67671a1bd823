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
from app.model.search import fast_search
from app.model.sensitivity import (
    SENSITIVITY_INPUTS,
    run_sensitivity_grid,
    sequential_contributions_pct,
)
from app.model.state import chapter2_arrays, initial_state_front_leg_straight

TABLE_2_7 = {  # seed predicted states (front hip, back hip, back knee, rates), k_AFO
    "NAFO": ((19, -19, 32, -150, 150, 200), 0.0),
    "AFO1": ((11, -11, 34, -100, 150, 250), 3.4),
    "AFO2": ((11, -9, 35, -100, 150, 250), 6.9),
}


def _stats(x: np.ndarray) -> list[float]:
    return [float(np.mean(x)), float(np.std(x, ddof=1)) if len(x) > 1 else 0.0,
            float(np.min(x)), float(np.max(x))]


def grid_summary(a, k_afo: float, side: str) -> tuple[dict, np.ndarray, np.ndarray]:
    t = time.perf_counter()
    run = run_sensitivity_grid(a, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=k_afo,
                               afo_side=side, options=ModelOptions())
    RES, ok, geometric, states = run.results, run.complete, run.geometric, run.states
    sl, sw, st = run.step_length_m, run.swing_time_s, run.stance_time_s
    ratio = sl / a.stature_m
    plausible = run.plausible
    E = run.global_error
    summary = {
        "states": len(states), "seconds": time.perf_counter() - t,
        "geometrically_feasible": int(np.sum(geometric)), "complete": int(ok.sum()),
        "complete_and_plausible": int(plausible.sum()),
        "min_E": float(E.min()) if np.isfinite(E.min()) else None,
        "best_state": states[int(np.argmin(E))].tolist(),
    }

    def contributions(mask: np.ndarray, y: np.ndarray) -> dict:
        values = sequential_contributions_pct(states[mask], y[mask])
        return dict(zip(SENSITIVITY_INPUTS, values.tolist(), strict=True))

    sl0 = run.initial_step_length_m
    first = run.first_swing
    summary["initial_step_length"] = {
        "note": "heel to heel at t0: the seed's S_L of Table 2-6 (the initial geometry)",
        "over_geometrically_feasible": {"n": int(geometric.sum()),
                                        "step_length_m": _stats(sl0[geometric]),
                                        "contribution_pct": contributions(geometric, sl0)},
    }
    summary["first_swing"] = {
        "note": "states whose first swing ended in a heel strike (complete or not)",
        "n": int(first.sum()), "swing_time_s": _stats(sw[first]) if first.any() else None,
        "contribution_pct": {"swing_time": contributions(first, sw),
                             "step_length_at_heel_strike": contributions(first, sl)},
    }
    if ok.any():
        summary.update(
            step_length_over_stature=_stats(ratio[ok]), swing_time_s=_stats(sw[ok]),
            stance_time_s=_stats(st[ok]), step_length_m=_stats(sl[ok]),
            initial_step_length_m=_stats(sl0[ok]),
            initial_step_length_over_stature=_stats(sl0[ok] / a.stature_m))
        TH, THD, _ = chapter2_arrays(a, *states[ok].T, start_side="right")
        end = RES[ok][:, K.R_TH_END:K.R_TH_END + 6]
        endd = RES[ok][:, K.R_THD_END:K.R_THD_END + 6]
        e_th = np.abs(np.degrees(end - TH))
        e_thd = np.abs(np.degrees(endd - THD))
        summary["error_theta_deg"] = {f"e{n}": _stats(e_th[:, i]) for i, n in
                                      enumerate(("11", "12", "13", "21", "22", "23"))}
        summary["error_thetadot_deg_s"] = {f"e{n}": _stats(e_thd[:, i]) for i, n in
                                           enumerate(("11", "12", "13", "21", "22", "23"))}
        summary["contribution_pct"] = {
            "step_length": contributions(ok, sl),
            "initial_step_length": contributions(ok, sl0),
            "swing_time": contributions(ok, sw),
            "stance_time": contributions(ok, st),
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
