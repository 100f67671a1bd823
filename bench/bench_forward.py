"""Median wall time of one forward pass (one gait cycle) of the compiled kernel.

    .venv/bin/python bench/bench_forward.py [--repeats 50]

Prints the kernel-only time (no trajectory recording, what searches use) and the time of the
public ``run_forward`` (recording + resampled trajectory + gait outputs). Numba compilation is
excluded (warm-up call first; the cache makes later runs start fast).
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

from app.model import kernel as K  # noqa: N812
from app.model.anthropometry import pilot_subject
from app.model.cycle import DEFAULT_REDUCED_STATE, run_forward
from app.model.parameters import DEFAULT_LUMPED_PARAMETERS, ModelOptions
from app.model.params_vector import parameter_vector
from app.model.state import initial_state_front_leg_straight


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=50)
    args = ap.parse_args()
    a = pilot_subject()
    opts = ModelOptions()
    init = initial_state_front_leg_straight(a, **DEFAULT_REDUCED_STATE)
    P = parameter_vector(a, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=0.0, afo_side="none",
                         options=opts)
    th = np.radians(init.theta_deg)
    thd = np.radians(init.thetadot_deg_s)
    empty = (np.empty(0), np.empty((0, 6)), np.empty((0, 6)), np.empty((0, 2)),
             np.empty(0, np.int64), np.empty((0, 2)))
    res = np.zeros(K.NRES)
    t = time.perf_counter()
    K.run_cycle(P, th, thd, 1, *empty, res)
    compile_s = time.perf_counter() - t
    kernel = []
    cpu = []
    for _ in range(args.repeats):
        t = time.perf_counter()
        c = time.process_time()
        K.run_cycle(P, th, thd, 1, *empty, res)
        cpu.append(time.process_time() - c)
        kernel.append(time.perf_counter() - t)
    api = []
    for _ in range(max(5, args.repeats // 5)):
        t = time.perf_counter()
        r = run_forward(a, DEFAULT_LUMPED_PARAMETERS, init, k_afo_nm_per_deg=0.0,
                        afo_side="none", options=opts)
        api.append(time.perf_counter() - t)
    print(f"first call (compile or cache load): {compile_s:.2f} s")
    print(f"cycle: status {r.status}, simulated {r.events_s[-1] or float('nan'):.3f} s, "
          f"dt {opts.dt_s * 1e3:g} ms")
    print(f"forward pass, kernel only: median {statistics.median(kernel) * 1e3:.2f} ms wall, "
          f"{statistics.median(cpu) * 1e3:.2f} ms CPU (target <= 5 ms; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    print(f"forward pass, run_forward (trajectory + outputs): median "
          f"{statistics.median(api) * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
