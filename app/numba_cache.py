"""numba's on-disk cache, one per version of the sources that compile with numba.

numba (``@njit(cache=True)``) stores each compiled function on disk and revalidates the entry by
the timestamp and size of *that function's own file* only. afogait's kernels call across
files (``kernel.run_cycle`` and ``phase._rhs`` compile ``dynamics.gen_forces`` into
themselves), so after an edit of ``dynamics.py`` alone numba would go on running the old
``gen_forces`` inside them from the cache, silently (numba's documentation, "Notes on Caching":
changes to functions in other files are not detected). For a model that is derived and
re-derived, that is a wrong number with nothing to show it.

:func:`use_versioned_numba_cache` therefore points numba's cache (``NUMBA_CACHE_DIR``) at a
directory named by a SHA-256 over every source file of the packages that compile with numba
(:data:`NUMBA_PACKAGES`): any edit there starts an empty cache (one compile, about a minute),
never a stale one, and unchanged sources reuse theirs. The base directory is the caller's
``NUMBA_CACHE_DIR`` when set (the Docker image sets one), else ``app/__pycache__``; a child
process that inherits a versioned directory keys its own under the same base. Only the
:data:`KEEP` most recently used versions are kept. Pure Python: imports nothing from the web,
database or worker layers, and nothing of numba's unless numba is already imported.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import tempfile
from collections.abc import Iterable
from pathlib import Path

NUMBA_PACKAGES: tuple[str, ...] = ("model", "imu")
"""The folders of ``app`` with ``@njit(cache=True)`` functions."""

PREFIX = "afogait-numba-"
"""Name prefix of a versioned cache directory (then the sources' key)."""

KEEP = 3
"""How many versioned cache directories are kept under one base (most recently used)."""

_APP = Path(__file__).resolve().parent


def numba_sources_key(root: Path = _APP, packages: Iterable[str] = NUMBA_PACKAGES) -> str:
    """SHA-256 (first 16 hex digits) over every ``*.py`` of ``packages`` under ``root``, each
    as its relative path and bytes, in sorted order."""
    digest = hashlib.sha256()
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            if not path.is_file():
                continue
            digest.update(path.relative_to(root).as_posix().encode())
            digest.update(b"\0")
            digest.update(path.read_bytes())
            digest.update(b"\0")
    return digest.hexdigest()[:16]


def cache_base(environ: dict[str, str] | os._Environ[str], default: Path) -> Path:
    """The directory versioned caches go under: ``NUMBA_CACHE_DIR`` when set (its parent when it
    is itself a versioned directory, as a child process inherits it), else ``default``."""
    given = environ.get("NUMBA_CACHE_DIR", "")
    if not given:
        return default
    base = Path(given)
    return base.parent if base.name.startswith(PREFIX) else base


def prune(base: Path, keep: int = KEEP, current: Path | None = None) -> list[Path]:
    """Remove all but the ``keep`` most recently modified versioned directories under ``base``
    (never ``current``); best effort (another process may be using or removing one). Returns
    the directories removed."""
    try:
        found = [p for p in base.iterdir() if p.is_dir() and p.name.startswith(PREFIX)]
    except OSError:
        return []
    found.sort(key=_mtime, reverse=True)
    removed = []
    for path in found[keep:]:
        if current is not None and path == current:
            continue
        shutil.rmtree(path, ignore_errors=True)
        removed.append(path)
    return removed


def use_versioned_numba_cache(
    root: Path = _APP,
    packages: Iterable[str] = NUMBA_PACKAGES,
    default_base: Path | None = None,
) -> Path | None:
    """Point numba's cache at ``<base>/afogait-numba-<key of the sources>`` (see the module
    docstring) and return it; ``None`` (numba's own locations stay) when that directory cannot
    be created or written, as in a read-only installation without ``NUMBA_CACHE_DIR``, whose
    sources do not change. Call before the modules with cached functions are imported."""
    default = default_base if default_base is not None else root / "__pycache__"
    base = cache_base(os.environ, default)
    target = base / (PREFIX + numba_sources_key(root, packages))
    try:
        target.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=target).close()
        os.utime(target)  # most recently used, for prune
    except OSError:
        return None
    prune(base, current=target)
    os.environ["NUMBA_CACHE_DIR"] = str(target)
    if "numba" in sys.modules:  # numba read its settings at import: make it read them again
        from numba.core import config

        config.reload_config()
    return target


def _mtime(path: Path) -> float:
    try:
        return path.stat().st_mtime
    except OSError:
        return 0.0
