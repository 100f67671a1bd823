"""Round trip of the patient what-if: does the what-if on an IMU session's fitted parameters
predict what the synthetic patient's own model does at other AFO stiffnesses?

    .venv/bin/python scripts/whatif_roundtrip.py [--cycles 20] [--workers 2] [--quick]

For each body and current stiffness k0: ``synthesize_session`` (the prior parameters, varied per
cycle: the patient's truth) -> CSV -> ``analyze_session`` -> the mean of the feasible cycles' lumped
parameters (``mean_lumped_parameters``, what the service uses) -> ``whatif_point`` at every
stiffness of the default grid and at k0, each point on its own as the worker runs it, three
ways:

* ``truth``: the synthesiser's own parameters, held fixed (what the patient's model does);
* ``fitted, fixed``: the fitted parameters held fixed (``adaptation="none"``);
* ``fitted, minimal``: the fitted parameters adapted minimally (``adaptation="minimal"``);
* ``calibrated``: as the service runs it: first the periodic gait at k0 nearest the fitted
  parameters that shows what the IMU measured (``calibrate_to_session`` on the session's
  ``session_targets``), then from its parameters and state a minimal adaptation per point.

Reported per session: periodic points of each; where the truth and the prediction are both
periodic, the prediction's error per gait output; the error of the predicted *change* from k0
(the what-if's question: what would change); the recommendation under each objective; the
largest parameter change; the what-if's point at k0 against the session's own means. Writes
``docs/figures/whatif_roundtrip.json`` and prints a summary.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.analysis.session import analyze_session, subject_anthropometry  # noqa: E402
from app.analysis.whatif import (  # noqa: E402
    DEFAULT_K_AFO_VALUES,
    OBJECTIVES,
    calibrate_to_session,
    calibrated_start,
    mean_lumped_parameters,
    recommend,
    session_targets,
    whatif_point,
)
from app.imu.forward import SynthConfig, synthesize_session  # noqa: E402
from app.imu.synthetic import session_to_csv  # noqa: E402
from app.model.parameters import PRIOR_LUMPED_PARAMETERS, LumpedParameters  # noqa: E402

SESSIONS = [
    ({"stature_m": 1.78, "mass_kg": 68.4, "sex": "male"}, 3.4),
    ({"stature_m": 1.78, "mass_kg": 68.4, "sex": "male"}, 6.9),
    ({"stature_m": 1.78, "mass_kg": 68.4, "sex": "male"}, 0.0),
    ({"stature_m": 1.62, "mass_kg": 56.0, "sex": "female"}, 3.4),
    ({"stature_m": 1.70, "mass_kg": 62.0, "sex": "female"}, 3.4),
    ({"stature_m": 1.70, "mass_kg": 62.0, "sex": "female"}, 6.9),
]
OUTPUTS = ("step_length_left_m", "step_length_right_m", "swing_time_left_s",
           "swing_time_right_s", "walking_speed_m_s", "si_step_length_pct")
VARIANTS = {"truth": "none", "fitted, fixed": "none", "fitted, minimal": "minimal",
            "calibrated": "minimal"}
PREDICTORS = ("fitted, fixed", "fitted, minimal", "calibrated")


def _point(doc: dict) -> dict:
    keep = {"k_afo": doc["k_afo"], "status": doc["status"], "periodic": doc["periodic"],
            "global_error": doc["global_error"], "gait": doc["gait"],
            "adaptation": doc.get("adaptation"), "seconds": doc["seconds"]}
    return keep


def session_round_trip(subject: dict, k0: float, *, cycles: int, workers: int,
                       values: list[float]) -> dict:
    a = subject_anthropometry(subject)
    synth = synthesize_session(SynthConfig(
        stature_m=subject["stature_m"], mass_kg=subject["mass_kg"], sex=subject["sex"],
        k_afo_nm_per_deg=k0, afo_side="left", cycles=cycles, seed=1))
    t = time.perf_counter()
    analysed = analyze_session(session_to_csv(synth.session).encode(), source_name="s.csv",
                               content_type="text/csv", subject=subject, k_afo_nm_per_deg=k0,
                               afo_side="left", workers=workers)
    analyse_s = time.perf_counter() - t
    fitted, n_fitted = mean_lumped_parameters(analysed["cycles"])
    measured = {o: (analysed["summary"]["gait"].get(o) or {}).get("mean") for o in OUTPUTS}
    truth_mean = {o: (synth.truth["summary"]["gait"].get(o) or {}).get("mean") for o in OUTPUTS}
    out: dict = {"subject": subject, "k0": k0, "n_cycles": len(analysed["cycles"]),
                 "n_feasible": n_fitted, "analyse_s": analyse_s, "fitted": fitted,
                 "session_mean": measured, "session_truth_mean": truth_mean, "variants": {}}
    if fitted is None:
        return out
    t = time.perf_counter()
    calibration = calibrate_to_session(a, LumpedParameters.from_dict(fitted),
                                       k_afo_nm_per_deg=k0, afo_side="left",
                                       targets=session_targets(analysed["cycles"]) or {})
    out["calibration"] = {**calibration, "seconds": time.perf_counter() - t}
    calibrated, calibrated_state = calibrated_start(calibration)
    params = {"truth": PRIOR_LUMPED_PARAMETERS,
              "fitted, fixed": LumpedParameters.from_dict(fitted),
              "fitted, minimal": LumpedParameters.from_dict(fitted),
              "calibrated": calibrated}
    seeds = {"calibrated": calibrated_state}
    for name, adaptation in VARIANTS.items():
        points = []
        for k in values:
            t = time.perf_counter()
            doc = whatif_point(a, params[name], k, afo_side="left", adaptation=adaptation,
                               seed_state=seeds.get(name))
            doc["seconds"] = time.perf_counter() - t
            points.append(_point(doc))
        out["variants"][name] = {
            "points": points,
            "n_periodic": sum(p["periodic"] for p in points),
            "recommendation": {o: recommend(points, o)["k_afo"] for o in OBJECTIVES},
        }
    out["errors"] = {name: compare(out["variants"]["truth"]["points"],
                                   out["variants"][name]["points"], k0)
                     for name in PREDICTORS}
    # the what-if's baseline: its point at k0 against the session's own (inverse) means
    out["baseline_minus_session"] = {}
    for name in PREDICTORS:
        at_k0 = next(p for p in out["variants"][name]["points"] if abs(p["k_afo"] - k0) < 1e-9)
        out["baseline_minus_session"][name] = {
            o: (at_k0["gait"][o] - measured[o]) if at_k0["periodic"]
            and measured[o] is not None else None for o in OUTPUTS}
    # the recommendations compared over the stiffnesses where both gaits are periodic (the
    # truth cannot recommend a stiffness at which its own model has no periodic gait)
    out["common_recommendation"] = {}
    truth = out["variants"]["truth"]["points"]
    for name in ("fitted, minimal", "calibrated"):
        pred = out["variants"][name]["points"]
        both = [(t, p) for t, p in zip(truth, pred, strict=True)
                if t["periodic"] and p["periodic"]]
        out["common_recommendation"][name] = {
            o: {"truth": recommend([t for t, _ in both], o)["k_afo"],
                "predicted": recommend([p for _, p in both], o)["k_afo"]}
            for o in ("si_step_length", "si_swing_time", "walking_speed")}
    return out


def compare(truth: list[dict], pred: list[dict], k0: float) -> dict:
    """Per output: median |pred - truth| over the stiffnesses where both are periodic, and
    the median |predicted change from k0 - true change from k0| where, in addition, both are
    periodic at k0."""
    both = [(t, p) for t, p in zip(truth, pred, strict=True) if t["periodic"] and p["periodic"]]
    base = {round(t["k_afo"], 6): (t, p) for t, p in both}
    at_k0 = base.get(round(k0, 6))
    res: dict = {"n_both_periodic": len(both), "k0_both_periodic": at_k0 is not None}
    for o in OUTPUTS:
        err = [abs(p["gait"][o] - t["gait"][o]) for t, p in both]
        res[f"{o}_abs_error"] = float(np.median(err)) if err else None
        if at_k0 is not None:
            t0, p0 = at_k0
            d = [abs((p["gait"][o] - p0["gait"][o]) - (t["gait"][o] - t0["gait"][o]))
                 for t, p in both if t is not t0]
            res[f"{o}_change_error"] = float(np.median(d)) if d else None
    return res


def cross_session(rows: list[dict], predictor: str) -> list[dict]:
    """Predict each other session of the same body (another AFO stiffness) from a session's
    patient what-if, two ways: the what-if's point at that stiffness ("absolute"), and this
    session's own means plus the what-if's change from k0 to that stiffness ("change"), each
    against that session's inverse-mode means (what the clinician would see next) and its
    synthetic truth. Pairs where the what-if is not periodic at both stiffnesses are skipped."""
    out = []
    for a in rows:
        if not a["variants"]:
            continue
        points = {round(p["k_afo"], 6): p for p in a["variants"][predictor]["points"]}
        base = points.get(round(a["k0"], 6))
        for b in rows:
            if b is a or b["subject"] != a["subject"] or not b["variants"]:
                continue
            target = points.get(round(b["k0"], 6))
            if base is None or target is None or not (base["periodic"] and target["periodic"]):
                continue
            pair: dict = {"subject": a["subject"], "from_k": a["k0"], "to_k": b["k0"]}
            for o in OUTPUTS:
                if a["session_mean"][o] is None or b["session_mean"][o] is None:
                    continue
                absolute = target["gait"][o]
                change = a["session_mean"][o] + target["gait"][o] - base["gait"][o]
                pair[o] = {"absolute_error": absolute - b["session_mean"][o],
                           "change_error": change - b["session_mean"][o],
                           "change_error_vs_truth": change - b["session_truth_mean"][o],
                           "no_change_error": a["session_mean"][o] - b["session_mean"][o]}
            out.append(pair)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycles", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="the first session, 3 stiffnesses")
    ap.add_argument("--out", default=str(ROOT / "docs" / "figures" / "whatif_roundtrip.json"))
    args = ap.parse_args()
    sessions = SESSIONS[:1] if args.quick else SESSIONS
    values = [0.0, 3.4, 6.9] if args.quick else list(DEFAULT_K_AFO_VALUES)
    rows = []
    for subject, k0 in sessions:
        # k0: the change is from there; the other sessions' stiffnesses: predicted against them
        r = session_round_trip(subject, k0, cycles=args.cycles, workers=args.workers,
                               values=sorted({*values, *(k for _, k in sessions)}))
        rows.append(r)
        label = f"{subject['stature_m']:.2f} m {subject['sex']} k0 {k0:g}"
        if not r["variants"]:
            print(f"{label}: no feasible cycle", flush=True)
            continue
        v = r["variants"]
        print(f"{label}: feasible {r['n_feasible']}/{r['n_cycles']}; periodic of "
              f"{len(v['truth']['points'])}: "
              + ", ".join(f"{n} {v[n]['n_periodic']}" for n in VARIANTS), flush=True)
        cal = r["calibration"]
        print(f"   calibration at k0: E {cal['global_error']}, max change "
              f"{cal['max_abs_change_pct']:.0f} %, residuals "
              f"{ {k: round(x, 3) for k, x in (cal['target_residuals'] or {}).items()} }",
              flush=True)
        for name in ("fitted, minimal", "calibrated"):
            changes = [p["adaptation"].get("max_abs_change_pct") for p in v[name]["points"]
                       if p["periodic"]]
            recs = {o: (c["truth"], c["predicted"])
                    for o, c in r["common_recommendation"][name].items()}
            base = {o: (round(x, 3) if x is not None else None)
                    for o, x in r["baseline_minus_session"][name].items()}
            print(f"   {name}: max change {max(changes, default=0.0):.0f} %; recommendations "
                  f"over the common periodic stiffnesses (truth, predicted): {recs}", flush=True)
            print(f"   {name} at k0 minus the session's means: {base}", flush=True)
    pairs = {name: cross_session(rows, name) for name in ("fitted, minimal", "calibrated")}
    print("predicting another session of the same body, median |error| against its inverse-mode "
          "means ('none': this session's own means, i.e. no change):")
    for name, ps in pairs.items():
        for o in OUTPUTS:
            med = {m: float(np.median([abs(p[o][m]) for p in ps if o in p])) if ps else None
                   for m in ("absolute_error", "change_error", "no_change_error")}
            print(f"   {name} ({len(ps)} pairs) {o}: "
                  + ", ".join(f"{m} {x:.3f}" for m, x in med.items() if x is not None),
                  flush=True)
    Path(args.out).write_text(json.dumps({"values": values, "sessions": rows,
                                          "cross_session": pairs}, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
