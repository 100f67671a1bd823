"""The README's service quickstart runs verbatim against ``afogait serve`` with no
configuration (SQLite, filesystem broker, embedded Celery worker, migrations at start)."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import socket
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def quickstart_script() -> str:
    text = (ROOT / "README.md").read_text()
    match = re.search(r"<!-- quickstart -->\n```sh\n(.*?)```", text, re.DOTALL)
    assert match, "README.md has no <!-- quickstart --> sh block"
    return match.group(1)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_readme_quickstart_runs_verbatim(tmp_path: Path) -> None:
    # a fresh "checkout": the venv and the example files, nothing else, no AFOGAIT_* settings
    (tmp_path / ".venv").symlink_to(ROOT / ".venv")
    (tmp_path / "docs").symlink_to(ROOT / "docs")
    env = {k: v for k, v in os.environ.items() if not k.startswith("AFOGAIT_")}
    env["AFOGAIT_PORT"] = str(free_port())
    script = tmp_path / "quickstart.sh"
    script.write_text(quickstart_script())
    out_path, err_path = tmp_path / "stdout.log", tmp_path / "stderr.log"
    with out_path.open("wb") as out_file, err_path.open("wb") as err_file:
        proc = subprocess.Popen(
            ["bash", "-e", "-o", "pipefail", str(script)],
            cwd=tmp_path,
            env=env,
            stdout=out_file,
            stderr=err_file,
            start_new_session=True,
        )
        try:
            returncode: int | None = proc.wait(timeout=1100)
        except subprocess.TimeoutExpired:
            returncode = None
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)  # the server (its worker exits with it)
            proc.wait()
    out, err = out_path.read_text(), err_path.read_text(errors="replace")
    assert returncode == 0, f"exit {returncode}\nstdout:\n{out[-3000:]}\nstderr:\n{err[-5000:]}"
    lines = out.strip().splitlines()
    assert '{"status":"succeeded","progress":100' in out, out
    # the example session's cycles are fitted: the results, trends and FHIR carry numbers
    (counts,) = [json.loads(line) for line in lines if line.startswith('{"n_cycles":')]
    assert counts["n_feasible"] > 0, counts
    (trend,) = [json.loads(line) for line in lines if line.startswith('{"date":')]
    assert trend["walking_speed_m_s"] is not None, trend
    (bundle,) = [json.loads(line) for line in lines if line.startswith('{"resourceType":"Bundle"')]
    assert bundle["type"] == "searchset" and bundle["total"] > 0, bundle
    assert any(line.startswith('{"total":1,"patient":"') for line in lines), out
    assert (tmp_path / "var" / "afogait.sqlite3").is_file()
    stored = [p for p in (tmp_path / "var" / "sessions").rglob("*") if p.is_file()]
    assert len(stored) == 1
