"""numba's on-disk cache, one per version of the sources that compile with numba.

numba (``@njit(cache=True)``) stores each compiled function on disk and revalidates the entry by
the timestamp and size of *that function's own file* only. afogait's kernels call across
files (``kernel.run_cycle`` and ``phase._rhs`` compile ``dynamics.gen_forces`` into
themselves), so after an edit of ``dynamics.py`` alone numba would go on running the old
``gen_forces`` inside them from the cache, silently (numba's documentation, "Notes on Caching":
changes to functions in other files are not detected). For a model that is derived and
re-derived, that is a wrong number with nothing to show it.

Every module with cached functions calls :func:`use_versioned_numba_cache` before its first
``@njit``: numba's cache (``NUMBA_CACHE_DIR``, read when a function is decorated) then points
at a directory named by a SHA-256 over every source file of the packages that compile with
numba (:data:`NUMBA_PACKAGES`), taken when the first of them is imported. Any edit there starts
an empty cache (one compile, about a minute), never a stale one; unchanged sources reuse
theirs. A module imported later in the same process re-reads the sources: if they changed
since the key was taken (an edit while a long-lived process ran), what this process compiles
no longer matches any key, so from then on it caches in a private temporary directory that no
other process reads.

The base directory is the caller's ``NUMBA_CACHE_DIR`` when set and writable (the Docker image
sets one), else ``app/__pycache__``, else a per-user directory under the system's temporary
directory; a child process that inherits a versioned directory keys its own beside it. Never
numba's own locations, which are the stale-prone ones. Versions unused for
:data:`KEEP_UNUSED_S` beyond the :data:`KEEP` most recently used are removed. Pure Python:
imports nothing from the web, database or worker layers, and nothing of numba's unless numba is
already imported.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import sys
import tempfile
import time
from collections.abc import Iterable, Mapping
from pathlib import Path

NUMBA_PACKAGES: tuple[str, ...] = ("model", "imu")
"""The folders of ``app`` with ``@njit(cache=True)`` functions."""

PREFIX = "afogait-numba-"
"""Name prefix of a versioned cache directory, followed by the sources' key."""

KEY_HEX = 16
"""Hex digits of the sources' key in a directory name."""

KEEP = 3
"""Versioned directories under one base that are always kept (most recently used)."""

KEEP_UNUSED_S = 3600.0
"""Beyond :data:`KEEP`, a version is removed only when no process has started with it for this
long (a process that runs longer keeps working: numba recreates its directory when it saves)."""

_APP = Path(__file__).resolve().parent
_VERSIONED = re.compile(rf"{re.escape(PREFIX)}[0-9a-f]{{{KEY_HEX}}}")

_process_key: str | None = None
"""The sources' key this process took when its first module with cached functions came in."""
_process_dir: Path | None = None
"""Where this process caches (the versioned directory, or a private one)."""


def numba_sources_key(root: Path = _APP, packages: Iterable[str] = NUMBA_PACKAGES) -> str:
    """SHA-256 (first :data:`KEY_HEX` hex digits) over every ``*.py`` of ``packages`` under
    ``root``, each as its relative path and bytes, in sorted order."""
    digest = hashlib.sha256()
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            if not path.is_file():
                continue
            digest.update(path.relative_to(root).as_posix().encode())
            digest.update(b"\0")
            digest.update(path.read_bytes())
            digest.update(b"\0")
    return digest.hexdigest()[:KEY_HEX]


def is_versioned(path: Path) -> bool:
    """Whether ``path`` is named like a versioned cache directory (prefix + key)."""
    return _VERSIONED.fullmatch(path.name) is not None


def cache_bases(environ: Mapping[str, str], default: Path) -> list[Path]:
    """The directories versioned caches may go under, in order of preference:
    ``NUMBA_CACHE_DIR`` when set (its parent when it is itself a versioned directory, as a child
    process inherits it), ``default``, and a per-user directory under the system's temporary
    directory."""
    bases = []
    given = environ.get("NUMBA_CACHE_DIR", "")
    if given:
        base = Path(given)
        bases.append(base.parent if is_versioned(base) else base)
    bases.append(default)
    user = os.getuid() if hasattr(os, "getuid") else "user"
    bases.append(Path(tempfile.gettempdir()) / f"afogait-numba-cache-{user}")
    return bases


def prune(
    base: Path,
    keep: int = KEEP,
    unused_s: float = KEEP_UNUSED_S,
    current: Path | None = None,
    now: float | None = None,
) -> list[Path]:
    """Remove the versioned directories under ``base`` that are neither among the ``keep``
    most recently used nor used within ``unused_s`` seconds (never ``current``); best effort.
    Returns the directories removed."""
    try:
        found = [p for p in base.iterdir() if p.is_dir() and is_versioned(p)]
    except OSError:
        return []
    found.sort(key=_mtime, reverse=True)
    cutoff = (time.time() if now is None else now) - unused_s
    removed = []
    for path in found[keep:]:
        if path == current or _mtime(path) > cutoff:
            continue
        shutil.rmtree(path, ignore_errors=True)
        removed.append(path)
    return removed


def use_versioned_numba_cache(
    root: Path = _APP,
    packages: Iterable[str] = NUMBA_PACKAGES,
    default_base: Path | None = None,
) -> Path:
    """Point numba's cache at ``<base>/afogait-numba-<key of the sources>`` (see the module
    docstring) and return it. Call at the top of every module with cached functions, before
    its first ``@njit``; the first call in a process takes the key, later ones check that the
    sources still have it (else a private temporary cache for the rest of this process)."""
    global _process_key, _process_dir
    packages = tuple(packages)
    key = numba_sources_key(root, packages)
    if _process_key is not None and _process_dir is not None:
        if key != _process_key and is_versioned(_process_dir):
            _process_dir = _private_dir()  # the sources changed under this process
        return _use(_process_dir)
    default = default_base if default_base is not None else root / "__pycache__"
    for base in cache_bases(os.environ, default):
        target = base / (PREFIX + key)
        try:
            target.mkdir(parents=True, exist_ok=True)
            tempfile.TemporaryFile(dir=target).close()
            os.utime(target)  # most recently used, for prune
        except OSError:
            continue
        _process_key, _process_dir = key, target
        prune(base, current=target)
        return _use(target)
    _process_key, _process_dir = key, _private_dir()
    return _use(_process_dir)


def _private_dir() -> Path:
    """A cache directory no other process reads (its name is not a versioned one)."""
    return Path(tempfile.mkdtemp(prefix="afogait-numba-private-"))


def _use(directory: Path) -> Path:
    os.environ["NUMBA_CACHE_DIR"] = str(directory)
    if "numba" in sys.modules:  # numba read its settings at import: make it read them again
        from numba.core import config

        config.reload_config()
    return directory


def _mtime(path: Path) -> float:
    try:
        return path.stat().st_mtime
    except OSError:
        return 0.0
