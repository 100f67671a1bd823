"""Time to parse, filter and segment a 10-minute 100 Hz IMU session (target: <= 1 s in total).

Run: .venv/bin/python bench/bench_imu.py [--minutes 10] [--rate 100] [--repeat 3]
The session comes from the closed-form walk of app.imu.synthetic (CSV with BNO055-style
Euler orientation; the accelerometer-only filter path is timed as well).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from app.imu.io import load_session
from app.imu.orientation import estimate_pitch
from app.imu.pipeline import extract_cycles
from app.imu.synthetic import analytic_walk, imu_from_kinematics, prepend_standing, session_to_csv


def best_of(repeat: int, fn):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    n_cycles = int(args.minutes * 60 / 1.05)
    walk = analytic_walk(n_cycles, rng=np.random.default_rng(1), turn_cycles=(100, 101, 300))
    kin = prepend_standing(walk.kinematics, standing_s=5.0)
    session = imu_from_kinematics(kin, sample_rate_hz=args.rate, rng=np.random.default_rng(2))
    raw = session_to_csv(session).encode()
    t0 = time.perf_counter()
    estimate_pitch(session)  # numba compile or cache load, excluded below
    warm = time.perf_counter() - t0
    print(f"session: {session.duration_s / 60:.1f} min at {args.rate:g} Hz, "
          f"{session.n_samples} samples, CSV {len(raw) / 1e6:.1f} MB")
    print(f"first filter call (numba compile/cache load): {warm:.3f} s")
    for label, orientation in (("euler orientation", True), ("accelerometer only", False)):
        data = raw if orientation else session_to_csv(
            imu_from_kinematics(kin, sample_rate_hz=args.rate, orientation=None,
                                rng=np.random.default_rng(2))).encode()
        t_parse, s = best_of(args.repeat, lambda d=data: load_session(d, source_name="b.csv"))
        t_filter, _ = best_of(args.repeat, lambda s=s: estimate_pitch(s))
        t_total, ex = best_of(args.repeat, lambda s=s: extract_cycles(s, afo_side="left"))
        t_segment = t_total - t_filter
        print(f"[{label}] parse {t_parse:.3f} s  filter {t_filter:.3f} s  "
              f"segment {t_segment:.3f} s  total {t_parse + t_total:.3f} s  "
              f"({len(ex.cycles)} cycles, {len(ex.rejected)} rejected stretches)")


if __name__ == "__main__":
    main()
