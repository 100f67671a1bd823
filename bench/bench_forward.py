"""Median wall time of one forward pass (one gait cycle) of the compiled kernel.

    .venv/bin/python bench/bench_forward.py [--repeats 50] [--baseline REV]

Prints the kernel-only time (no trajectory recording, what searches use), the kernel with
trajectory recording, and the time of the public ``run_forward`` (recording + resampled
trajectory + gait outputs). Numba compilation is excluded (warm-up call first; the cache makes
later runs start fast). ``--baseline REV`` (a git revision, e.g. 2d3b49a, the kernel before
its speed work) times that revision's kernel in the same process, interleaved with the
current one, so both see the same machine load; its results must be identical.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _baseline import load_kernel

from app.model import kernel as K  # noqa: N812
from app.model.anthropometry import pilot_subject
from app.model.cycle import DEFAULT_REDUCED_STATE, run_forward
from app.model.parameters import DEFAULT_LUMPED_PARAMETERS, ModelOptions
from app.model.params_vector import parameter_vector
from app.model.state import initial_state_front_leg_straight


def _empty() -> tuple:
    return (np.empty(0), np.empty((0, 6)), np.empty((0, 6)), np.empty((0, 2)),
            np.empty(0, np.int64), np.empty((0, 2)))


def _recording(nmax: int) -> tuple:
    return (np.zeros(nmax), np.zeros((nmax, 6)), np.zeros((nmax, 6)), np.zeros((nmax, 2)),
            np.zeros(nmax, np.int64), np.zeros((nmax, 2)))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--baseline", default=None, help="git revision to time side by side")
    args = ap.parse_args()
    a = pilot_subject()
    opts = ModelOptions()
    init = initial_state_front_leg_straight(a, **DEFAULT_REDUCED_STATE)
    P = parameter_vector(a, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=0.0, afo_side="none",
                         options=opts)
    th = np.radians(init.theta_deg)
    thd = np.radians(init.thetadot_deg_s)
    nmax = int(4 * opts.max_phase_time_s / opts.dt_s) + 400
    kernels = {"current": K}
    if args.baseline:
        kernels[f"baseline {args.baseline}"], _ = load_kernel(args.baseline)
    res = {name: np.zeros(K.NRES) for name in kernels}
    compile_s = {}
    for name, mod in kernels.items():
        t = time.perf_counter()
        mod.run_cycle(P, th, thd, 1, *_empty(), res[name])
        mod.run_cycle(P, th, thd, 1, *_recording(nmax), res[name])
        compile_s[name] = time.perf_counter() - t
    wall = {name: [] for name in kernels}
    cpu = {name: [] for name in kernels}
    rec = {name: [] for name in kernels}
    bufs = _recording(nmax)
    for _ in range(args.repeats):
        for name, mod in kernels.items():  # interleaved: the same load for both
            t = time.perf_counter()
            c = time.thread_time()
            mod.run_cycle(P, th, thd, 1, *_empty(), res[name])
            cpu[name].append(time.thread_time() - c)
            wall[name].append(time.perf_counter() - t)
            t = time.perf_counter()
            mod.run_cycle(P, th, thd, 1, *bufs, res[name])
            rec[name].append(time.perf_counter() - t)
    api = []
    for _ in range(max(5, args.repeats // 5)):
        t = time.perf_counter()
        r = run_forward(a, DEFAULT_LUMPED_PARAMETERS, init, k_afo_nm_per_deg=0.0,
                        afo_side="none", options=opts)
        api.append(time.perf_counter() - t)
    load = os.getloadavg()
    print(f"load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} on {os.cpu_count()} cores")
    print(f"cycle: status {r.status}, simulated {r.events_s[-1] or float('nan'):.3f} s, "
          f"dt {opts.dt_s * 1e3:g} ms")
    med = {name: statistics.median(v) * 1e3 for name, v in wall.items()}
    for name in kernels:
        print(f"[{name}] first call (compile or cache load): {compile_s[name]:.2f} s")
        print(f"[{name}] forward pass, kernel only: median {med[name]:.2f} ms wall "
              f"(min {min(wall[name]) * 1e3:.2f}), {statistics.median(cpu[name]) * 1e3:.2f} ms "
              f"CPU (target <= 5 ms)")
        print(f"[{name}] forward pass, kernel with trajectory recording: median "
              f"{statistics.median(rec[name]) * 1e3:.2f} ms")
    print(f"[current] forward pass, run_forward (trajectory + outputs): median "
          f"{statistics.median(api) * 1e3:.2f} ms")
    if args.baseline:
        base = f"baseline {args.baseline}"
        same = np.array_equal(res["current"], res[base], equal_nan=True)
        cm = {name: statistics.median(v) for name, v in cpu.items()}
        print(f"speed-up (kernel only, medians): {med[base] / med['current']:.1f}x wall, "
              f"{cm[base] / cm['current']:.1f}x CPU; results identical: {same}")


if __name__ == "__main__":
    main()
