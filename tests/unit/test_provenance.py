"""A result names the science build that computed it and the machine it ran on
(app.provenance): the fingerprint follows the science source, nothing else."""

from __future__ import annotations

import re
import shutil
import uuid
from pathlib import Path

import numpy as np

from app import __version__
from app.analysis.session import summarize_cycles
from app.provenance import (
    SCIENCE_PACKAGES,
    _kernel_target,
    combined,
    compute_environment,
    model_version,
    science_fingerprint,
)

APP = Path(__file__).resolve().parents[2] / "app"


def test_the_model_version_is_the_package_version_plus_the_science_fingerprint() -> None:
    assert re.fullmatch(rf"ppclmp-{re.escape(__version__)}\+[0-9a-f]{{12}}", model_version())
    assert model_version().endswith(science_fingerprint())
    assert len(model_version()) <= 50  # the analyses.model_version column


def test_the_fingerprint_changes_with_the_science_source_and_only_with_it(tmp_path) -> None:
    for package in SCIENCE_PACKAGES:
        shutil.copytree(APP / package, tmp_path / package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.nb[ic]"))
    (tmp_path / "api").mkdir()
    (tmp_path / "api" / "routes.py").write_text("x = 1\n")
    base = science_fingerprint(tmp_path)
    assert base == science_fingerprint()  # a copy of this tree: the same bytes, the same print
    (tmp_path / "api" / "routes.py").write_text("x = 2\n")  # not science
    assert science_fingerprint(tmp_path) == base
    kernel = tmp_path / "model" / "kernel.py"
    kernel.write_text(kernel.read_text() + "\n# a comment is a change too\n")
    assert science_fingerprint(tmp_path) != base


def test_the_environment_names_the_libraries_and_the_kernels_cpu() -> None:
    env = compute_environment()
    assert env["model_version"] == model_version()
    assert env["numpy"] == np.__version__
    assert env["scipy"] and env["numba"] and env["machine"]
    assert isinstance(env["kernel_cpu"], str) and env["kernel_cpu"]
    assert env["host_cpu"] and "kernel_cpu_features" in env


def test_the_kernel_target_is_numbas_setting_when_it_overrides_the_host(monkeypatch) -> None:
    from numba.core import config

    monkeypatch.setattr(config, "CPU_NAME", "generic")
    monkeypatch.setattr(config, "CPU_FEATURES", "")
    name, features, host = _kernel_target()
    assert name == "generic" and features is None and host and host != "generic"


def test_a_summary_lists_each_build_and_machine_that_computed_its_cycles() -> None:
    a = {"model_version": "ppclmp-0.1.0+aaaaaaaaaaaa", "kernel_cpu": "skylake"}
    b = {"model_version": "ppclmp-0.1.0+bbbbbbbbbbbb", "kernel_cpu": "skylake"}
    c = {**a, "kernel_cpu": "znver3"}
    assert combined([a, a, b, c]) == {
        "model_versions": [a["model_version"], b["model_version"]],
        "environments": [a, b, c],
    }
    cycle = {"index": 0, "feasible": False, "gait": None}
    assert "provenance" not in summarize_cycles([cycle])  # e.g. a synthetic session's truth
    summary = summarize_cycles([{**cycle, "provenance": a}, {**cycle, "index": 1,
                                                               "provenance": a}])
    assert summary["provenance"] == {"model_versions": [a["model_version"]], "environments": [a]}


def test_mixed_builds_label_the_analysis_as_such() -> None:
    from worker.tasks import _computed_by

    aid = uuid.uuid4()
    one = {"provenance": {"model_versions": ["ppclmp-0.1.0+aaaaaaaaaaaa"]}}
    two = {"provenance": {"model_versions": ["ppclmp-0.1.0+aaaaaaaaaaaa",
                                             "ppclmp-0.1.0+bbbbbbbbbbbb"]}}
    assert _computed_by(one, aid) == "ppclmp-0.1.0+aaaaaaaaaaaa"
    assert _computed_by(two, aid) == "mixed (2 builds)"
    assert _computed_by({}, aid) == model_version()  # no cycle computed: this worker's build
