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
from app.model.anthropometry import anthropometry_from_stature, pilot_subject
from app.model.cycle import run_forward
from app.model.parameters import (
    DEFAULT_LUMPED_PARAMETERS,
    ModelOptions,
    default_lumped_parameters,
)
from app.model.search import fast_search
from app.model.sensitivity import run_sensitivity_grid, sensitivity_table
from app.model.state import initial_state_front_leg_straight

TABLE_2_7 = {  # seed predicted states (front hip, back hip, back knee, rates), k_AFO
    "NAFO": ((19, -19, 32, -150, 150, 200), 0.0),
    "AFO1": ((11, -11, 34, -100, 150, 250), 3.4),
    "AFO2": ((11, -9, 35, -100, 150, 250), 6.9),
}


def grid_summary(a, k_afo: float, side: str) -> dict:
    """Table 2-6 of the sensitivity grid (``app.model.sensitivity.sensitivity_table``), under
    the body's defaults (the pilot's own; scaled by dynamic similarity for another body)."""
    t = time.perf_counter()
    run = run_sensitivity_grid(a, default_lumped_parameters(a), k_afo_nm_per_deg=k_afo,
                               afo_side=side, options=ModelOptions())
    return {**sensitivity_table(run), "seconds": time.perf_counter() - t}


def whatif_entry(pilot) -> dict:
    """The pilot's default what-if (AFO left, 9 stiffnesses, each searched on its own, in one
    process): its time, trade-off curves and recommendation."""
    t = time.perf_counter()
    w = run_whatif(pilot, DEFAULT_LUMPED_PARAMETERS, afo_side="left", include_trajectory=False)
    return {"seconds": time.perf_counter() - t, "trade_off": w["trade_off"],
            "recommendation": w["recommendation"],
            "periodic": [r["periodic"] for r in w["results"]]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs/figures/model_report.json")
    ap.add_argument("--no-whatif", action="store_true")
    ap.add_argument("--whatif-only", action="store_true",
                    help="run only the what-if and replace its entry in the existing --out")
    args = ap.parse_args()
    out: dict = {}
    pilot = pilot_subject()
    if args.whatif_only:
        out = json.loads(Path(args.out).read_text())
        out["whatif"] = whatif_entry(pilot)
        Path(args.out).write_text(json.dumps(out, indent=1, default=float))
        return
    out["pilot_sensitivity_grid"] = grid_summary(pilot, 0.0, "none")
    print("pilot grid", out["pilot_sensitivity_grid"]["complete"], flush=True)
    male50 = anthropometry_from_stature(1.763, 86.4, "male")
    out["male50_sensitivity_grid"] = grid_summary(male50, 0.0, "none")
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
        out["whatif"] = whatif_entry(pilot)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
