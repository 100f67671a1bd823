"""The ``afogait`` command line.

Each subcommand lives in a module of :mod:`app.commands` exposing ``register(subparsers)``;
the module sets ``func`` on its parser, called with the parsed namespace and returning an exit
code.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from app import __version__
from app.errors import InputError

COMMAND_MODULES = [
    "app.commands.simulate",
    "app.commands.whatif",
    "app.commands.sensitivity",
    "app.commands.synth",
    "app.commands.analyze",
    "app.commands.service",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="afogait",
        description="PPCLMP gait model and clinical service for ankle-foot-orthosis wearers.",
    )
    parser.add_argument("--version", action="version", version=f"afogait {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:  # a subcommand not yet written in this checkout
            if exc.name != name:
                raise
            continue
        module.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"afogait {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
