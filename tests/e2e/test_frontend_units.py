"""The dashboard's pure JavaScript modules (stick-figure geometry, phases, CSV, parsing), tested
with node's built-in test runner from tests/e2e/js."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

JS_TESTS = Path(__file__).resolve().parent / "js"


def test_frontend_units_pass_under_node():
    node = shutil.which("node")
    assert node, "node (>= 18) is needed for the dashboard's unit tests"
    files = sorted(str(p) for p in JS_TESTS.glob("*.test.mjs"))
    assert files, "no JavaScript tests found"
    done = subprocess.run([node, "--test", *files], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    assert "# fail 0" in done.stdout
