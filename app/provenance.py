"""Which build of the science produced a result, and on what kind of machine.

The model changes from week to week (docs/model.md), so a result is labelled with the science
code that computed it, not with the package version alone: :func:`model_version` is
``ppclmp-<package version>+<fingerprint>``, the fingerprint a SHA-256 over the Python source of
``app/model``, ``app/imu`` and ``app/analysis`` (the same bytes in a checkout and in an
installed wheel, and it changes with any edit there, committed or not; not covered: the rest
of ``app``, data files and the worker's orchestration). It is taken when this module is first
imported, with the science modules, so a file replaced under a running process does not
relabel what that process computes.

:func:`compute_environment` adds what else decides the last digits: the numerical libraries'
versions, the architecture and the CPU. The floating point below the model is CPU-specific
(glibc's libm and OpenBLAS select per-CPU code, numba compiles for the host CPU), so the same
inputs give the same numbers on one machine but can differ in the last digits on another, and
a chaotic gait or the inverse search can amplify that (docs/model.md, "Integrators"). Pure
Python: imports nothing from the web, database or worker layers.
"""

from __future__ import annotations

import hashlib
import platform
import sys
from functools import cache
from importlib import metadata
from pathlib import Path
from typing import Any

from app import __version__

SCIENCE_PACKAGES: tuple[str, ...] = ("model", "imu", "analysis")
"""The folders of ``app`` whose source is the science (what a result depends on)."""

FINGERPRINT_HEX = 12


def science_fingerprint(root: Path | None = None) -> str:
    """SHA-256 (first 12 hex digits) over every ``*.py`` file of the science packages under
    ``root`` (default: this installation's ``app``), each as its relative path and bytes, in
    sorted order."""
    base = Path(__file__).resolve().parent if root is None else Path(root)
    digest = hashlib.sha256()
    for package in SCIENCE_PACKAGES:
        for path in sorted((base / package).rglob("*.py")):
            if not path.is_file():  # e.g. an editor's dangling lock symlink
                continue
            digest.update(path.relative_to(base).as_posix().encode())
            digest.update(b"\0")
            digest.update(path.read_bytes())
            digest.update(b"\0")
    return digest.hexdigest()[:FINGERPRINT_HEX]


_MODEL_VERSION = f"ppclmp-{__version__}+{science_fingerprint()}"


def model_version() -> str:
    """``ppclmp-<package version>+<science fingerprint>``, e.g. ``ppclmp-0.1.0+3f2a...``, as
    of this module's import."""
    return _MODEL_VERSION


def _package_version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def _kernel_target() -> tuple[str | None, str | None, str | None]:
    """(CPU numba compiles the kernels for, its feature override, the host CPU): the first is
    ``NUMBA_CPU_NAME`` when set (e.g. ``generic``), else the host's; ``None`` if unavailable
    (provenance must never fail an analysis)."""
    try:
        import llvmlite.binding as llvm
        from numba.core import config

        host = str(llvm.get_host_cpu_name())
        # numba.core.config makes its settings at import (globals().update), so numba's own
        # annotations do not declare them
        cpu_name = config.CPU_NAME  # type: ignore[attr-defined]
        cpu_features = config.CPU_FEATURES  # type: ignore[attr-defined]
        return str(cpu_name or host), (cpu_features or None), host
    except Exception:
        return None, None, None


@cache
def compute_environment() -> dict[str, Any]:
    """What computed a result: the model version, Python, numpy / scipy / numba, the
    machine's architecture, the CPU the kernels were compiled for (and any feature override),
    and the host CPU."""
    return {
        "model_version": model_version(),
        "python": ".".join(str(x) for x in sys.version_info[:3]),
        "numpy": _package_version("numpy"),
        "scipy": _package_version("scipy"),
        "numba": _package_version("numba"),
        "machine": platform.machine(),
        **dict(zip(("kernel_cpu", "kernel_cpu_features", "host_cpu"), _kernel_target(),
                   strict=True)),
    }


def combined(environments: list[dict[str, Any]]) -> dict[str, Any]:
    """Provenance of a result made of parts (a session's cycles): the distinct model versions
    and the distinct environments, in order of first appearance."""
    versions: list[str] = []
    distinct: list[dict[str, Any]] = []
    for env in environments:
        version = env.get("model_version")
        if isinstance(version, str) and version not in versions:
            versions.append(version)
        if env not in distinct:
            distinct.append(env)
    return {"model_versions": versions, "environments": distinct}
