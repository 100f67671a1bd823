"""How much of the inverse round trip's pipeline error is the IMU's toe-off timing?

Re-analyses the sessions of a ``scripts/make_inverse_figures.py --dump DIR`` run through the
whole IMU pipeline (``analyze_session``), with the event detector's toe-off times replaced by
the synthetic truth's, everything else (heel strikes, the other leg's heel strike, the pitch
estimate and the readings at every event) measured as usual:

- ``--mode cycle``: each detected toe-off moved to the nearest true one (within 0.1 s);
- ``--mode shift``: every toe-off of a session moved by that session's median offset (a
  constant per-session bias corrected, the cycle-to-cycle scatter kept);
- ``--mode none``: the detector's own toe-offs (the control; reproduces the dump's run).

A diagnostic, not a method: a real session has no truth to take the times from. The detector
is replaced by wrapping ``app.imu.pipeline.detect_strides`` in this process (the session
pool's workers are forked from it). Prints one line per session and the targets met
(docs/inverse.md, "Is the seed spread an uncertainty?").
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

import make_inverse_figures as figures  # noqa: E402

import app.imu.pipeline as pipeline  # noqa: E402
from app.analysis.session import analyze_session  # noqa: E402

MATCH_S = 0.1


def oracle_detector(detect: object, true_to_s: list[np.ndarray], mode: str) -> object:
    """``detect_strides`` with its toe-off times taken from ``true_to_s[0]`` per ``mode``."""

    def wrapped(*args: object, **kwargs: object) -> object:
        strides = detect(*args, **kwargs)  # type: ignore[operator]
        if mode == "none":
            return strides
        detected = np.asarray(strides.to_t_s, dtype=float)
        truth = true_to_s[0]
        moved = detected.copy()
        for i, t in enumerate(detected):
            if np.isfinite(t):
                j = int(np.argmin(np.abs(truth - t)))
                if abs(truth[j] - t) < MATCH_S:
                    moved[i] = truth[j]
        if mode == "shift":
            ok = np.isfinite(detected) & (moved != detected)
            moved = detected + (float(np.median((moved - detected)[ok])) if ok.any() else 0.0)
        return replace(strides, to_t_s=moved)

    return wrapped


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dump", type=Path, help="a make_inverse_figures.py --dump directory")
    parser.add_argument("--mode", choices=("cycle", "shift", "none"), default="cycle")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0, help="the inverse solver's seed")
    args = parser.parse_args()
    true_to_s: list[np.ndarray] = [np.zeros(0)]
    pipeline.detect_strides = oracle_detector(pipeline.detect_strides, true_to_s, args.mode)
    met = dict.fromkeys(figures.SESSION_METRICS, 0)
    n_feasible = 0
    sessions = [(s, k) for s in figures.SUBJECTS for k in figures.STIFFNESSES_NM_PER_DEG]
    for subject, k_afo in sessions:
        tag = figures._tag(subject, k_afo)  # the dump's file names
        csv = args.dump / f"{tag}.csv"
        if not csv.exists():  # a condition the synthesiser could not walk
            continue
        truth = json.loads((args.dump / f"{tag}.json").read_text())["truth"]
        true_to_s[0] = np.array(sorted({c["t_toe_off_s"] for c in truth["cycles"]}
                                       | {c["t_next_toe_off_s"] for c in truth["cycles"]}))
        result = analyze_session(csv.read_bytes(), source_name=csv.name,
                                 content_type="text/csv", subject=subject,
                                 k_afo_nm_per_deg=k_afo, afo_side="left",
                                 workers=args.workers, seed=args.seed)
        row = figures.compare(result, truth)
        n_feasible += row["n_feasible"]
        for m, ok in row["within_target"].items():
            met[m] += int(ok)
        errors = {m: round(e, 3) for m, e in row["session_error"].items() if e is not None}
        print(f"{tag}: {row['n_feasible']}/{row['n_cycles']} feasible, errors {errors}",
              flush=True)
    print(f"mode {args.mode}: sessions meeting each target {met}, feasible {n_feasible}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
