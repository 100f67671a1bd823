"""Numbers of docs/model.md 4, "Calibrated defaults": the inverse prior (k_i12 = 140 N m/rad,
the defaults until 2026-12-24) beside Table 2-2 with k_i12 = 200, the shipped defaults
(k_i12 = 200, k_i13 = 24) and any further sets given, on

* the pilot at the Table 2-7 conditions (0 / 3.4 / 6.9 N m/deg on the left): E and the gait of
  the default fast search;
* other bodies built from the Table 2-1-style ratios, the same three conditions: E;
* the pilot's Table 2-5 sensitivity grid (no AFO): complete and plausible cycles;
* the default 9-point what-if sweep (pilot, AFO left): how many stiffnesses are periodic.

    .venv/bin/python scripts/compare_calibrations.py [--set NAME=k12,k22,r32,k13,k23 ...]
        [--constants-scaling similarity|none] [-o docs/figures/calibration_comparison.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from app.analysis.whatif import run_whatif
from app.model.anthropometry import anthropometry_from_stature, pilot_subject
from app.model.cycle import run_forward
from app.model.parameters import (
    DEFAULT_LUMPED_PARAMETERS,
    PRIOR_LUMPED_PARAMETERS,
    LumpedParameters,
    ModelOptions,
)
from app.model.search import (
    PERIODIC_E_MAX,
    PLAUSIBLE_STEP_OVER_STATURE,
    PLAUSIBLE_SWING_S,
    fast_search,
)
from app.model.sensitivity import run_sensitivity_grid

CONDITIONS_NM_PER_DEG = (0.0, 3.4, 6.9)
BODIES = {"female 1.62 m 56 kg": (1.62, 56.0, "female"),
          "female 1.70 m 65 kg": (1.70, 65.0, "female"),
          "male 1.78 m 68.4 kg (ratios)": (1.78, 68.4, "male"),
          "male 1.763 m 86.4 kg (50th)": (1.763, 86.4, "male")}
GAIT_KEYS = ("step_length_left_m", "step_length_right_m", "swing_time_left_s",
             "swing_time_right_s", "walking_speed_m_s", "si_step_length_pct",
             "si_swing_time_pct")


def from_five(text: str) -> LumpedParameters:
    return LumpedParameters.same_on_both_sides(*(float(v) for v in text.split(",")))


def _side(k: float) -> str:
    return "left" if k else "none"


def conditions(a, params: LumpedParameters, with_gait: bool,
               options: ModelOptions) -> list[dict]:
    out = []
    for k in CONDITIONS_NM_PER_DEG:
        found = fast_search(a, params, k_afo_nm_per_deg=k, afo_side=_side(k), options=options)
        row: dict = {"k_afo": k, "E": found.global_error if np.isfinite(found.global_error)
                     else None}
        if with_gait and np.isfinite(found.global_error):
            g = run_forward(a, params, found.initial_state, k_afo_nm_per_deg=k,
                            afo_side=_side(k), options=options).gait
            row["gait"] = {n: round(float(g[n]), 4) for n in GAIT_KEYS}
        out.append(row)
    return out


def grid(a, params: LumpedParameters, options: ModelOptions) -> dict:
    run = run_sensitivity_grid(a, params, options=options)
    ok = run.complete
    with np.errstate(invalid="ignore"):
        short = ok & (run.step_length_m / a.stature_m < PLAUSIBLE_STEP_OVER_STATURE[0])
        long_swing = ok & (run.swing_time_s > PLAUSIBLE_SWING_S[1])
    return {"complete": int(ok.sum()), "plausible": int(run.plausible.sum()),
            "short_steps": int(short.sum()), "swing_over_0_55_s": int(long_swing.sum())}


def whatif_periodic(a, params: LumpedParameters, options: ModelOptions) -> dict:
    doc = run_whatif(a, params, afo_side="left", include_trajectory=False, options=options)
    es = [r.get("global_error") for r in doc["results"]]
    return {"E": es, "periodic": sum(1 for e in es if e is not None and e <= PERIODIC_E_MAX),
            "of": len(es)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", action="append", default=[], metavar="NAME=k12,k22,r32,k13,k23")
    ap.add_argument("-o", "--output", type=Path,
                    default=Path("docs/figures/calibration_comparison.json"))
    ap.add_argument("--constants-scaling", choices=("similarity", "none"),
                    default="similarity",
                    help="ModelOptions.constants_scaling for every run (pinned here, so the "
                         "other bodies' rows do not move with the default; similarity, the "
                         "default since 2026-12-24, is what the docs' table was run with)")
    args = ap.parse_args()
    options = ModelOptions(constants_scaling=args.constants_scaling)
    sets = {"prior (k_i12 140)": PRIOR_LUMPED_PARAMETERS,
            "k_i12 200": from_five("200,20,1.5,20,8"),
            "defaults (k_i12 200, k_i13 24)": DEFAULT_LUMPED_PARAMETERS}
    for spec in args.set:
        name, five = spec.split("=")
        sets[name] = from_five(five)
    pilot = pilot_subject()
    out: dict = {"conditions_nm_per_deg": list(CONDITIONS_NM_PER_DEG),
                 "constants_scaling": args.constants_scaling, "sets": {}}
    t0 = time.perf_counter()
    for name, params in sets.items():
        entry = {"parameters": params.to_dict(),
                 "pilot": conditions(pilot, params, with_gait=True, options=options),
                 "bodies": {b: [r["E"] for r in conditions(anthropometry_from_stature(*spec),
                                                            params, with_gait=False,
                                                            options=options)]
                            for b, spec in BODIES.items()},
                 "pilot_grid": grid(pilot, params, options),
                 "pilot_whatif": whatif_periodic(pilot, params, options)}
        out["sets"][name] = entry
        print(name, json.dumps({k: entry[k] for k in ("bodies", "pilot_grid")}), flush=True)
    out["wall_time_s"] = round(time.perf_counter() - t0, 1)
    args.output.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
