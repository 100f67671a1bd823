"""Ablation of the mechanisms added to the seed's structure (docs/model.md, "Additions").

For the pilot subject of Table 2-1 without AFO: complete cycles over the Table 2-5 sensitivity
grid (6,480 states), the grid's smallest global error E, and the fast search's E, for the
default model and for each addition switched back to the seed's structure.

    .venv/bin/python scripts/model_ablation.py [--out docs/figures/ablation.json]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from app.model import kernel as K  # noqa: N812
from app.model.anthropometry import pilot_subject
from app.model.parameters import (
    DEFAULT_LUMPED_PARAMETERS,
    PRIOR_LUMPED_PARAMETERS,
    TABLE_2_2_LUMPED_PARAMETERS,
    ModelOptions,
)
from app.model.params_vector import parameter_vector
from app.model.search import SENSITIVITY_GRID, batch_errors, fast_search, grid_states

D = ModelOptions()
VARIANTS = {
    "default": (DEFAULT_LUMPED_PARAMETERS, D),
    "k_i12 140, k_i13 20 (the inverse prior; the defaults until 2026-12-24)":
        (PRIOR_LUMPED_PARAMETERS, D),
    "k_i12 and k_i13 of Table 2-2 (20 N m/rad)": (TABLE_2_2_LUMPED_PARAMETERS, D),
    "lumped springs read as N m/deg": (DEFAULT_LUMPED_PARAMETERS,
                                       replace(D, lumped_unit="nm_per_deg")),
    "no knee extension stop": (DEFAULT_LUMPED_PARAMETERS,
                               replace(D, knee_stop_k_nm_per_rad=0.0,
                                       knee_stop_c_nms_per_rad=0.0)),
    "swing knee rest angle 0": (DEFAULT_LUMPED_PARAMETERS, replace(D, swing_knee_rest_deg=0.0)),
    "constant push-off (no fade)": (DEFAULT_LUMPED_PARAMETERS, replace(D, push_off_fade_deg=0.0)),
    "instant neutral swing ankle": (DEFAULT_LUMPED_PARAMETERS, replace(D, swing_ankle_tau_s=0.0)),
    "continuity instead of plastic impact": (DEFAULT_LUMPED_PARAMETERS,
                                             replace(D, impact="continuity")),
    "heel rocker instead of flat-foot strike": (DEFAULT_LUMPED_PARAMETERS,
                                                replace(D, heel_strike="heel_rocker")),
    "hip torques between the legs": (DEFAULT_LUMPED_PARAMETERS,
                                     replace(D, hip_torque="between_legs")),
    "seed structure (all additions off)": (TABLE_2_2_LUMPED_PARAMETERS,
                                           ModelOptions.seed_structure()),
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs/figures/ablation.json")
    ap.add_argument("--no-search", action="store_true")
    args = ap.parse_args()
    a = pilot_subject()
    states = grid_states(SENSITIVITY_GRID)
    rows = []
    for name, (params, opts) in VARIANTS.items():
        t = time.perf_counter()
        P = parameter_vector(a, params, k_afo_nm_per_deg=0.0, afo_side="none", options=opts)
        E, RES, _, _ = batch_errors(P, a, states, "right")
        ok = RES[:, K.R_STATUS] == 1.0
        row = {"variant": name, "complete": int(ok.sum()), "of": len(states),
               "grid_min_E": float(E.min()) if np.isfinite(E.min()) else None}
        if ok.any():
            sw = RES[ok, K.R_T + 1] - RES[ok, K.R_T]
            row["swing_s_median"] = float(np.median(sw))
            row["step_over_stature_median"] = float(np.median(RES[ok, K.R_SL + 1]) / a.stature_m)
        if not args.no_search:
            r = fast_search(a, params, options=opts)
            row["fast_search_E"] = r.global_error if np.isfinite(r.global_error) else None
        row["seconds"] = time.perf_counter() - t
        rows.append(row)
        print(json.dumps(row), flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
