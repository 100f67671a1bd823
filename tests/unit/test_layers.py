"""The architecture's layering: the science (``app.model``, ``app.imu``) and the analyses the
CLI and the worker share (``app.analysis``) import nothing of the web, database or worker
layers, so the numerical code runs (and is tested) without any of them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FORBIDDEN = ("fastapi", "starlette", "sqlalchemy", "alembic", "pydantic", "celery", "kombu",
             "redis", "app.api", "app.db", "app.schemas", "app.security", "app.fhir",
             "app.commands", "app.storage", "app.main", "app.cli", "app.settings", "worker")


@pytest.mark.parametrize("package", ["app.model", "app.imu", "app.analysis"])
def test_a_science_package_imports_nothing_of_the_service(package: str) -> None:
    """Every module of ``package`` imported in a fresh interpreter: none of the web, database
    or worker libraries (nor afogait's own layers of them) is loaded."""
    script = f"""
import importlib, json, pkgutil, sys
pkg = importlib.import_module({package!r})
names = [m.name for m in pkgutil.walk_packages(pkg.__path__, {package!r} + ".")]
for name in names:
    importlib.import_module(name)
print(json.dumps({{"modules": names, "loaded": sorted(sys.modules)}}))
"""
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                         text=True, check=True, timeout=120)
    found = json.loads(out.stdout.strip().splitlines()[-1])
    assert found["modules"], package
    leaked = [m for m in found["loaded"]
              if any(m == f or m.startswith(f + ".") for f in FORBIDDEN)]
    assert leaked == [], f"{package} pulls in {leaked[:10]}"
