"""Search benchmarks (issue 3): batch forward passes per second, the full Table 2-5 simulation
grid (527,280 states; a fixed fraction run and extrapolated unless --full), the fast search per
stiffness, their ratio, and a 9-point what-if sweep.

    .venv/bin/python bench/bench_search.py [--fraction 0.02] [--full] [--no-whatif]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from app.analysis.whatif import DEFAULT_K_AFO_VALUES, run_whatif
from app.model import kernel as K  # noqa: N812
from app.model.anthropometry import pilot_subject
from app.model.parameters import DEFAULT_LUMPED_PARAMETERS, ModelOptions
from app.model.params_vector import parameter_vector
from app.model.search import (
    SENSITIVITY_GRID,
    SIMULATION_GRID,
    batch_errors,
    fast_search,
    grid_states,
)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--fraction", type=float, default=0.02)
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--no-whatif", action="store_true")
    args = ap.parse_args()
    a = pilot_subject()
    params = DEFAULT_LUMPED_PARAMETERS
    P = parameter_vector(a, params, k_afo_nm_per_deg=0.0, afo_side="none",
                         options=ModelOptions())
    print(f"cores: {os.cpu_count()}, load average: {os.getloadavg()[0]:.1f}")
    # warm-up (compile / cache load)
    batch_errors(P, a, grid_states(SENSITIVITY_GRID)[:4], "right")
    sens = grid_states(SENSITIVITY_GRID)
    t = time.perf_counter()
    _, RES, _, _ = batch_errors(P, a, sens, "right")
    dt = time.perf_counter() - t
    print(f"sensitivity grid: {len(sens)} states in {dt:.2f} s -> {len(sens) / dt:.0f} batch "
          f"forward passes per second; complete {int(np.sum(RES[:, K.R_STATUS] == 1))}")
    full = grid_states(SIMULATION_GRID)
    if args.full:
        sample = full
    else:
        step = max(1, round(1 / args.fraction))
        sample = full[::step]
    t = time.perf_counter()
    batch_errors(P, a, sample, "right")
    dt = time.perf_counter() - t
    grid_s = dt * len(full) / len(sample)
    label = "measured" if args.full else (f"extrapolated from {len(sample)} states "
                                          f"(every {round(len(full) / len(sample))}th)")
    print(f"full simulation grid (527,280 states): {grid_s:.1f} s ({label}); target <= 120 s")
    t = time.perf_counter()
    r = fast_search(a, params)
    fast_s = time.perf_counter() - t
    print(f"fast search (no AFO): {fast_s:.2f} s, E = {r.global_error:.3f}, {r.evaluations} "
          f"forward passes; target <= 2 s")
    print(f"grid / fast wall-time ratio: {grid_s / fast_s:.0f}")
    if not args.no_whatif:
        t = time.perf_counter()
        doc = run_whatif(a, params, afo_side="left", k_afo_values=DEFAULT_K_AFO_VALUES,
                         include_trajectory=False)
        print(f"9-point what-if sweep: {time.perf_counter() - t:.1f} s; target <= 10 s; "
              f"recommendation {doc['recommendation']['k_afo']}")


if __name__ == "__main__":
    main()
