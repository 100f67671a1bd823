"""Helpers shared by the CLI subcommands: JSON output and a progress bar on stderr."""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from tqdm import tqdm

from app.progress import ProgressCallback


def print_json(document: Any) -> None:
    """Write one JSON document to stdout."""
    json.dump(document, sys.stdout, allow_nan=False)
    sys.stdout.write("\n")


@contextmanager
def progress_bar(description: str, enabled: bool = True) -> Iterator[ProgressCallback]:
    """A progress callback rendered as a tqdm bar on stderr (0-100 %)."""
    bar = tqdm(
        total=100,
        desc=description,
        file=sys.stderr,
        disable=not enabled,
        leave=False,
        bar_format="{desc}: {percentage:3.0f}%|{bar}| {postfix}",
    )

    def report(fraction: float, stage: str) -> None:
        target = round(100 * min(max(fraction, 0.0), 1.0))
        if target > bar.n:
            bar.update(target - bar.n)
        bar.set_postfix_str(stage, refresh=True)

    try:
        yield report
    finally:
        bar.close()
