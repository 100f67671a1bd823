"""`afogait serve`'s embedded worker is restarted when it exits, with a growing pause, and
given up on (with a log line saying why analyses wait) when it keeps exiting. Real child
processes throughout."""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
import time
from pathlib import Path

import pytest

from app.commands.embedded_worker import EmbeddedWorker

EXITS_AT_ONCE = [sys.executable, "-c", "import sys; sys.exit(3)"]
RUNS_ON = [sys.executable, "-c", "import time; time.sleep(60)"]

# A stand-in for `afogait worker --exit-with-parent`: asks the kernel for SIGTERM when its
# parent dies (PR_SET_PDEATHSIG, as app.commands.service._terminate_with_parent does), writes
# one line per SIGTERM it receives, and on the first one finishes the task it has in hand
# (0.3 s) and exits 0, as a Celery warm shutdown does.
WARM_WORKER = r"""
import ctypes, os, signal, sys, time
out = sys.argv[1]
received = []
def on_term(signum, frame):
    received.append(time.monotonic())
    with open(os.path.join(out, "sigterms"), "a") as f:
        f.write(f"{os.getpid()} SIGTERM\n")
signal.signal(signal.SIGTERM, on_term)
ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)
open(os.path.join(out, f"ready-{os.getpid()}"), "w").close()
while not received:
    time.sleep(0.01)
time.sleep(0.3)  # the task in flight completes
with open(os.path.join(out, "done"), "a") as f:
    f.write(f"{os.getpid()} task done\n")
sys.exit(0)
"""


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


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_stopping_a_restarted_worker_sends_it_one_sigterm(tmp_path: Path) -> None:
    """The restarted worker was forked by the watching thread, and the kernel's parent-death
    signal follows that thread: stop must not let the thread end (a kernel SIGTERM) and then
    signal the worker itself (a second one)."""
    worker = EmbeddedWorker([sys.executable, "-c", WARM_WORKER, str(tmp_path)],
                            backoff_s=(0.01,), poll_s=0.01)
    worker.start()
    try:
        first = worker.pid
        assert first is not None
        wait_for(lambda: (tmp_path / f"ready-{first}").exists())
        os.kill(first, signal.SIGKILL)
        wait_for(lambda: worker.pid not in (None, first))
        second = worker.process
        assert second is not None and worker.restarts == 1
        wait_for(lambda: (tmp_path / f"ready-{second.pid}").exists())  # asked for PDEATHSIG
    finally:
        worker.stop(signal.SIGTERM)
    time.sleep(0.3)  # a signal sent as the thread ended would be recorded by now
    assert (tmp_path / "sigterms").read_text() == f"{second.pid} SIGTERM\n"
    assert (tmp_path / "done").read_text() == f"{second.pid} task done\n"
    assert second.returncode == 0


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_stop_between_a_restart_and_the_watch_loop_still_sends_one_sigterm(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """stop() arrives after the watching thread has started the new worker but before the
    thread looks at the stop again (here: while it logs 'started Celery worker', held until
    the worker has handled stop's SIGTERM). The thread must still wait for that worker before
    it ends, or the kernel's parent-death SIGTERM follows stop's own."""
    in_gap = threading.Event()

    class HoldTheRestartLogLine(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            if (
                threading.current_thread().name == "embedded-worker"
                and record.getMessage().startswith("started Celery worker")
            ):
                in_gap.set()
                assert worker._stopping.wait(20)
                wait_for(lambda: (tmp_path / "sigterms").exists())  # stop's SIGTERM handled

    caplog.set_level(logging.INFO, logger="afogait.serve")
    hold = HoldTheRestartLogLine()
    logging.getLogger("afogait.serve").addHandler(hold)
    worker = EmbeddedWorker([sys.executable, "-c", WARM_WORKER, str(tmp_path)],
                            backoff_s=(0.01,), poll_s=0.01)
    try:
        worker.start()
        first = worker.pid
        assert first is not None
        wait_for(lambda: (tmp_path / f"ready-{first}").exists())
        os.kill(first, signal.SIGKILL)
        assert in_gap.wait(20)
        second = worker.process
        assert second is not None and second.pid != first
        wait_for(lambda: (tmp_path / f"ready-{second.pid}").exists())  # asked for PDEATHSIG
    finally:
        worker.stop(signal.SIGTERM)
        logging.getLogger("afogait.serve").removeHandler(hold)
    time.sleep(0.3)  # a signal sent as the thread ended would be recorded by now
    assert (tmp_path / "sigterms").read_text() == f"{second.pid} SIGTERM\n"
    assert (tmp_path / "done").read_text() == f"{second.pid} task done\n"
    assert second.returncode == 0
    assert worker.restarts == 1


# A worker whose warm shutdown does not end in time: it ignores SIGTERM (and SIGINT), says it
# is ready, and runs on until killed.
HANGS = r"""
import signal, sys, time
signal.signal(signal.SIGTERM, lambda *a: None)
signal.signal(signal.SIGINT, lambda *a: None)
open(sys.argv[1], "w").close()
time.sleep(10)
"""


def _hanging_worker(tmp_path: Path) -> EmbeddedWorker:
    ready = tmp_path / "ready"
    worker = EmbeddedWorker([sys.executable, "-c", HANGS, str(ready)], poll_s=0.01)
    worker.start()
    wait_for(ready.exists)
    return worker


def _interrupt_in(seconds: float) -> threading.Timer:
    """A Ctrl-C to this process after ``seconds``."""
    timer = threading.Timer(seconds, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    return timer


def test_a_stop_whose_wait_is_interrupted_still_kills_the_worker(tmp_path: Path) -> None:
    """A KeyboardInterrupt out of stop()'s bounded wait does not leave the worker running (and
    the watching thread waiting for it without bound): it is killed on the way out."""
    worker = _hanging_worker(tmp_path)
    process = worker.process
    assert process is not None
    timer = _interrupt_in(0.3)
    try:
        with pytest.raises(KeyboardInterrupt):
            worker.stop(signal.SIGTERM, timeout_s=30.0)
    finally:
        timer.cancel()
        if process.poll() is None:  # the test's own cleanup, should stop() have failed
            process.kill()
    assert process.returncode == -signal.SIGKILL
    assert worker._thread is not None and not worker._thread.is_alive()


def test_a_stop_interrupted_before_its_signal_went_out_still_kills_the_worker(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A KeyboardInterrupt before the stop signal reached the child (here: out of
    ``send_signal`` itself) used to skip the kill, and the join then waited for a child nobody
    had told to stop: it is killed on the way out too, and the watching thread ends."""
    worker = EmbeddedWorker(RUNS_ON, poll_s=0.05)
    worker.start()
    process = worker.process
    assert process is not None

    deliver = process.send_signal  # Popen.kill sends its SIGKILL through it too

    def interrupted(signal_number: int) -> None:
        if signal_number == signal.SIGTERM:
            raise KeyboardInterrupt
        deliver(signal_number)

    monkeypatch.setattr(process, "send_signal", interrupted)
    try:
        with pytest.raises(KeyboardInterrupt):
            worker.stop(signal.SIGTERM, timeout_s=30.0)
    finally:
        if process.poll() is None:  # the test's own cleanup, should stop() have failed
            process.kill()
    assert process.returncode == -signal.SIGKILL
    assert worker._thread is not None and not worker._thread.is_alive()


def test_serve_stopping_its_worker_ignores_ctrl_c_and_kills_the_worker_after_the_timeout(
    tmp_path: Path,
) -> None:
    """serve's `finally` (uvicorn has put Python's SIGINT handler back): a second Ctrl-C while
    the worker is stopped neither cuts the wait short nor skips the kill after the timeout;
    the handlers serve found are back afterwards."""
    from app.commands.service import stop_embedded_worker

    worker = _hanging_worker(tmp_path)
    process = worker.process
    assert process is not None
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    timer = _interrupt_in(0.3)
    started = time.monotonic()
    try:
        stop_embedded_worker(worker, timeout_s=1.0)
        waited = time.monotonic() - started
    finally:
        timer.cancel()
        if process.poll() is None:
            process.kill()
    assert waited >= 1.0  # the whole timeout, Ctrl-C or not
    assert process.returncode == -signal.SIGKILL
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
