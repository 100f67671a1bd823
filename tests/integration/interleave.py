"""Forcing the interleaving of two concurrent requests in a test (no fixtures here)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import pytest


def both_miss_before_either_writes(
    monkeypatch: pytest.MonkeyPatch, module: Any, name: str, timeout_s: float = 10.0
) -> None:
    """Wrap the look-up ``module.name`` so that the first two calls that find nothing (None)
    wait for each other before returning: two requests both decide "nothing there yet" before
    either of them writes, and the database's unique index is what tells them apart. Later
    calls pass straight through."""
    real: Callable[..., Any] = getattr(module, name)
    both_looked = threading.Barrier(2, timeout=timeout_s)
    misses = 0
    lock = threading.Lock()

    def look_up(**kwargs: Any) -> Any:
        nonlocal misses
        found = real(**kwargs)
        with lock:
            first_two = found is None and misses < 2
            misses += first_two
        if first_two:
            both_looked.wait()
        return found

    monkeypatch.setattr(module, name, look_up)
