"""Progress reporting shared by long computations, the CLI progress bar and worker jobs."""

from __future__ import annotations

from collections.abc import Callable

ProgressCallback = Callable[[float, str], None]
"""Called with the completed fraction in [0, 1] and a short human-readable stage label."""


def no_progress(fraction: float, stage: str) -> None:
    """A progress callback that ignores its reports."""


def scaled(callback: ProgressCallback, start: float, stop: float) -> ProgressCallback:
    """A callback that maps a sub-task's [0, 1] onto [start, stop] of the parent's range."""

    def report(fraction: float, stage: str) -> None:
        callback(start + (stop - start) * min(max(fraction, 0.0), 1.0), stage)

    return report
