"""Search benchmarks (issue 3): batch forward passes per second, the full Table 2-5 simulation
grid (527,280 states; a fixed fraction run and extrapolated unless --full), the fast search per
stiffness, their ratio, and a 9-point what-if sweep.

    .venv/bin/python bench/bench_search.py [--fraction 0.02] [--full] [--no-whatif]
                                           [--baseline REV]

The grid is timed through :func:`app.model.search.grid_search` (chunked compiled batches on
all cores; with --fraction f it evaluates every round(1/f)-th state, labelled extrapolated).
``--baseline REV`` (a git revision, e.g. 2d3b49a) also times that revision's kernel on the same
work, interleaved with the current one (same machine load): the batch, the grid fraction (as
that revision's grid_search ran it: every state through batch_errors, chunk by chunk) and the
fast search; results must be identical.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _baseline import load_kernel

import app.model.search as search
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
    grid_search,
    grid_states,
    grid_values,
)


def _load() -> str:
    la = os.getloadavg()
    return f"load average {la[0]:.1f}"


def _old_grid(P, a, states: np.ndarray, chunk: int = 20000) -> tuple[float, int]:
    """The grid_search loop of the baseline revision (every state through batch_errors)."""
    best = np.inf
    done = 0
    for i in range(0, len(states), chunk):
        E, RES, _, _ = batch_errors(P, a, states[i:i + chunk], "right")
        done += int(np.sum(RES[:, K.R_STATUS] == 1.0))
        best = min(best, float(np.min(E)))
    return best, done


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--fraction", type=float, default=0.02)
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--no-whatif", action="store_true")
    ap.add_argument("--baseline", default=None, help="git revision to time side by side")
    args = ap.parse_args()
    a = pilot_subject()
    params = DEFAULT_LUMPED_PARAMETERS
    P = parameter_vector(a, params, k_afo_nm_per_deg=0.0, afo_side="none",
                         options=ModelOptions())
    print(f"cores: {os.cpu_count()}, {_load()}")
    kernels = {"current": K}
    if args.baseline:
        kernels[f"baseline {args.baseline}"], _ = load_kernel(args.baseline)
    sens = grid_states(SENSITIVITY_GRID)
    n_full = int(np.prod([len(v) for v in grid_values(SIMULATION_GRID)]))
    stride = 1 if args.full else max(1, round(1 / args.fraction))
    label = "measured" if args.full else (f"extrapolated from every {stride}th state "
                                          f"({-(-n_full // stride)} states)")
    out: dict[str, dict[str, float]] = {}
    for mod in kernels.values():  # warm-up (compile / cache load)
        search.K = mod
        batch_errors(P, a, sens[:4], "right")
    for name, mod in kernels.items():
        search.K = mod
        r: dict[str, float] = {}
        t = time.perf_counter()
        _, RES, _, _ = batch_errors(P, a, sens, "right")
        dt = time.perf_counter() - t
        r["batch_per_s"] = len(sens) / dt
        r["sens_complete"] = int(np.sum(RES[:, K.R_STATUS] == 1))
        print(f"[{name}] sensitivity grid: {len(sens)} states in {dt:.2f} s -> "
              f"{len(sens) / dt:.0f} batch forward passes per second; complete "
              f"{r['sens_complete']} ({_load()})")
        t = time.perf_counter()
        c = time.process_time()
        if name == "current":
            g = grid_search(a, params, grid=SIMULATION_GRID, stride=stride)
            best, n_done = g.global_error, g.details["complete_cycles"]
        else:
            best, n_done = _old_grid(P, a, grid_states(SIMULATION_GRID)[::stride])
        dt = time.perf_counter() - t
        cpu = (time.process_time() - c) * stride
        r["grid_s"] = dt * stride
        r["grid_best"] = best
        print(f"[{name}] full simulation grid ({n_full:,} states): {dt * stride:.1f} s "
              f"({label}; this fraction {dt:.1f} s, min E {best:.4f}, {n_done} complete); "
              f"target <= 120 s ({_load()}); CPU {cpu:.0f} s, so about "
              f"{cpu / os.cpu_count():.0f} s wall on {os.cpu_count()} idle cores")
        t = time.perf_counter()
        fr = fast_search(a, params)
        r["fast_s"] = time.perf_counter() - t
        r["fast_e"] = fr.global_error
        print(f"[{name}] fast search (no AFO): {r['fast_s']:.2f} s, E = {fr.global_error:.3f}, "
              f"{fr.evaluations} forward passes; target <= 2 s ({_load()})")
        print(f"[{name}] grid / fast wall-time ratio: {r['grid_s'] / r['fast_s']:.0f}")
        out[name] = r
    search.K = K
    if args.baseline:
        cur, base = out["current"], out[f"baseline {args.baseline}"]
        print(f"speed-up: batch {cur['batch_per_s'] / base['batch_per_s']:.1f}x, grid "
              f"{base['grid_s'] / cur['grid_s']:.1f}x, fast search "
              f"{base['fast_s'] / cur['fast_s']:.1f}x; same min E (grid, fast): "
              f"{cur['grid_best'] == base['grid_best']}, {cur['fast_e'] == base['fast_e']}")
    if not args.no_whatif:
        t = time.perf_counter()
        doc = run_whatif(a, params, afo_side="left", k_afo_values=DEFAULT_K_AFO_VALUES,
                         include_trajectory=False)
        print(f"9-point what-if sweep: {time.perf_counter() - t:.1f} s; target <= 10 s; "
              f"recommendation {doc['recommendation']['k_afo']} ({_load()})")


if __name__ == "__main__":
    main()
