"""Calibrate the default lumped parameters so that the pilot walks periodically at the seed's
three Table 2-7 conditions (no AFO, 3.4 and 6.9 N m/deg on the left).

Outer loop: CMA-ES over the five per-side lumped parameters (the same on both sides: a default
is a population value, not one side's fit). Inner loop: for each condition the fast periodic
search (`app.model.search.fast_search`), seeded with that condition's best state so far. The
objective is the worst condition's global error E (Eq. 2-22) plus a penalty when its gait leaves
the plausible band (step length 0.20-0.45 of stature, swing 0.25-0.55 s). It calibrates the
model's mechanics to the seed's finding that all three conditions have a periodic gait; it
does not fit any gait output.

    .venv/bin/python scripts/calibrate_lumped_defaults.py [--evaluations 120] [-o FILE.json]
        [--also 1.62,56,female 1.763,86.4,male ...]

``--max-double-stance-s T`` adds a timing term: each condition's double stances longer than T
cost 50 per second over it (the seed's subjects' double stances last about 0.13 s, Table 3-5;
the defaults' 0.44 s). ``--cold`` also runs the default cold fast search for every condition and
keeps the better of it and the warm search (a new branch of gaits is not reached from the
previous best states alone).

``--also`` adds bodies built from the Table 2-1-style ratios: each candidate is then also run at
the three conditions for each of them, and the objective becomes the pilot's worst condition
plus ``--also-weight`` times the mean over the other bodies' conditions (each E capped at
``CAP_E``), so that a default calibrated on the pilot does not stop other bodies walking.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from app.model.anthropometry import anthropometry_from_stature, pilot_subject
from app.model.cycle import run_forward
from app.model.parameters import LumpedParameters, ModelOptions
from app.model.search import PLAUSIBLE_STEP_OVER_STATURE, PLAUSIBLE_SWING_S, fast_search

CONDITIONS_NM_PER_DEG = (0.0, 3.4, 6.9)
CAP_E = 20.0
"""Other bodies' global errors are capped here in the objective (a lost gait counts as 20)."""
NAMES = ("k_i12", "k_i22", "r_i32", "k_i13", "k_i23")
LOWER = np.array([20.0, 1.0, 0.1, 1.0, 1.0])
UPPER = np.array([200.0, 40.0, 3.0, 40.0, 40.0])
"""The inverse mode's box (app.model.inverse.MODEL_BOX: Table 3-2, k_i12 widened to 200): a
default must be a parameter set the inverse mode can return."""


def params_from(x: np.ndarray) -> LumpedParameters:
    return LumpedParameters.same_on_both_sides(*x)


def plausibility_penalty(gait: dict, stature_m: float,
                         max_double_stance_s: float | None = None) -> float:
    """:func:`app.model.search.plausibility_penalty` of a simulate document's gait, plus 50 per
    second of each double stance over ``max_double_stance_s`` (when given)."""
    (s_lo, s_hi), (w_lo, w_hi) = PLAUSIBLE_STEP_OVER_STATURE, PLAUSIBLE_SWING_S
    pen = 0.0
    if max_double_stance_s is not None:
        for key in ("double_stance_1_s", "double_stance_2_s"):
            pen += max(0.0, gait[key] - max_double_stance_s) * 50.0
    for side in ("left", "right"):
        step = gait[f"step_length_{side}_m"] / stature_m
        swing = gait[f"swing_time_{side}_s"]
        pen += max(0.0, s_lo - step, step - s_hi) * 100.0
        pen += max(0.0, w_lo - swing, swing - w_hi) * 100.0
    return pen


