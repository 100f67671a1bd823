"""``afogait simulate``: one forward pass of the PPCLMP model (issue 2 contract)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from app.commands.common import read_json_file
from app.errors import InputError


def add_subject_arguments(p: argparse.ArgumentParser) -> None:
    """--stature --mass --sex --params --afo-side --start-side (shared with ``whatif``)."""
    p.add_argument("--stature", type=float, required=True, help="stature (m)")
    p.add_argument("--mass", type=float, required=True, help="body mass (kg)")
    p.add_argument("--sex", required=True, help="male or female")
    p.add_argument("--afo-side", default=None, choices=("left", "right", "none"),
                   help="side wearing the AFO (default: left if --k-afo > 0, else none)")
    p.add_argument("--start-side", default="right", choices=("left", "right"),
                   help="leg whose toe-off starts the cycle (default right, as seed Ch. 2)")
    p.add_argument("--params", metavar="FILE.json",
                   help="lumped parameters by Table 3-1 name; missing keys keep the body's "
                   "defaults")
    p.add_argument("--lumped-scaling", default="similarity", choices=("similarity", "none"),
                   help="how the default lumped parameters follow the body: scaled from the "
                   "pilot's by dynamic similarity (default), or the pilot's for every body "
                   "(the model's own constants follow ModelOptions.constants_scaling, also "
                   "'similarity' by default: pass --options with {\"constants_scaling\": "
                   "\"none\"} too for the pilot's model unscaled)")
    p.add_argument("--options", metavar="FILE.json",
                   help="model options (app.model.parameters.ModelOptions fields)")
    p.add_argument("--anthropometry", metavar="FILE.json",
                   help="measured link lengths and masses (the simulate 'anthropometry' "
                   "object, seed Table 3-4 form) instead of the Table 2-1 ratios of "
                   "--stature/--mass/--sex")


def load_subject(args: argparse.Namespace):
    """(Anthropometry, LumpedParameters, ModelOptions) from the parsed arguments."""
    from app.model.anthropometry import anthropometry_from_stature
    from app.model.parameters import ModelOptions, lumped_parameters_for

    if args.anthropometry:
        from app.model.anthropometry import Anthropometry

        doc = read_json_file(args.anthropometry, "anthropometry")
        if not isinstance(doc, dict):
            raise InputError("must be a JSON object of link lengths and masses",
                             field="anthropometry", source=args.anthropometry)
        anthro = Anthropometry.from_dict(doc)
    else:
        anthro = anthropometry_from_stature(args.stature, args.mass, args.sex)
    params = lumped_parameters_for(
        anthro, read_json_file(args.params, "params") if args.params else None,
        scaling=args.lumped_scaling,
    )
    options = ModelOptions.from_dict(read_json_file(args.options, "options")) if args.options \
        else ModelOptions()
    return anthro, params, options


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="one gait cycle of the PPCLMP forward model",
        description="Simulate one gait cycle (seed Chapter 2) and print its outputs.",
    )
    add_subject_arguments(p)
    p.add_argument("--k-afo", type=float, default=0.0, help="AFO stiffness (Nm/deg)")
    p.add_argument("--initial", metavar="FILE.json",
                   help="{theta_deg: [6], thetadot_deg_s: [6]}; default: periodic search")
    p.add_argument("--output-dt", type=float, default=0.005, help="trajectory step (s)")
    p.add_argument("--json", action="store_true", help="print the JSON document")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.commands.common import print_json
    from app.model.cycle import simulate

    anthro, params, options = load_subject(args)
    afo_side = args.afo_side or ("left" if args.k_afo > 0 else "none")
    initial = read_json_file(args.initial, "initial") if args.initial else None
    result = simulate(anthro, params, k_afo_nm_per_deg=args.k_afo, afo_side=afo_side,
                      start_side=args.start_side, initial_state=initial,
                      output_dt_s=args.output_dt, options=options)
    doc = result.to_dict()
    if args.json:
        print_json(doc)
    else:
        g = doc["gait"]
        print(f"status: {doc['status']}" + (f" ({doc['phase']}: {doc['reason']})"
                                            if doc["status"] != "complete" else ""))
        print(f"global error E: {doc['global_error']}")
        if doc["periodic"] is not None:  # the search ran (no --initial)
            print(f"periodic: {'yes' if doc['periodic'] else 'no'}")
        for k, v in g.items():
            if not isinstance(v, (dict, list)):
                print(f"{k}: {v}")
    if result.status != "complete":
        print(f"afogait simulate: gait incomplete in {result.phase}: {result.reason}",
              file=sys.stderr)
    return 0
