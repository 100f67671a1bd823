"""Immutable storage for raw session files.

A small interface (``put`` / ``get`` / ``exists``, and ``delete`` to undo a ``put`` whose
database row was never committed) keyed by strings, so an S3-compatible object
store can implement it (``put`` maps to PutObject with ``If-None-Match: *``). The default is a
local directory under ``AFOGAIT_DATA_DIR``; files are written to a temporary name, fsynced and
renamed into place, then made read-only, so a reader never sees half a file.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import uuid
from pathlib import Path
from typing import Protocol


class StorageError(RuntimeError):
    pass


class Storage(Protocol):
    def put(self, *, key: str, data: bytes) -> None:
        """Store ``data`` under ``key``; storing the same bytes again is a no-op, different
        bytes under an existing key raise :class:`StorageError`."""

    def get(self, *, key: str) -> bytes: ...

    def exists(self, *, key: str) -> bool: ...

    def delete(self, *, key: str) -> None:
        """Remove ``key`` (absent: a no-op). Only to undo a ``put`` whose database row was
        never committed; stored sessions are never deleted through it."""


def session_key(*, organisation_id: uuid.UUID, sha256: str) -> str:
    return f"{organisation_id}/sessions/{sha256[:2]}/{sha256}"


class LocalStorage:
    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    def _path(self, key: str) -> Path:
        parts = key.split("/")
        if not key or any(p in ("", ".", "..") for p in parts):
            raise StorageError(f"invalid storage key {key!r}")
        return self.root.joinpath(*parts)

    def put(self, *, key: str, data: bytes) -> None:
        path = self._path(key)
        if path.exists():
            if hashlib.sha256(path.read_bytes()).digest() != hashlib.sha256(data).digest():
                raise StorageError(f"{key!r} exists with different content")
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
                # durable now; out of the page cache so the next file reuses its memory
                os.posix_fadvise(fh.fileno(), 0, 0, os.POSIX_FADV_DONTNEED)
            os.chmod(tmp, 0o444)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    def get(self, *, key: str) -> bytes:
        try:
            return self._path(key).read_bytes()
        except FileNotFoundError as exc:
            raise StorageError(f"{key!r} not found") from exc

    def exists(self, *, key: str) -> bool:
        return self._path(key).is_file()

    def delete(self, *, key: str) -> None:
        self._path(key).unlink(missing_ok=True)


def storage_from_settings(settings: object) -> Storage:
    from app.settings import Settings

    assert isinstance(settings, Settings)
    return LocalStorage(settings.effective_storage_dir)