def main(argv: list[str] | None = None) -> int:
    import cma

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--evaluations", type=int, default=120)
    ap.add_argument("--inner-evaluations", type=int, default=600)
    ap.add_argument("--x0", type=float, nargs=5, default=[140.0, 20.0, 1.5, 20.0, 8.0],
                    metavar=NAMES, help="start of the outer search (default: the defaults)")
    ap.add_argument("--upper", type=float, nargs=5, default=UPPER.tolist(), metavar=NAMES,
                    help="upper bounds (default: the inverse mode's box)")
    ap.add_argument("--also", nargs="*", default=[], metavar="STATURE,MASS,SEX",
                    help="further bodies (ratios) scored beside the pilot")
    ap.add_argument("--also-weight", type=float, default=1.0)
    ap.add_argument("--max-double-stance-s", type=float, default=None,
                    help="penalise double stances longer than this (s)")
    ap.add_argument("--cold", action="store_true",
                    help="also a cold fast search per condition; the better one counts")
    ap.add_argument("-o", "--output", type=Path, default=Path("docs/figures/calibration.json"))
    args = ap.parse_args(argv)
    a = pilot_subject()
    bodies = {"pilot": a}
    for spec in args.also:
        st, m, sex = spec.split(",")
        bodies[spec] = anthropometry_from_stature(float(st), float(m), sex)
    options = ModelOptions()
    # warm starts: each (body, condition)'s best state under the current defaults and at x0
    # (the default fast search); the inner searches continue from the best so far
    upper = np.array(args.upper)
    x0 = np.clip(np.array(args.x0), LOWER, upper)
    items = [(name, k) for name in bodies for k in CONDITIONS_NM_PER_DEG]

    def key(name: str, k: float) -> str:
        return str(k) if name == "pilot" else f"{name}/{k}"

    best_states: dict[str, list[np.ndarray]] = {}
    for name, k in items:
        best_states[key(name, k)] = [
            fast_search(bodies[name], p, k_afo_nm_per_deg=k, afo_side="left" if k else "none",
                        options=options, n_starts=2, max_evaluations=2400).reduced
            for p in (LumpedParameters(), params_from(x0))]
    history = []

    def evaluate(x: np.ndarray) -> tuple[float, dict]:
        params = params_from(x)
        out = {}
        worst = 0.0
        others = []
        for name, k in items:
            body = bodies[name]
            seeds = np.array(best_states[key(name, k)][-3:])
            r = fast_search(body, params, k_afo_nm_per_deg=k, afo_side="left" if k else "none",
                            options=options, n_starts=2, warm=True,
                            max_evaluations=args.inner_evaluations, seeds=seeds)
            if args.cold:
                cold = fast_search(body, params, k_afo_nm_per_deg=k,
                                   afo_side="left" if k else "none", options=options,
                                   max_evaluations=2 * args.inner_evaluations)
                if cold.global_error < r.global_error:
                    r = cold
            sim = None
            if np.isfinite(r.global_error):
                sim = run_forward(body, params, r.initial_state, k_afo_nm_per_deg=k,
                                  afo_side="left" if k else "none", options=options)
            if sim is None or not sim.complete:
                if name == "pilot":
                    return 1e3, {}
                others.append(CAP_E)
                continue
            gait = sim.gait
            pen = plausibility_penalty(gait, body.stature_m, args.max_double_stance_s)
            out[key(name, k)] = {"E": r.global_error, "penalty": pen,
                                 "reduced": [round(float(v), 3) for v in r.reduced],
                                 "gait": {n: round(float(v), 4) for n, v in gait.items()
                                          if isinstance(v, float)}}
            if name == "pilot":
                worst = max(worst, r.global_error + pen)
            else:
                others.append(min(CAP_E, r.global_error + pen))
        return worst + (args.also_weight * float(np.mean(others)) if others else 0.0), out

    def write(best: tuple) -> dict:
        """The best set so far, rewritten at every improvement (a stopped run leaves it)."""
        fitted = dict(zip(NAMES, best[1].round(3).tolist(), strict=True))
        result = {"objective": best[0], "parameters": fitted, "conditions": best[2],
                  "start_objective": f0, "start_conditions": d0, "start": x0.tolist(),
                  "upper_bounds": upper.tolist(), "bodies": list(bodies),
                  "evaluations": len(history), "wall_time_s": round(time.time() - t0, 1)}
        args.output.write_text(json.dumps(result, indent=2) + "\n")
        return result

    def remember(d: dict) -> None:
        for k_ in d:
            best_states[k_].append(np.array(d[k_]["reduced"]))

    scale = upper - LOWER
    es = cma.CMAEvolutionStrategy(((x0 - LOWER) / scale).tolist(), 0.15, {
        "bounds": [0.0, 1.0], "seed": 7, "popsize": 8, "maxfevals": args.evaluations,
        "verbose": -9})
    t0 = time.time()
    f0, d0 = evaluate(x0)
    best = (f0, x0, d0)
    history.append({"x": x0.tolist(), "objective": f0})
    print(f"start: objective {f0:.2f} " + " ".join(
        f"E({k})={d0[k]['E']:.2f}" for k in d0), file=sys.stderr, flush=True)
    while not es.stop():
        Z = es.ask()
        fs = []
        for z in Z:
            x = LOWER + np.asarray(z) * scale
            f, d = evaluate(x)
            fs.append(f)
            history.append({"x": x.round(3).tolist(), "objective": f})
            if f < best[0]:
                best = (f, x, d)
                remember(d)
                write(best)
                print(f"{time.time() - t0:6.0f} s objective {f:.2f} x {np.round(x, 2)} " + " ".join(
                    f"E({k})={d[k]['E']:.2f}+{d[k]['penalty']:.1f}" for k in d),
                    file=sys.stderr, flush=True)
        es.tell(Z, fs)
    result = write(best)
    print(json.dumps({k: result[k] for k in ("objective", "parameters")}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
