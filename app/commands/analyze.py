"""``afogait analyze``: the inverse mode on one IMU session file (seed Chapter 3).

Prints ``{cycles, summary, session}`` (:func:`app.analysis.session.analyze_session`) with
``--json``, else a short table; progress on stderr.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.commands.common import print_json, progress_bar
from app.errors import InputError

CONTENT_TYPES = {".csv": "text/csv", ".json": "application/json"}


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``analyze`` subcommand."""
    parser = subparsers.add_parser(
        "analyze",
        help="fit the model to every gait cycle of an IMU session (inverse mode)",
        description=(
            "For each AFO-side gait cycle of an IMU session, find the initial conditions and "
            "lumped muscle parameters (seed Eq. 3-15) that reproduce the measured swing time, "
            "stance time and shank pitch (Eq. 3-16..3-21), run the model forward, and "
            "summarise the feasible cycles."
        ),
    )
    parser.add_argument("session_file", metavar="SESSION_FILE", help="IMU session (.csv or .json)")
    parser.add_argument("--stature", type=float, required=True, help="stature in m")
    parser.add_argument("--mass", type=float, required=True, help="body mass in kg")
    parser.add_argument("--sex", choices=["male", "female"], required=True)
    parser.add_argument(
        "--k-afo", type=float, default=0.0, help="AFO stiffness in Nm/deg (0 = no AFO)"
    )
    parser.add_argument(
        "--afo-side", choices=["left", "right"], required=True, help="side of the AFO and IMU"
    )
    parser.add_argument("--workers", type=int, default=None, help="processes (default: CPUs)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the global search stage")
    parser.add_argument(
        "--trajectories", action="store_true", help="include each cycle's trajectory"
    )
    parser.add_argument("--options", metavar="FILE.json",
                        help="model options (app.model.parameters.ModelOptions fields), as "
                        "for simulate")
    parser.add_argument("--json", action="store_true", help="print one JSON document")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def _format_summary(result: dict) -> str:
    summary = result["summary"]
    lines = [
        f"cycles: {summary['n_cycles']}  feasible: {summary['n_feasible']}  "
        f"excluded: {summary['n_excluded']}",
    ]
    for metric, stats in summary["gait"].items():
        mean, sd = stats["mean"], stats["sd"]
        sd_text = f" +/- {sd:.3f}" if sd is not None else ""
        lines.append(f"  {metric:<24} {mean:9.3f}{sd_text}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Run the analysis; exit code 0 also when some cycles are infeasible (they are reported)."""
    from app.analysis.session import analyze_session, default_workers
    from app.commands.common import check_seed, read_json_file
    from app.model.parameters import ModelOptions

    check_seed(args.seed)
    path = Path(args.session_file)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", source=str(path)) from exc
    workers = args.workers if args.workers is not None else default_workers()
    subject = {"stature_m": args.stature, "mass_kg": args.mass, "sex": args.sex}
    model_options = (ModelOptions.from_dict(read_json_file(args.options, "options"))
                     if args.options else None)
    with progress_bar("analyze", enabled=not args.quiet) as report:
        result = analyze_session(
            raw,
            source_name=path.name,
            content_type=CONTENT_TYPES.get(path.suffix.lower()),
            subject=subject,
            k_afo_nm_per_deg=args.k_afo,
            afo_side=args.afo_side,
            workers=workers,
            seed=args.seed,
            progress=report,
            include_trajectories=args.trajectories,
            model_options=model_options,
        )
    if args.json:
        print_json(result)
    else:
        sys.stdout.write(_format_summary(result) + "\n")
    return 0
