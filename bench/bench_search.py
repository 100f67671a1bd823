"""Search benchmarks (issue 3): batch forward passes per second, the full Table 2-5 simulation
grid (527,280 states, measured in full; with --fraction f a fixed fraction, extrapolated), the
fast search per
stiffness, their ratio, a 9-point what-if sweep, and a 9-point patient what-if with the
lumped parameters adapted minimally (``adaptation="minimal"``).

    .venv/bin/python bench/bench_search.py [--fraction 0.02] [--no-whatif]
                                           [--baseline REV] [--repeats N]

The grid is timed through :func:`app.model.search.grid_search` (chunked compiled batches on
all cores; with --fraction f it evaluates every round(1/f)-th state, labelled extrapolated:
the 1/50 fraction runs 2-3 s and its extrapolation varied 112-139 s between two runs minutes
apart, where the full grid measured 113.8 and 116.6 s, so the full grid is the default).
``--baseline REV`` (a git revision, e.g. 2d3b49a) also times that revision's kernel on the same
work, interleaved with the current one (same machine load): the batch, the grid fraction (as
that revision's grid_search ran it: every state through batch_errors, chunk by chunk) and the
fast search; results must be identical. With --baseline the fast search at 0, 3.4 and 6.9 N m/deg
(AFO left) and the 9-point what-if are also timed as that revision ran them (its own
search.py and kernel), old and new alternating ``--repeats`` times (medians, with the load
average), with each one's E.
"""

from __future__ import annotations

import argparse
import importlib
import os
import statistics
import subprocess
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


def _load_search(rev: str, kernel_module) -> object:
    """app/model/search.py of ``rev`` as a module of its own, using ``kernel_module``."""
    import tempfile

    root = Path(__file__).resolve().parents[1]
    sha = subprocess.run(["git", "rev-parse", "--short=12", rev], cwd=root, check=True,
                         capture_output=True, text=True).stdout.strip()
    folder = Path(tempfile.gettempdir()) / f"afogait-baseline-{sha}"
    folder.mkdir(exist_ok=True)
    name = f"baseline_search_{sha}"
    text = subprocess.run(["git", "show", f"{sha}:app/model/search.py"], cwd=root, check=True,
                          capture_output=True, text=True).stdout
    text = text.replace("from app.model import kernel as K  # noqa: N812",
                        f"import {kernel_module.__name__} as K  # noqa: N812")
    (folder / f"{name}.py").write_text(text)
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))
    return importlib.import_module(name)


