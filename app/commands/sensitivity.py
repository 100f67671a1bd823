"""``afogait sensitivity``: the seed's sensitivity analysis (Section 2.2.7, Table 2-6) for a
body: every state of the Table 2-5 sensitivity grid, the complete gaits counted, the
statistics of their error vectors and gait outputs, and the percent contribution of each
initial-state input to each."""

from __future__ import annotations

import argparse
from typing import Any

from app.commands.simulate import add_subject_arguments, load_subject


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "sensitivity",
        help="the seed's sensitivity analysis (Table 2-5 grid, Table 2-6 form)",
        description="Run every state of the seed's Table 2-5 sensitivity grid (6,480 initial "
        "states) and print Table 2-6: complete gaits, statistics of the error vectors and gait "
        "outputs, percent contributions of each input (sequential sums of squares).",
    )
    add_subject_arguments(p)
    p.add_argument("--k-afo", type=float, default=0.0, help="AFO stiffness (Nm/deg)")
    p.add_argument("--json", action="store_true", help="print the JSON document")
    p.set_defaults(func=run)


def _fmt(stats: list[float] | None, digits: int = 2) -> str:
    if stats is None:
        return "-"
    mean, sd, lo, hi = stats
    return f"{mean:.{digits}f} ± {sd:.{digits}f} ({lo:.{digits}f}-{hi:.{digits}f})"


def run(args: argparse.Namespace) -> int:
    from app.commands.common import print_json
    from app.errors import InputError
    from app.model.sensitivity import run_sensitivity_grid, sensitivity_table

    anthro, params, options = load_subject(args)
    if args.k_afo < 0:
        raise InputError(f"{args.k_afo:g} must be >= 0", field="k_afo")
    afo_side = args.afo_side or ("left" if args.k_afo > 0 else "none")
    grid_run = run_sensitivity_grid(anthro, params, k_afo_nm_per_deg=args.k_afo,
                                    afo_side=afo_side, options=options,
                                    start_side=args.start_side)
    table = sensitivity_table(grid_run)
    doc = {"anthropometry": anthro.to_dict(), "lumped_parameters": params.to_dict(),
           "k_afo": args.k_afo, "afo_side": afo_side, **table}
    if args.json:
        print_json(doc)
        return 0
    print(f"complete gaits: {table['complete']} of {table['states']} "
          f"({table['complete_pct']:.1f} %; geometrically feasible "
          f"{table['geometrically_feasible']}; plausible {table['complete_and_plausible']}); "
          "the seed, 50th-percentile male: 918 (14.2 %)")
    print(f"smallest global error E: {table['min_E']}")
    for key, label in (("initial_step_length_m", "step length at t0, S_L (m)"),
                       ("step_length_m", "step length at heel strike (m)"),
                       ("swing_time_s", "swing time (s)"), ("stance_time_s", "stance time (s)")):
        print(f"{label}: {_fmt(table.get(key))}")
    contributions = table.get("contribution_pct", {})
    if contributions:
        inputs = table["inputs"]
        print("contribution (%)".ljust(28) + "".join(n.rjust(13) for n in inputs))
        for output in ("initial_step_length", "step_length", "swing_time", "stance_time"):
            row = contributions[output]
            print(output.ljust(28) + "".join(f"{row[n]:13.1f}" for n in inputs))
    if table["failures"]:
        print("not complete: " + "; ".join(f"{k}: {v}" for k, v in table["failures"].items()))
    return 0
