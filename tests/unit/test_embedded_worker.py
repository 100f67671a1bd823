"""`afogait serve`'s embedded worker is restarted when it exits, with a growing pause, and
given up on (with a log line saying why analyses wait) when it keeps exiting. Real child
processes throughout."""

from __future__ import annotations

import logging
import os
import signal
import sys
import time

import pytest

from app.commands.embedded_worker import EmbeddedWorker

EXITS_AT_ONCE = [sys.executable, "-c", "import sys; sys.exit(3)"]
RUNS_ON = [sys.executable, "-c", "import time; time.sleep(60)"]


def wait_for(predicate, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.02)


def test_a_worker_that_keeps_exiting_is_restarted_then_given_up_on(
    caplog: pytest.LogCaptureFixture,
) -> None:
    caplog.set_level(logging.INFO, logger="afogait.serve")
    worker = EmbeddedWorker(EXITS_AT_ONCE, backoff_s=(0.01, 0.02), max_restarts=3,
                            window_s=60.0, poll_s=0.01)
    worker.start()
    wait_for(lambda: worker.gave_up)
    worker.stop(signal.SIGTERM)
    assert worker.restarts == 3
    assert worker.pid is None
    messages = [r.getMessage() for r in caplog.records]
    assert sum("started Celery worker pid" in m for m in messages) == 4
    restarting = [m for m in messages if "restarting it in" in m]
    assert [m.split("restarting it in ")[1].split(" s")[0] for m in restarting] == [
        "0.01", "0.02", "0.02"]  # the pause grows, then its last value repeats
    assert all("exited with code 3" in m for m in restarting)
    assert "not restarting it: analyses stay queued until a worker runs" in messages[-1]
    assert "exited with code 3 again after 3 restarts within 60 s" in messages[-1]
    assert [m.split("(restart ")[1].split(" of")[0] for m in restarting] == ["1", "2", "3"]


def test_a_killed_worker_is_replaced_by_a_new_process() -> None:
    worker = EmbeddedWorker(RUNS_ON, backoff_s=(0.01,), poll_s=0.01)
    worker.start()
    try:
        first = worker.pid
        assert first is not None
        os.kill(first, signal.SIGKILL)
        wait_for(lambda: worker.pid not in (None, first))
        assert worker.restarts == 1
        assert not worker.gave_up
    finally:
        worker.stop(signal.SIGTERM)
    assert worker.pid is None


def test_stop_terminates_the_worker_and_does_not_restart_it() -> None:
    worker = EmbeddedWorker(RUNS_ON, backoff_s=(0.01,), poll_s=0.01)
    worker.start()
    process = worker.process
    assert process is not None
    worker.stop(signal.SIGTERM)
    assert process.returncode == -signal.SIGTERM
    time.sleep(0.1)
    assert worker.pid is None and worker.restarts == 0


def test_exits_older_than_the_window_do_not_count_towards_giving_up() -> None:
    # window 0: every exit is the only one in its window, so the worker is never given up on
    worker = EmbeddedWorker(EXITS_AT_ONCE, backoff_s=(0.01,), max_restarts=1, window_s=0.0,
                            poll_s=0.01)
    worker.start()
    try:
        wait_for(lambda: worker.restarts >= 4)
        assert not worker.gave_up
    finally:
        worker.stop(signal.SIGTERM)


def test_a_backoff_without_pauses_is_refused() -> None:
    with pytest.raises(ValueError, match="backoff_s must hold at least one pause"):
        EmbeddedWorker(RUNS_ON, backoff_s=())