def _side_by_side(a, params, old_search, repeats: int, whatif: bool) -> None:
    """The fast search at 0, 3.4, 6.9 N m/deg (AFO left) and the what-if, old and new
    alternating (the order flips each repeat); medians and the load average."""
    import inspect

    def as_called_now(fast_search):  # a baseline before the two-step search has no coarse_share
        if "coarse_share" in inspect.signature(fast_search).parameters:
            return fast_search
        return lambda *args, coarse_share=None, **kwargs: fast_search(*args, **kwargs)

    current_fast_search = search.fast_search
    mods = {"baseline": old_search, "current": search}
    times: dict[tuple[str, str], list[float]] = {}
    errors: dict[tuple[str, str], float] = {}
    loads = []
    jobs = [(f"fast search k_afo {k:g}", k) for k in (0.0, 3.4, 6.9)]
    if whatif:
        jobs.append(("9-point what-if", None))
    for rep in range(repeats):
        for label, k in jobs:
            order = list(mods.items()) if rep % 2 == 0 else list(mods.items())[::-1]
            for name, mod in order:
                t = time.perf_counter()
                if k is None:
                    # the what-if's searches (app.model.search.seeded_search) call the
                    # module's fast_search: that revision's, for the time being
                    search.fast_search = as_called_now(mod.fast_search)
                    try:
                        doc = run_whatif(a, params, afo_side="left",
                                         k_afo_values=DEFAULT_K_AFO_VALUES,
                                         include_trajectory=False)
                    finally:
                        search.fast_search = current_fast_search
                    e = sum(r["global_error"] or 0.0 for r in doc["results"])
                else:
                    e = mod.fast_search(a, params, k_afo_nm_per_deg=k,
                                        afo_side="left").global_error
                times.setdefault((label, name), []).append(time.perf_counter() - t)
                errors[(label, name)] = e
                loads.append(os.getloadavg()[0])
    for label, _ in jobs:
        old = statistics.median(times[(label, "baseline")])
        new = statistics.median(times[(label, "current")])
        what = "sum of E" if label.startswith("9") else "E"
        print(f"side by side, {label}: baseline {old:.2f} s, current {new:.2f} s (medians of "
              f"{repeats}; {old / new:.2f}x); {what} {errors[(label, 'baseline')]:.4f} vs "
              f"{errors[(label, 'current')]:.4f}")
    print(f"side by side: load average median {statistics.median(loads):.1f} "
          f"(range {min(loads):.1f}-{max(loads):.1f})")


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
    ap.add_argument("--fraction", type=float, default=None,
                    help="run every round(1/f)-th grid state and extrapolate (default: all)")
    ap.add_argument("--no-whatif", action="store_true")
    ap.add_argument("--baseline", default=None, help="git revision to time side by side")
    ap.add_argument("--repeats", type=int, default=3,
                    help="side-by-side fast search / what-if repeats (with --baseline)")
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
    stride = 1 if args.fraction is None else max(1, round(1 / args.fraction))
    label = "measured" if stride == 1 else (f"extrapolated from every {stride}th state "
                                            f"({-(-n_full // stride)} states)")
    out: dict[str, dict[str, float]] = {}
    for mod in kernels.values():  # warm-up (compile / cache load)
        search.K = mod
        batch_errors(P, a, sens[:4], "right")
    import cma  # noqa: F401  (once per process, 1-3.5 s: pycma imports scipy and matplotlib)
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
    if args.baseline:
        _side_by_side(a, params, _load_search(args.baseline,
                                              kernels[f"baseline {args.baseline}"]),
                      args.repeats, not args.no_whatif)
    if not args.no_whatif:
        from app.analysis.session import default_workers

        workers = default_workers()  # what `afogait whatif` uses
        for n_proc in (workers, 1) if workers > 1 else (1,):
            t = time.perf_counter()
            doc = run_whatif(a, params, afo_side="left", k_afo_values=DEFAULT_K_AFO_VALUES,
                             include_trajectory=False, workers=n_proc)
            n = sum(r["periodic"] for r in doc["results"])
            print(f"9-point what-if sweep ({n_proc} process{'es' if n_proc > 1 else ''}, each "
                  f"stiffness searched on its own): {time.perf_counter() - t:.1f} s; target "
                  f"<= 10 s; {n}/9 periodic, recommendation "
                  f"{doc['recommendation']['k_afo']} ({_load()})")
        # what the spread probe of each periodic point costs (docs/model.md 5.10): the sweep
        # with and without it, alternating, in one run
        from app.analysis import whatif as whatif_module

        probe = whatif_module.spread_probe
        spans: dict[str, list[float]] = {"with the spread probe": [],
                                         "without the spread probe": []}
        for rep in range(2):
            for label in list(spans)[:: 1 if rep % 2 == 0 else -1]:
                if label.startswith("without"):
                    whatif_module.spread_probe = lambda *args, **kwargs: None
                try:
                    t = time.perf_counter()
                    run_whatif(a, params, afo_side="left", k_afo_values=DEFAULT_K_AFO_VALUES,
                               include_trajectory=False, workers=workers)
                    spans[label].append(time.perf_counter() - t)
                finally:
                    whatif_module.spread_probe = probe
        print("9-point what-if, side by side: " + ", ".join(
            f"{label} {statistics.median(v):.1f} s" for label, v in spans.items())
            + f" (medians of 2, {workers} processes; {_load()})")
        # a patient's what-if: parameters fitted by the inverse mode, adapted minimally at
        # each stiffness (the service runs the points in parallel on its workers)
        from app.model.anthropometry import anthropometry_from_stature
        from app.model.parameters import LumpedParameters

        fitted = LumpedParameters(k_112=132.1, k_122=20.2, r_132=1.49, k_113=26.3, k_123=3.85,
                                  k_212=140.5, k_222=19.9, r_232=1.43, k_213=20.5, k_223=7.73)
        male = anthropometry_from_stature(1.78, 68.4, "male")
        t = time.perf_counter()
        doc = run_whatif(male, fitted, afo_side="left", k_afo_values=DEFAULT_K_AFO_VALUES,
                         include_trajectory=False, adaptation="minimal", workers=workers)
        n = sum(r["periodic"] for r in doc["results"])
        print(f"9-point patient what-if, minimal adaptation (1.78 m, fitted parameters, "
              f"{workers} processes): "
              f"{time.perf_counter() - t:.1f} s, {n}/9 periodic, recommendation "
              f"{doc['recommendation']['k_afo']} ({_load()})")
        # and calibrated to a session first (what the service runs for a session's what-if)
        from app.analysis.whatif import calibrate_to_session

        targets = {"swing_time_s": 0.553, "stance_time_s": 1.354, "double_stance_2_s": 0.34,
                   "shank_pitch_toe_off_deg": 46.5, "shank_pitch_rate_toe_off_deg_s": 232.0,
                   "shank_pitch_heel_strike_deg": -25.3, "shank_pitch_rate_heel_strike_deg_s":
                   45.8, "shank_pitch_contralateral_hs_deg": 26.9}
        t = time.perf_counter()
        cal = calibrate_to_session(male, fitted, k_afo_nm_per_deg=3.4, afo_side="left",
                                   targets=targets)
        t_cal = time.perf_counter() - t
        doc = run_whatif(male, fitted, afo_side="left", k_afo_values=DEFAULT_K_AFO_VALUES,
                         include_trajectory=False, calibration=cal, workers=workers)
        n = sum(r["periodic"] for r in doc["results"])
        print(f"calibration to a session: {t_cal:.1f} s (E {cal['global_error']:.2f}, "
              f"parameters changed by up to {cal['max_abs_change_pct']:.0f} %); the 9-point "
              f"what-if from it: {time.perf_counter() - t - t_cal:.1f} s, {n}/9 periodic "
              f"({_load()})")


if __name__ == "__main__":
    main()
