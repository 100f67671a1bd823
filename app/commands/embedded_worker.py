"""The Celery worker that ``afogait serve`` runs alongside the API, kept running.

A worker that exits while the service runs (killed by the kernel's OOM killer, a crash in a
native library, a broker outage it gave up on) would otherwise leave every upload queued for
ever behind a service that still answers. :class:`EmbeddedWorker` watches the child process
and starts it again after a growing pause; when it keeps exiting (``max_restarts`` exits within
``window_s``) it stops trying and says so in the log, so an operator sees why analyses wait
(``afogait worker`` runs one by hand). The API keeps serving either way: uploads are stored
and queued, and the worker picks them up when it runs again.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import subprocess
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

log = logging.getLogger("afogait.serve")

DEFAULT_BACKOFF_S = (1.0, 2.0, 5.0, 10.0, 30.0)
"""Pause before the n-th consecutive restart (the last one repeats)."""


def describe_exit(returncode: int | None) -> str:
    """'exited with code 3' or 'was killed by SIGKILL' (a negative Popen return code)."""
    if returncode is not None and returncode < 0:
        try:
            return f"was killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"was killed by signal {-returncode}"
    return f"exited with code {returncode}"


class EmbeddedWorker:
    """Start ``command`` as a child process and restart it whenever it exits unexpectedly.

    ``popen_kwargs`` go to :class:`subprocess.Popen` (environment, ``start_new_session``; no
    ``preexec_fn``: restarts are made from the watching thread, where a ``preexec_fn`` is not
    safe). A run that lasted ``stable_s`` or longer resets the backoff. The worker is restarted
    after each of its first ``max_restarts`` exits within ``window_s``; ``restarts`` counts the
    restarts made, and ``gave_up`` is True once it exits again after those.

    A restarted child was forked by the watching thread, and the kernel's parent-death signal
    (``afogait worker --exit-with-parent``: PR_SET_PDEATHSIG) fires when the *thread* that
    forked a process ends, not its process (Linux offers no per-process variant). So the
    watching thread, told to stop, waits for its child to exit before it ends, and :meth:`stop`
    signals the child (which it reads under the lock a restart is made under, so a restart
    cannot slip in after it): the child gets the one signal ``stop`` sends, not also the
    kernel's SIGTERM as the thread ends (before, a stopped restarted worker got both). The
    other remedies were no better: spawning from a thread that lives as long as serve means a
    second thread to hand spawns to, and a worker that ignores a repeated SIGTERM is Celery's
    business (5.7 does during a warm shutdown, unless REMAP_SIGTERM=SIGQUIT makes SIGTERM
    cold). When serve itself is killed, the kernel still stops the worker.
    """

    def __init__(
        self,
        command: Sequence[str],
        *,
        popen_kwargs: dict[str, Any] | None = None,
        backoff_s: Sequence[float] = DEFAULT_BACKOFF_S,
        max_restarts: int = 5,
        window_s: float = 300.0,
        stable_s: float = 60.0,
        poll_s: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not backoff_s or min(backoff_s) < 0:
            raise ValueError("backoff_s must hold at least one pause >= 0 s")
        self.command = list(command)
        self.popen_kwargs = dict(popen_kwargs or {})
        self.backoff_s = tuple(backoff_s)
        self.max_restarts = max_restarts
        self.window_s = window_s
        self.stable_s = stable_s
        self.poll_s = poll_s
        self._clock = clock
        self._stopping = threading.Event()
        self._lock = threading.Lock()
        self._exits: deque[float] = deque()
        self._thread: threading.Thread | None = None
        self.process: subprocess.Popen[bytes] | None = None
        self.restarts = 0
        self.gave_up = False

    @property
    def pid(self) -> int | None:
        """The running child's process id (None before start, after stop or giving up)."""
        with self._lock:
            p = self.process
        return p.pid if p is not None and p.poll() is None else None

    def start(self) -> None:
        """Start the child and the thread that watches it."""
        self._spawn()
        self._thread = threading.Thread(target=self._watch, name="embedded-worker", daemon=True)
        self._thread.start()

    def _spawn(self, *, unless_stopping: bool = False) -> bool:
        """Start the child; with ``unless_stopping``, not once :meth:`stop` has begun (checked
        under the lock ``stop`` takes to read the child, so it never misses one started
        late). Whether it was started."""
        with self._lock:
            if unless_stopping and self._stopping.is_set():
                return False
            process = subprocess.Popen(self.command, **self.popen_kwargs)
            self.process = process
        log.info("started Celery worker pid %d", process.pid)
        return True

    def _watch(self) -> None:
        """Watch and restart the child (:meth:`_watch_and_restart`); once told to stop, on
        whichever path that returns, wait for the current child before the thread ends: this
        thread may have forked it, and the kernel's parent-death signal follows the thread, so
        ending first would send the child a second SIGTERM on top of the one :meth:`stop`
        sends (as when a stop came while a restart was being logged)."""
        try:
            self._watch_and_restart()
        finally:
            if self._stopping.is_set():
                with self._lock:
                    process = self.process
                if process is not None:
                    process.wait()

    def _watch_and_restart(self) -> None:
        consecutive = 0
        while not self._stopping.is_set():
            with self._lock:
                process = self.process
            if process is None:
                return
            started = self._clock()
            while process.poll() is None:
                if self._stopping.wait(self.poll_s):
                    return  # stop() signals the child; _watch waits for it
            if self._stopping.is_set():
                return
            now = self._clock()
            consecutive = 0 if now - started >= self.stable_s else consecutive
            self._exits.append(now)
            while self._exits and now - self._exits[0] > self.window_s:
                self._exits.popleft()
            if len(self._exits) > self.max_restarts:
                self.gave_up = True
                log.error(
                    "the embedded Celery worker (pid %d) %s again after %d restarts within "
                    "%.0f s; not restarting it: analyses stay queued until a worker runs "
                    "(`afogait worker`, or restart `afogait serve`)",
                    process.pid, describe_exit(process.returncode), self.max_restarts,
                    self.window_s,
                )
                return
            pause = self.backoff_s[min(consecutive, len(self.backoff_s) - 1)]
            log.error(
                "the embedded Celery worker (pid %d) %s; restarting it in %g s (restart %d of "
                "at most %d within %.0f s)",
                process.pid, describe_exit(process.returncode), pause, len(self._exits),
                self.max_restarts, self.window_s,
            )
            if self._stopping.wait(pause):
                return
            consecutive += 1
            try:
                if not self._spawn(unless_stopping=True):
                    return
            except OSError as exc:  # the interpreter itself cannot be started: stop trying
                self.gave_up = True
                log.error("could not restart the embedded Celery worker: %s", exc)
                return
            self.restarts += 1
            if self._stopping.is_set():  # stop() came during the restart: it signals the new
                return  # child, and _watch waits for it

    def stop(self, signal_number: int, timeout_s: float = 60.0) -> None:
        """Stop watching, send ``signal_number`` to the child and wait for it (killing it
        after ``timeout_s``, or at once should the wait be interrupted, so an exception out
        of it leaves no worker running), then wait for the watching thread, which ends only
        after the child (see the class docstring).

        60 s, as docker-compose.yml gives the separate worker (``stop_grace_period``): a
        Celery warm shutdown finishes the tasks in hand, and one periodic simulation took
        7.4 s in an embedded worker on an idle machine, 26.7 s on a loaded one (it runs
        niced), past the 20 s this waited before.
        """
        with self._lock:
            self._stopping.set()
            process = self.process
        try:
            if process is not None and process.poll() is None:
                process.send_signal(signal_number)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    process.wait(timeout=timeout_s)
        finally:
            # timed out, or interrupted (a KeyboardInterrupt) before the signal went out or
            # during the wait: kill it, so the watching thread (which waits for the child)
            # ends and no worker is left running
            try:
                if process is not None and process.poll() is None:
                    process.kill()
                    process.wait()
            finally:
                if self._thread is not None:
                    self._thread.join()
