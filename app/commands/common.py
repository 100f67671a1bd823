"""Helpers shared by the CLI subcommands: JSON output and a progress bar on stderr."""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from tqdm import tqdm

from app.errors import InputError
from app.progress import ProgressCallback


def read_json_file(path: str, field: str) -> Any:
    """The JSON document in the file ``path`` (a command's ``--params``/``--options``/... option
    named ``field``); an unreadable file, non-UTF-8 text or bad JSON is an ``InputError`` naming
    the field and the file."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror}", field=field) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start}); expected a JSON file",
                         field=field, source=path) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON ({exc.msg} at line {exc.lineno})", field=field,
                         source=path) from None


def check_seed(seed: int) -> int:
    """A ``--seed``: numpy's generators and scipy's Sobol sequences take any integer >= 0 (a
    negative one was numpy's traceback)."""
    if seed < 0:
        raise InputError(f"{seed} is negative; give an integer >= 0", field="seed")
    return seed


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
