"""`afogait serve`'s embedded Celery worker, killed while the service runs, is started again
and the jobs queued after its death are run: the one-command service does not leave work
queued for ever behind an API that still answers."""

from __future__ import annotations

import os
import re
import signal
import socket
import time
from pathlib import Path

import pytest

from tests.e2e.service import Client, running_service

STARTED = re.compile(r"started Celery worker pid (\d+)")


def worker_pids(log: Path) -> list[int]:
    return [int(m) for m in STARTED.findall(log.read_text())]


def wait_for(predicate, timeout_s: float, what: str, log: Path) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} within {timeout_s} s; serve.log:\n"
                                 + log.read_text()[-3000:])
        time.sleep(0.2)


@pytest.mark.timeout(600)
def test_a_killed_embedded_worker_is_restarted_and_runs_the_queued_job(tmp_path: Path) -> None:
    log = tmp_path / "serve.log"
    with running_service(tmp_path, worker_concurrency=1) as base:
        wait_for(lambda: len(worker_pids(log)) == 1, 60, "no worker started", log)
        first = worker_pids(log)[0]
        os.kill(first, signal.SIGKILL)
        wait_for(lambda: len(worker_pids(log)) == 2, 60, "the killed worker was not restarted",
                 log)
        text = log.read_text()
        assert f"the embedded Celery worker (pid {first}) was killed by SIGKILL; restarting it" \
            in text
        assert worker_pids(log)[1] != first
        client = Client(base)
        client.login()
        job = client.request("POST", "/api/v1/simulate", {
            "stature_m": 1.78, "mass_kg": 68.4, "sex": "male"})
        deadline = time.monotonic() + 300
        while (doc := client.request("GET", f"/api/v1/simulations/{job['id']}"))["status"] \
                not in {"succeeded", "failed"}:
            assert time.monotonic() < deadline, f"simulation still {doc['status']}"
            time.sleep(0.5)
        assert doc["status"] == "succeeded", doc.get("error")
        assert doc["result"]["status"] == "complete"


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is not alive
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.timeout(300)
def test_stopping_serve_stops_its_worker_without_restarting_it(tmp_path: Path) -> None:
    """A SIGTERM to serve's whole process group (Ctrl-C, systemd, this harness) while a client
    holds a connection open: uvicorn waits for the connection, the worker is not stopped
    behind the supervisor's back and taken for a crash, and it is gone once serve is."""
    log = tmp_path / "serve.log"
    with running_service(tmp_path, worker_concurrency=1) as base:
        wait_for(lambda: len(worker_pids(log)) == 1, 60, "no worker started", log)
        host, port = base.removeprefix("http://").split(":")
        held = socket.create_connection((host, int(port)))
        held.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")  # never finished
    held.close()
    pid = worker_pids(log)[0]
    wait_for(lambda: not alive(pid), 60, f"worker {pid} still running after serve stopped", log)
    text = log.read_text()
    assert "restarting it" not in text
    assert len(worker_pids(log)) == 1


@pytest.mark.timeout(300)
def test_a_killed_serve_takes_its_worker_with_it(tmp_path: Path) -> None:
    """SIGKILL leaves serve no chance to stop its worker: the kernel does (exit with parent)."""
    log = tmp_path / "serve.log"
    with running_service(tmp_path, worker_concurrency=1):
        wait_for(lambda: len(worker_pids(log)) == 1, 60, "no worker started", log)
        pid = worker_pids(log)[0]
        serve = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
        os.kill(serve, signal.SIGKILL)
        wait_for(lambda: not alive(pid), 60, f"worker {pid} outlived its serve {serve}", log)


def test_a_worker_whose_parent_has_gone_does_not_start() -> None:
    """The parent may die while the worker's interpreter starts, before the kernel is asked to
    signal its death; the worker then exits at once instead of running unsupervised."""
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "app.cli", "worker", "--exit-with-parent=1"],
        capture_output=True, text=True, timeout=120, cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 0, done.stderr
    assert "afogait worker: process 1, which started it, has exited; not starting" in done.stderr


@pytest.mark.timeout(600)
def test_a_restarted_worker_stopped_with_serve_gets_one_sigterm_and_finishes_its_task(
    tmp_path: Path,
) -> None:
    """The restarted worker was forked by serve's supervising thread, whose end the kernel
    signals to it (exit with parent): serve stopping must send it one SIGTERM, not that one
    and its own, and wait while the worker's warm shutdown finishes the task in hand."""
    log = tmp_path / "serve.log"
    with running_service(tmp_path, worker_concurrency=1) as base:
        wait_for(lambda: len(worker_pids(log)) == 1, 60, "no worker started", log)
        os.kill(worker_pids(log)[0], signal.SIGKILL)
        wait_for(lambda: len(worker_pids(log)) == 2, 60, "the killed worker was not restarted",
                 log)
        pid = worker_pids(log)[1]
        wait_for(lambda: "ready." in log.read_text().split(f"worker pid {pid}")[1], 120,
                 "the restarted worker is not ready", log)
        serve = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
        client = Client(base)
        client.login()
        job = client.request("POST", "/api/v1/simulate", {
            "stature_m": 1.78, "mass_kg": 68.4, "sex": "male"})
        wait_for(lambda: client.request("GET", f"/api/v1/simulations/{job['id']}")["status"]
                 == "running", 120, "the simulation did not start", log)
        os.kill(serve, signal.SIGTERM)  # as systemd stops it (the harness signals its group)
        wait_for(lambda: not alive(serve), 180, f"serve {serve} still running", log)
        assert not alive(pid), "serve exited before its worker"
    after_restart = log.read_text().split(f"started Celery worker pid {pid}")[1]
    assert after_restart.count("worker: Warm shutdown (MainProcess)") == 1, after_restart[-3000:]
    finished = re.findall(r"Task afogait\.simulate\[[0-9a-f-]+\] succeeded in ([0-9.]+)s",
                          after_restart)
    assert len(finished) == 1, after_restart[-3000:]
    assert after_restart.index("Warm shutdown") < after_restart.index("succeeded in")
