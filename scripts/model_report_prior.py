"""The bracketed numbers of docs/model.md 5.1 and the [prior] rows of 5.2: ``model_report.py``
run under ``PRIOR_LUMPED_PARAMETERS`` (the defaults until 2026-12-24) as given, for every body
(neither the lumped parameters nor the model's constants scaled, as the defaults were then),
on today's code otherwise (the continuity map in leg lengths, the step between the footprints).

    .venv/bin/python scripts/model_report_prior.py [--out docs/figures/model_report_prior.json]

Until 2026-12-25 those numbers were model_report.py's runs of 2026-12-13..23, when the prior
was the default; this is the same script with the prior in place of the defaults.
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import sys
from pathlib import Path

from app.model.parameters import PRIOR_LUMPED_PARAMETERS, LumpedParameters, ModelOptions


def _prior_as_given(body: object, scaling: str = "similarity") -> LumpedParameters:
    """``default_lumped_parameters`` under the prior: the pilot's prior for every body."""
    return PRIOR_LUMPED_PARAMETERS


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs/figures/model_report_prior.json")
    ap.add_argument("--no-whatif", action="store_true")
    args = ap.parse_args()
    spec = importlib.util.spec_from_file_location(
        "model_report", Path(__file__).with_name("model_report.py"))
    assert spec is not None and spec.loader is not None
    report = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(report)
    report.DEFAULT_LUMPED_PARAMETERS = PRIOR_LUMPED_PARAMETERS
    report.default_lumped_parameters = _prior_as_given
    report.ModelOptions = functools.partial(ModelOptions, constants_scaling="none")
    sys.argv = [sys.argv[0], "--out", args.out] + (["--no-whatif"] if args.no_whatif else [])
    report.main()


if __name__ == "__main__":
    main()
