"""``afogait whatif``: predicted gait for each AFO stiffness and a recommendation (issue 3)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from app.errors import InputError


def _values(text: str) -> list[float]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    out = []
    for t in items:
        try:
            out.append(float(t))
        except ValueError:
            raise InputError(f"{t!r} is not a number", field="k_afo_values") from None
    return out


def _from_analysis(path: str) -> tuple[Any, dict[str, float] | None]:
    """(fitted LumpedParameters, the session's IMU targets) of an analyze document."""
    from app.analysis.whatif import mean_lumped_parameters, session_targets
    from app.commands.common import read_json_file
    from app.model.parameters import LumpedParameters

    doc = read_json_file(path, "from_analysis")
    cycles = doc.get("cycles") if isinstance(doc, dict) else None
    if not isinstance(cycles, list):
        raise InputError("must be an 'afogait analyze --json' document (a 'cycles' list)",
                         field="from_analysis", source=path)
    entries = [c for c in cycles if isinstance(c, dict)]
    mean, _ = mean_lumped_parameters(entries)
    if mean is None:
        raise InputError("has no feasible cycle with lumped parameters", field="from_analysis",
                         source=path)
    return LumpedParameters.from_dict(mean), session_targets(entries)


def register(subparsers: Any) -> None:
    from app.analysis.whatif import ADAPTATIONS, DEFAULT_K_AFO_VALUES, OBJECTIVES
    from app.commands.simulate import add_subject_arguments

    p = subparsers.add_parser(
        "whatif",
        help="AFO-stiffness what-if: periodic gait per stiffness and a recommendation",
        description="Predict the periodic gait for each AFO stiffness (seed Fig. 5-1) and "
        "recommend one under the chosen objective.",
    )
    add_subject_arguments(p)
    p.add_argument("--k-afo-values", default=",".join(f"{v:g}" for v in DEFAULT_K_AFO_VALUES),
                   help="comma-separated stiffnesses in Nm/deg (default 0..8.2 in 9 points)")
    p.add_argument("--objective", default="si_step_length",
                   help="one of " + ", ".join(OBJECTIVES))
    p.add_argument("--weights", metavar="JSON",
                   help='blend weights, e.g. \'{"si_step_length": 1, "walking_speed": 2}\'')
    p.add_argument("--adaptation", choices=ADAPTATIONS, default="none",
                   help="none: the lumped parameters as given (seed Fig. 5-1); minimal: at "
                   "each stiffness the periodic gait whose parameters change least (needed for "
                   "parameters fitted by 'afogait analyze', docs/model.md 5.7)")
    p.add_argument("--from-analysis", metavar="ANALYSIS.json",
                   help="an 'afogait analyze --json' document: the mean of its feasible "
                   "cycles' lumped parameters replaces --params")
    p.add_argument("--current-k-afo", type=float, metavar="NM_PER_DEG",
                   help="with --from-analysis: the session's AFO stiffness; the what-if is "
                   "then calibrated to the session (the periodic gait there that shows what "
                   "its IMU measured) and adapts minimally from it (docs/model.md 5.7)")
    p.add_argument("--workers", type=int, default=None,
                   help="processes searching the stiffnesses (default: CPUs; the result is the "
                   "same for any number)")
    p.add_argument("--no-trajectory", action="store_true",
                   help="leave the trajectories out of the JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--json", action="store_true", help="print the JSON document")
    p.set_defaults(func=run)


def _outputs(point: dict) -> str:
    """``E=0.57 SI step=0.5 % (0.4-9.0) SI swing=0.6 % (0.4-10.9) speed=0.71 m/s (0.68-0.71)``:
    in brackets the spread over the periodic states around the gait (their middle 90 %,
    ``search.periodic_spread``) where there is one; "-" for what a cycle that did not complete
    lacks."""
    def shown(value: object, digits: int) -> str:
        number = (isinstance(value, int | float) and not isinstance(value, bool)
                  and math.isfinite(value))
        return f"{value:.{digits}f}" if number else "-"

    g = point.get("gait") or {}
    spread = (point.get("search") or {}).get("periodic_spread") or {}

    def output(key: str, digits: int) -> str:
        band = spread.get(key) if point.get("periodic", True) else None
        within = f" ({shown(band[0], digits)}-{shown(band[1], digits)})" if band else ""
        return shown(g.get(key), digits) + (" m/s" if key == "walking_speed_m_s" else " %") \
            + within

    return (f"E={shown(point.get('global_error'), 2)} "
            f"SI step={output('si_step_length_pct', 1)} "
            f"SI swing={output('si_swing_time_pct', 1)} "
            f"speed={output('walking_speed_m_s', 2)}")


def run(args: argparse.Namespace) -> int:
    from app.analysis.session import default_workers
    from app.analysis.whatif import calibration_used, run_whatif
    from app.commands.common import print_json, progress_bar
    from app.commands.simulate import load_subject

    anthro, params, options = load_subject(args)
    weights = None
    if args.weights:
        try:
            weights = json.loads(args.weights)
        except json.JSONDecodeError as exc:
            raise InputError(f"not valid JSON ({exc.msg})", field="weights") from None
        if not isinstance(weights, dict):
            raise InputError("must be a JSON object", field="weights")
    afo_side = args.afo_side or "left"
    adaptation, calibration_targets = args.adaptation, None
    if args.current_k_afo is not None and not args.from_analysis:
        raise InputError("needs --from-analysis (the session to calibrate to)",
                         field="current_k_afo")
    if args.from_analysis:
        params, targets = _from_analysis(args.from_analysis)
        if args.current_k_afo is not None:
            calibration_targets, adaptation = targets, "minimal"
    with progress_bar("what-if", enabled=not args.no_progress and sys.stderr.isatty()) as cb:
        calibration = None
        if calibration_targets is not None:
            from app.analysis.whatif import calibrate_to_session

            calibration = calibrate_to_session(
                anthro, params, k_afo_nm_per_deg=args.current_k_afo, afo_side=afo_side,
                targets=calibration_targets, start_side=args.start_side, options=options)
        doc = run_whatif(anthro, params, afo_side=afo_side, k_afo_values=_values(args.k_afo_values),
                         objective=args.objective, weights=weights, start_side=args.start_side,
                         options=options, include_trajectory=not args.no_trajectory,
                         adaptation=adaptation, calibration=calibration, progress=cb,
                         workers=args.workers if args.workers is not None else default_workers())
    if args.json:
        print_json(doc)
    else:
        for r in doc["results"]:
            adapted = r.get("adaptation") or {}
            note = (f" parameters changed by up to {adapted['max_abs_change_pct']:.0f} %"
                    if adapted.get("mode") == "minimal" else "")
            verdict = ("periodic" if r.get("periodic") else
                       "not periodic (smallest E found)" if r["status"] == "complete"
                       else r["status"])
            print(f"k_afo {r['k_afo']:g} Nm/deg: {verdict}, {_outputs(r)}{note}")
        cal = doc.get("calibration")
        if cal and calibration_used(cal):
            print(f"calibrated to the session at {cal['k_afo']:g} Nm/deg: "
                  f"E={cal['global_error']:.2f}"
                  f", lumped parameters changed by up to {cal['max_abs_change_pct']:.0f} % from "
                  "the session's mean")
        elif cal:
            error = cal.get("global_error")
            print(f"calibration to the session at {cal['k_afo']:g} Nm/deg found no periodic "
                  f"gait ({'E=' + format(error, '.2f') if error is not None else 'no cycle'}"
                  "), not used: the points start from the fitted parameters")
        for o in doc.get("alternative_gaits", []):
            print(f"another periodic gait at {o['k_afo']:g} Nm/deg (searched from "
                  f"{o['seeded_from_k_afo']:g} Nm/deg's gait): {_outputs(o)}")
        check = doc.get("cross_check") or {}
        if check and not check.get("checked"):
            print(f"other periodic gaits: {check.get('reason')}")
        rec = doc["recommendation"]
        print(f"recommendation: {rec['k_afo']} ({rec['objective']}): {rec['reason']}")
        verdict = {True: "decisive", False: "not decisive", None: "not known"}
        print("by objective: " + "; ".join(
            f"{name} {s['k_afo'] if s['k_afo'] is not None else '-'} ({verdict[s['decisive']]})"
            for name, s in (doc.get("by_objective") or {}).items()))
    return 0
