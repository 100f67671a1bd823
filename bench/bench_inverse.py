"""Inverse-mode benchmark: seconds per cycle (median, p95) and the wall time of a 40-cycle
session on 2 worker processes (issue 5 targets: <= 1 s median per cycle, <= 30 s per session).

    .venv/bin/python bench/bench_inverse.py [--cycles 40] [--workers 2]
        [--session S.csv --truth T.json]

Makes an ``afogait synth`` session (pilot-sized male, 3.4 Nm/deg AFO on the left; not timed)
unless one is given, then times ``analyze_session``'s path (``prepare_session`` +
``analyze_cycles``) on its CSV (the whole path: parse, filter,
events, anchor, every cycle) and ``analyze_cycles`` on the ideal per-cycle constraints of the
same cycles (scripts/make_inverse_figures.py: the inverse solver alone). Prints figures, asserts
nothing. The machine's load average is printed too: the 2 cores are shared.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from make_inverse_figures import ideal_constraints  # noqa: E402

from app.analysis.session import analyze_cycles, prepare_session  # noqa: E402

SUBJECT = {"stature_m": 1.78, "mass_kg": 68.4, "sex": "male"}
K_AFO = 3.4


def _report(label: str, result: dict, wall_s: float) -> None:
    times = np.array([c["solver"]["wall_time_s"] for c in result["cycles"]])
    evals = np.array([c["solver"]["n_evaluations"] for c in result["cycles"]])
    s = result["summary"]
    anchor = result.get("anchor") or {}
    feasible = [c["solver"]["n_evaluations"] for c in result["cycles"] if c["feasible"]]
    stages: dict[str, list[int]] = {}
    for c in result["cycles"]:
        for k, v in (c["solver"].get("evaluations_by_stage") or {}).items():
            stages.setdefault(k, []).append(v)
    by_stage = ", ".join(f"{k} {sum(v)}" for k, v in sorted(stages.items()))
    contra: dict[str, int] = {}
    for c in result["cycles"]:
        key = str(c["solver"].get("contralateral"))
        contra[key] = contra.get(key, 0) + 1
    seventh = ", ".join(f"{k} {v}" for k, v in sorted(contra.items()))
    print(
        f"{label}: {s['n_cycles']} cycles, {s['n_feasible']} feasible; per cycle "
        f"median {np.median(times):.2f} s, p95 {np.percentile(times, 95):.2f} s, "
        f"median {np.median(evals):.0f} model runs (p95 {np.percentile(evals, 95):.0f}; "
        f"feasible cycles median {np.median(feasible) if feasible else float('nan'):.0f}); "
        f"model runs by stage: {by_stage}; contralateral constraint: {seventh}; "
        f"anchors {anchor.get('n_anchors')}, "
        f"anchor solve {anchor.get('wall_time_s', float('nan')):.1f} s; "
        f"session wall time {wall_s:.1f} s",
        flush=True,
    )


def _explain(result: dict, truth: dict) -> None:
    """For every infeasible ideal-constraint cycle: the truth's own residuals (the truth is
    feasible by construction), its last double-stance duration, and how sensitive its stance
    time is (max over the 14 variables of the change per 1 % of each range, in ms): the
    evidence for why a local continuation did not reach it."""
    from app.model import kernel as K  # noqa: N812
    from app.model.anthropometry import Anthropometry
    from app.model.inverse import LUMPED_NAMES, MODEL_BOX, CycleTargets, ModelEvaluator

    anth = Anthropometry.from_dict(truth["anthropometry"])
    by_index = {c["index"]: c for c in truth["cycles"]}
    for c in result["cycles"]:
        if c["feasible"]:
            continue
        tr = by_index[c["index"]]
        st, lp = tr["initial_state"], tr["lumped_parameters"]
        x = np.array([st["theta_deg"][0], st["theta_deg"][2], st["thetadot_deg_s"][0],
                      st["thetadot_deg_s"][2], *(lp[n] for n in LUMPED_NAMES)])
        targets = CycleTargets.from_mapping(c["measured"])
        ev = ModelEvaluator(anth, targets, k_afo_nm_per_deg=truth["k_afo_nm_per_deg"],
                            afo_side=truth["afo_side"])
        span = MODEL_BOX.upper_array - MODEL_BOX.lower_array
        pts = np.vstack([x, x + np.diag(0.001 * span)])
        res, _, _ = ev.raw(pts)
        t = res[:, K.R_T:K.R_T + 5]
        stance = t[:, 4] - t[:, 1]
        sens = np.nanmax(np.abs(stance[1:] - stance[0])) * 10 * 1000  # ms per 1 % of a range
        own = ev(x[None, :])
        r = (own.features[0] - targets.measured()) if own.complete[0] else None
        print(f"  cycle {c['index']}: stance {targets.stance_time_s:.3f} s, last double "
              f"stance {t[0, 4] - t[0, 3]:.3f} s, stance change per 1 % of a range up to "
              f"{sens:.0f} ms; truth residuals {np.round(r, 3) if r is not None else None}; "
              f"{c['message']}", flush=True)


def _time_forward_pass(entry: dict) -> None:
    """Median time of one complete forward pass at a solved cycle (the solver's unit cost)."""
    from app.model.anthropometry import anthropometry_from_stature
    from app.model.inverse import VARIABLE_NAMES, CycleTargets, ModelEvaluator

    evaluator = ModelEvaluator(
        anthropometry_from_stature(SUBJECT["stature_m"], SUBJECT["mass_kg"], SUBJECT["sex"]),
        CycleTargets.from_mapping(entry["measured"]),
        k_afo_nm_per_deg=K_AFO,
        afo_side="left",
    )
    values = {**entry["initial_conditions"], **entry["lumped_parameters"]}
    x = np.array([[values[n] for n in VARIABLE_NAMES]])
    evaluator(x)
    runs = []
    for _ in range(20):
        t0 = time.perf_counter()
        evaluator(x)
        runs.append(time.perf_counter() - t0)
    print(f"one complete forward pass: median {1000 * np.median(runs):.1f} ms", flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=40)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--session", type=Path, default=None)
    parser.add_argument("--truth", type=Path, default=None)
    args = parser.parse_args()
    if args.session is None:
        from app.imu.forward import SynthConfig, synthesize_session
        from app.imu.synthetic import session_to_csv

        t0 = time.perf_counter()
        synth = synthesize_session(
            SynthConfig(**SUBJECT, k_afo_nm_per_deg=K_AFO, afo_side="left", cycles=args.cycles,
                        seed=5)
        )
        raw = session_to_csv(synth.session).encode()
        truth = synth.truth
        print(f"synth: {args.cycles} cycles in {time.perf_counter() - t0:.1f} s (not timed)")
    else:
        raw = args.session.read_bytes()
        truth = json.loads(args.truth.read_text()) if args.truth else None
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    t0 = time.perf_counter()
    # analyze_session's path (parse, filter, events, anchors, every cycle), in its two steps so
    # that the anchor figures are printed too
    prepared = prepare_session(raw, source_name="bench.csv", content_type="text/csv",
                               afo_side="left")
    result = analyze_cycles(
        prepared.cycles,
        subject=SUBJECT,
        k_afo_nm_per_deg=K_AFO,
        afo_side="left",
        workers=args.workers,
    )
    _report("IMU pipeline constraints", result, time.perf_counter() - t0)
    if truth is not None:
        ideal = ideal_constraints(truth)
        t0 = time.perf_counter()
        result = analyze_cycles(
            ideal, subject=SUBJECT, k_afo_nm_per_deg=K_AFO, afo_side="left",
            workers=args.workers,
        )
        _report("ideal constraints", result, time.perf_counter() - t0)
        _explain(result, truth)
    entry = next((c for c in result["cycles"] if c["feasible"]), None)
    if entry is not None:
        _time_forward_pass(entry)
    print(f"load average after: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
