"""Numbers of docs/model.md 4, "Body-size scaling of the defaults": the forward defaults scaled
to each body by dynamic similarity (``default_lumped_parameters(body)``, the default) beside the
pilot's numbers for every body (``scaling="none"``), on seven bodies built from the Table 2-1
ratios at the Table 2-7 conditions (0 / 3.4 / 6.9 N m/deg on the left): the fast search's E
(4 starts, 4 x the default budget, so that the comparison is not the search's luck) and whether
the periodic gait is plausible (every step 0.20-0.45 of stature, every swing 0.25-0.55 s); and
each body's Table 2-5 sensitivity grid (no AFO): complete and plausible cycles. The model's
own constants as given (``ModelOptions(constants_scaling="none")``, :data:`CONSTANTS_AS_GIVEN`),
so that this comparison is of the lumped parameters alone, as measured before the constants'
scaling became the default (2026-12-24).

With ``--constants`` (docs/model.md 4, "The model's own constants scaled too"): the body-scaled
defaults on those bodies and four children, with the model's own dimensional constants and the
search's rate units as given (``ModelOptions.constants_scaling="none"``, the default until
2026-12-24) and scaled by similarity (``"similarity"``, the default since); no grids.

    .venv/bin/python scripts/compare_body_scaling.py [-o docs/figures/body_scaling.json]
    .venv/bin/python scripts/compare_body_scaling.py --constants \
        [-o docs/figures/body_scaling_constants.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from app.model.anthropometry import anthropometry_from_stature
from app.model.cycle import run_forward
from app.model.parameters import LUMPED_SCALINGS, ModelOptions, default_lumped_parameters
from app.model.search import (
    FAST_EVALUATIONS,
    PERIODIC_E_MAX,
    PLAUSIBLE_STEP_OVER_STATURE,
    PLAUSIBLE_SWING_S,
    fast_search,
)
from app.model.sensitivity import run_sensitivity_grid

CONDITIONS_NM_PER_DEG = (0.0, 3.4, 6.9)
N_STARTS = 4
BODIES = {"female 1.55 m 48 kg": (1.55, 48.0, "female"),
          "female 1.62 m 56 kg": (1.62, 56.0, "female"),
          "female 1.70 m 65 kg": (1.70, 65.0, "female"),
          "male 1.78 m 68.4 kg (ratios)": (1.78, 68.4, "male"),
          "male 1.763 m 86.4 kg (50th)": (1.763, 86.4, "male"),
          "male 1.70 m 100 kg": (1.70, 100.0, "male"),
          "male 1.90 m 95 kg": (1.90, 95.0, "male")}
CHILDREN = {"child 1.10 m 20 kg (male ratios)": (1.10, 20.0, "male"),
            "child 1.25 m 25 kg (female ratios)": (1.25, 25.0, "female"),
            "child 1.40 m 33 kg (male ratios)": (1.40, 33.0, "male"),
            "child 1.40 m 33 kg (female ratios)": (1.40, 33.0, "female")}
"""Children's statures and masses (about the 50th percentile at 5, 8 and 10 years) with the
adult Table 2-1 ratios (a child's segment proportions differ; the ratios are what afogait
applies to any stature in range)."""
CONSTANTS_SCALINGS = ("none", "similarity")
CONSTANTS_AS_GIVEN = ModelOptions(constants_scaling="none")


def condition(a, params, k: float, options: ModelOptions = CONSTANTS_AS_GIVEN) -> dict:
    side = "left" if k else "none"
    found = fast_search(a, params, k_afo_nm_per_deg=k, afo_side=side, n_starts=N_STARTS,
                        max_evaluations=N_STARTS * FAST_EVALUATIONS, options=options)
    row: dict = {"k_afo": k, "E": None, "periodic": False, "plausible": False}
    if not np.isfinite(found.global_error):
        return row
    g = run_forward(a, params, found.initial_state, k_afo_nm_per_deg=k, afo_side=side,
                    options=options).gait
    steps = [g["step_length_left_m"] / a.stature_m, g["step_length_right_m"] / a.stature_m]
    swings = [g["swing_time_left_s"], g["swing_time_right_s"]]
    (s_lo, s_hi), (w_lo, w_hi) = PLAUSIBLE_STEP_OVER_STATURE, PLAUSIBLE_SWING_S
    row.update(E=round(found.global_error, 3),
               periodic=bool(found.global_error <= PERIODIC_E_MAX),
               step_over_stature=[round(s, 3) for s in steps],
               swing_s=[round(s, 3) for s in swings],
               walking_speed_m_s=round(g["walking_speed_m_s"], 3))
    row["plausible"] = bool(row["periodic"] and all(s_lo <= s <= s_hi for s in steps)
                            and all(w_lo <= w <= w_hi for w in swings))
    return row


def totals(bodies: dict, variants: tuple[str, ...]) -> dict:
    """Per variant, the periodic and the plausible body-condition pairs, and of how many."""
    return {variant: {key: sum(c[key] for e in bodies.values()
                               for c in e[variant]["conditions"])
                      for key in ("periodic", "plausible")}
            | {"of": sum(len(e[variant]["conditions"]) for e in bodies.values())}
            for variant in variants}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", type=Path, default=None)
    ap.add_argument("--constants", action="store_true",
                    help="compare the model's constants as given and scaled (with children)")
    args = ap.parse_args()
    if args.constants:
        constants(args.output or Path("docs/figures/body_scaling_constants.json"))
        return
    args.output = args.output or Path("docs/figures/body_scaling.json")
    out: dict = {"conditions_nm_per_deg": list(CONDITIONS_NM_PER_DEG), "bodies": {}}
    t0 = time.perf_counter()
    for name, spec in BODIES.items():
        a = anthropometry_from_stature(*spec)
        entry: dict = {}
        for scaling in LUMPED_SCALINGS:
            params = default_lumped_parameters(a, scaling)
            run = run_sensitivity_grid(a, params, options=CONSTANTS_AS_GIVEN)
            entry[scaling] = {
                "parameters": {k: round(v, 3) for k, v in params.to_dict().items()},
                "conditions": [condition(a, params, k) for k in CONDITIONS_NM_PER_DEG],
                "grid": {"complete": int(run.complete.sum()),
                         "plausible": int(run.plausible.sum())},
            }
            print(name, scaling, json.dumps(
                {"E": [c["E"] for c in entry[scaling]["conditions"]],
                 "plausible": [c["plausible"] for c in entry[scaling]["conditions"]],
                 **entry[scaling]["grid"]}), flush=True)
        out["bodies"][name] = entry
    out["totals"] = totals(out["bodies"], LUMPED_SCALINGS)
    out["wall_time_s"] = round(time.perf_counter() - t0, 1)
    args.output.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out["totals"]))
    print(f"wrote {args.output}")


def constants(output: Path) -> None:
    out: dict = {"conditions_nm_per_deg": list(CONDITIONS_NM_PER_DEG), "bodies": {}}
    t0 = time.perf_counter()
    for name, spec in {**CHILDREN, **BODIES}.items():
        a = anthropometry_from_stature(*spec)
        params = default_lumped_parameters(a)
        entry: dict = {}
        for scaling in CONSTANTS_SCALINGS:
            opts = ModelOptions(constants_scaling=scaling)
            entry[scaling] = {"conditions": [condition(a, params, k, opts)
                                             for k in CONDITIONS_NM_PER_DEG]}
            print(name, scaling, json.dumps(
                {"E": [c["E"] for c in entry[scaling]["conditions"]],
                 "plausible": [c["plausible"] for c in entry[scaling]["conditions"]]}),
                flush=True)
        out["bodies"][name] = entry
    out["totals"] = totals(out["bodies"], CONSTANTS_SCALINGS)
    out["wall_time_s"] = round(time.perf_counter() - t0, 1)
    output.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out["totals"]))
    print(f"wrote {output}")


if __name__ == "__main__":
    main()
