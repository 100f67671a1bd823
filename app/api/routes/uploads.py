"""``POST /api/v1/device/sessions``: the only route a device token reaches; and revocation."""

from __future__ import annotations

import asyncio
import contextlib
import contextvars
import functools
import os
import re
import threading
import unicodedata
import uuid
import zlib
from concurrent.futures import ThreadPoolExecutor
from email.message import Message
from email.utils import collapse_rfc2231_value
from typing import Annotated, Any

from fastapi import APIRouter, Header, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from sqlalchemy.orm import Session
from starlette.datastructures import UploadFile

from app.api import service
from app.api.deps import (
    CurrentDevice,
    CurrentUser,
    OriginDep,
    SessionDep,
    SettingsDep,
    StorageDep,
)
from app.api.problems import ApiError, counted_receive, declared_over
from app.db import repository as repo
from app.imu import io as _imu_io  # noqa: F401  (parser + pyarrow load at start, not on upload 1)
from app.imu.csv_numeric import warm_up as _warm_up_csv_reader
from app.imu.io import declared_charset
from app.schemas.domain import DeviceRead, UploadAccepted
from app.security.audit import RequestOrigin
from app.security.principal import Principal
from app.settings import Settings
from app.storage import Storage

_warm_up_csv_reader()  # compiled (or loaded from numba's cache) at start, not on upload 1

router = APIRouter(prefix="/api/v1", tags=["devices"])

ACCEPTED_TYPES = ("text/csv", "application/json")
_KEY = re.compile(r"^[\x21-\x7e]{1,200}$")


def _lower_thread_priority(levels: int) -> None:
    """This thread's nice value ``levels`` above its process's (Linux: per thread)."""
    with contextlib.suppress(OSError, AttributeError):
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, 0) + levels)


def upload_executor(settings: Settings) -> ThreadPoolExecutor:
    """The threads that hash, parse, validate and store uploads, ``AFOGAIT_UPLOAD_NICE`` (5)
    nice levels below the process's other threads: reads (6-11 ms of CPU each) and the event
    loop take the CPU first, an upload's 40-50 ms wait for it. Within the API's autogroup the
    kernel weighs threads by their nice value; the GIL is handed over within
    ``AFOGAIT_GIL_SWITCH_INTERVAL_MS`` and the parse, hash and file write release it."""
    return ThreadPoolExecutor(
        max_workers=settings.upload_threads,
        thread_name_prefix="afogait-upload",
        initializer=_lower_thread_priority,
        initargs=(settings.upload_nice,),
    )


def _too_large(limit: int) -> ApiError:
    return ApiError(
        413,
        f"upload is larger than the limit of {limit} bytes",
        errors=[{"message": f"over {limit} bytes", "field": "body"}],
    )


GZIP_MAGIC = b"\x1f\x8b"
CLOSE = {"Connection": "close"}
"""On every accepted upload: the connection ends with the answer, so the device's next upload
(or anyone's) is accepted by whichever API process is free. A kept-alive connection stays with
the process that accepted it: in the load bench all eight client connections landed on one of
three uvicorn processes (each process's event loop accepts every pending connection at once),
which then did all the work while the other two idled (docs/reliability.md, round 3)."""


def _bad_encoding(status: int, detail: str) -> ApiError:
    return ApiError(status, detail, errors=[{"message": detail, "field": "Content-Encoding"}])


def _encoding(request: Request) -> str | None:
    """``gzip`` or ``deflate`` for a ``Content-Encoding`` the upload accepts; None for
    identity; 415 otherwise."""
    encoding = (request.headers.get("content-encoding") or "identity").strip().lower()
    if encoding in ("", "identity"):
        return None
    if encoding in ("gzip", "x-gzip"):
        return "gzip"
    if encoding == "deflate":
        return "deflate"
    raise _bad_encoding(
        415, f"Content-Encoding {encoding!r} is not accepted; send identity or gzip"
    )


def _decompressor(encoding: str) -> Any:
    return zlib.decompressobj(16 + zlib.MAX_WBITS if encoding == "gzip" else zlib.MAX_WBITS)


class _Inflater:
    """Inflates a ``gzip`` body of one or more members (RFC 1952 2.2: a gzip file is a
    series of members; ``cat a.gz b.gz`` is valid gzip of the two files concatenated) or a
    ``deflate`` (zlib) body, holding at most ``limit`` bytes of output: a compression bomb
    stops at the limit. Data after the last member that does not start another gzip member
    is refused (400), as is a stream that ends inside a member."""

    def __init__(self, encoding: str, limit: int) -> None:
        self.encoding = encoding
        self.limit = limit
        self.inflate = _decompressor(encoding)
        self.size = 0
        self.received = 0
        self.pending = b""  # the start of what follows a member, too short to tell yet
        self.chunks: list[bytes] = []

    def _trailing(self, data: bytes) -> ApiError:
        offset = self.received - len(data)
        what = "another gzip member" if self.encoding == "gzip" else "part of the deflate stream"
        return _bad_encoding(
            400,
            f"the body has data after the end of the compressed stream (at byte {offset} of "
            f"the body) that is not {what}; send one compressed file",
        )

    def feed(self, chunk: bytes) -> None:
        self.received += len(chunk)
        data = self.pending + chunk
        self.pending = b""
        while data:
            if self.inflate.eof:  # a member ended: another member, or trailing data
                if self.encoding != "gzip":
                    raise self._trailing(data)
                if len(data) < len(GZIP_MAGIC) and GZIP_MAGIC.startswith(data):
                    self.pending = data
                    return
                if not data.startswith(GZIP_MAGIC):
                    raise self._trailing(data)
                self.inflate = _decompressor(self.encoding)
            try:
                out = self.inflate.decompress(data, self.limit + 1 - self.size)
            except zlib.error:
                raise _bad_encoding(400, "the body is not valid gzip/deflate data") from None
            if self.inflate.unconsumed_tail:
                raise _too_large(self.limit)
            self.size += len(out)
            if self.size > self.limit:
                raise _too_large(self.limit)
            self.chunks.append(out)
            data = self.inflate.unused_data if self.inflate.eof else b""

    def finish(self) -> bytes:
        if self.pending:
            raise self._trailing(self.pending)
        if not self.inflate.eof:
            raise _bad_encoding(400, "the compressed body is truncated")
        return b"".join(self.chunks)


async def _read_limited(request: Request, limit: int) -> bytes:
    """The body, decompressed if it is gzip/deflate-encoded (every gzip member), never
    holding more than ``limit`` bytes of it (a compression bomb stops at the limit)."""
    if declared_over(request.headers, limit):
        raise _too_large(limit)
    encoding = _encoding(request)
    if encoding is not None:
        inflater = _Inflater(encoding, limit)
        async for chunk in request.stream():
            if chunk:
                inflater.feed(chunk)
        inflated = inflater.finish()
        if inflated.startswith(GZIP_MAGIC):
            raise _bad_encoding(
                415, "the body is gzip-compressed twice (gzip data again after inflating its "
                "Content-Encoding: gzip); compress the file once",
            )  # fmt: skip
        return inflated
    chunks: list[bytes] = []
    size = 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise _too_large(limit)
        chunks.append(chunk)
    raw = b"".join(chunks)
    if raw.startswith(GZIP_MAGIC):
        raise _bad_encoding(415, "the body is gzip-compressed; send it with Content-Encoding: gzip")
    return raw


def _disposition_filename(header: str | None) -> str | None:
    """The file name a ``Content-Disposition`` header gives (RFC 6266), or None.

    Parsed by the standard library's MIME header parser (quoting, ``\\"`` escapes, RFC 2231
    continuations); ``filename*`` (RFC 8187: ``UTF-8''na%C3%AFve%20walk.csv``) is preferred
    over ``filename``, as RFC 6266 section 4.3 asks. The server hands the header's bytes over as
    Latin-1; when they are UTF-8 (a client that sends ``filename="naïve.csv"`` raw) they are
    read as UTF-8, otherwise as Latin-1."""
    if not header:
        return None
    with contextlib.suppress(UnicodeError):
        header = header.encode("latin-1").decode("utf-8")
    message = Message()
    message["Content-Disposition"] = header
    params = message.get_params(header="content-disposition") or []
    names = [value for key, value in params[1:] if key.lower() == "filename"]
    # a filename* parameter comes back as (charset, language, percent-decoded text)
    for value in names:
        if isinstance(value, tuple) and (name := collapse_rfc2231_value(value)):
            return name
    return next((value for value in names if isinstance(value, str) and value), None)


def _safe_name(name: str | None, default: str) -> str:
    """The file's base name as the client gave it, without folders, at most 200 characters;
    ``default`` when nothing is left. It is stored and shown (messages, the dashboard, reports,
    CSV exports), so the characters that are not printable (``str.isprintable``) are dropped:
    controls, and the format characters of Unicode category Cf, among them the bidi controls
    U+202A..U+202E and U+2066..U+2069 (``report<U+202E>fdp.exe`` shows as ``reportexe.pdf``),
    the marks U+200E/U+200F/U+061C, zero-width characters and U+FEFF; a space of another kind
    (no-break, ideographic) becomes U+0020. Dropped, not refused as in a request body's text
    (:func:`app.schemas.common.reject_invisible_characters`): the name is metadata the device
    sends with a recording, not a reason to refuse the recording."""
    if not name:
        return default
    name = name.replace("\\", "/").rsplit("/", 1)[-1]
    name = "".join(
        " " if unicodedata.category(ch) == "Zs" else ch if ch.isprintable() else ""
        for ch in name
    ).strip()
    return name[:200] or default


MULTIPART_SLACK = 64 * 1024
"""What a multipart body may hold beyond the upload limit: the boundaries, part headers and
the small form fields around the file."""


def _limited(request: Request, most: int) -> Request:
    """``request`` whose body ends in a 413 once more than ``most`` bytes of it have come in,
    whatever its ``Content-Length`` says (a chunked body has none): the multipart parser reads
    through it, so a body over the limit is neither read on nor spooled to disk."""
    return Request(request.scope, counted_receive(
        request.receive, most, lambda: _too_large(most - MULTIPART_SLACK)))


async def _body_of(request: Request, limit: int) -> tuple[bytes, str, str]:
    """(raw bytes, content type, source name) of a CSV, JSON or multipart upload."""
    media = (request.headers.get("content-type") or "").split(";")[0].strip().lower()
    if media == "multipart/form-data":
        if _encoding(request) is not None:
            raise _bad_encoding(415, "a multipart upload cannot be Content-Encoded")
        if declared_over(request.headers, limit + MULTIPART_SLACK):
            raise _too_large(limit)
        try:
            form = await _limited(request, limit + MULTIPART_SLACK).form(max_files=1, max_fields=10)
        except ApiError:
            raise
        except Exception as exc:
            raise ApiError(
                400,
                f"unreadable multipart body: {getattr(exc, 'detail', None) or exc}",
                errors=[{"message": "unreadable multipart body", "field": "body"}],
            ) from None
        part = form.get("file")
        if not isinstance(part, UploadFile):
            raise ApiError(
                422,
                "multipart upload needs a file part named 'file'",
                errors=[{"message": "missing", "field": "file"}],
            )
        raw = await part.read(limit + 1)
        if len(raw) > limit:
            raise _too_large(limit)
        part_type = (part.content_type or "").split(";")[0].strip().lower()
        name = _safe_name(part.filename, "session")
        if raw.startswith(GZIP_MAGIC):
            raise ApiError(
                415,
                f"{name}: the file is gzip-compressed; upload the uncompressed CSV or JSON "
                "session (or send it as the request body with Content-Encoding: gzip)",
                errors=[{"message": "gzip-compressed file", "field": "file"}],
            )
        if part_type not in ACCEPTED_TYPES:
            part_type = "application/json" if name.lower().endswith(".json") else "text/csv"
        return raw, _with_charset(part_type, part.content_type), name
    if media not in ACCEPTED_TYPES:
        raise ApiError(
            415,
            f"Content-Type {media or '(none)'!r} is not accepted; send text/csv, "
            "application/json or multipart/form-data",
            errors=[{"message": "unsupported media type", "field": "Content-Type"}],
        )
    raw = await _read_limited(request, limit)
    given = _disposition_filename(request.headers.get("content-disposition"))
    default = "session.json" if media == "application/json" else "session.csv"
    return raw, _with_charset(media, request.headers.get("content-type")), _safe_name(given,
                                                                                     default)


def _with_charset(media: str, declared: str | None) -> str:
    """``media`` with the charset the client declared (``text/csv; charset=utf-8``), which the
    parser checks (:func:`app.imu.io.load_session`); a charset too long to be one is cut (the
    session's stored content type is at most 100 characters)."""
    charset = declared_charset(declared)
    return f"{media}; charset={charset[:40]}" if charset else media


@router.post(
    "/device/sessions",
    status_code=202,
    response_model=UploadAccepted,
    responses={200: {"model": UploadAccepted, "description": "already uploaded"}},
)
async def upload_session(
    request: Request,
    device: CurrentDevice,
    db: SessionDep,
    settings: SettingsDep,
    storage: StorageDep,
    origin: OriginDep,
    idempotency_key: Annotated[str | None, Header(alias="Idempotency-Key")] = None,
) -> Any:
    """Upload one walking session (``text/csv``, ``application/json``, or multipart with a
    ``file`` part). 202 with the new session and analysis; 200 with the existing ones when the
    same content, or the same ``Idempotency-Key``, was uploaded before."""
    return await _accept(
        request=request,
        device=device,
        actor=device,
        db=db,
        settings=settings,
        storage=storage,
        origin=origin,
        idempotency_key=idempotency_key,
    )


async def _accept(
    *,
    request: Request,
    device: Principal,
    actor: Principal,
    db: Session,
    settings: Settings,
    storage: Storage,
    origin: RequestOrigin,
    idempotency_key: str | None,
) -> JSONResponse:
    if idempotency_key is not None and not _KEY.match(idempotency_key):
        raise ApiError(
            422,
            "Idempotency-Key must be 1-200 printable ASCII characters",
            errors=[{"message": "invalid", "field": "Idempotency-Key"}],
        )
    await run_in_threadpool(request.app.state.rate_limiter.upload, device_id=str(device.id))
    raw, content_type, source_name = await _body_of(request, settings.max_upload_bytes)
    accept = functools.partial(
        service.accept_upload,
        db=db,
        storage=storage,
        dispatcher=request.app.state.dispatcher,
        settings=settings,
        principal=device,
        actor=actor,
        origin=origin,
        raw=raw,
        content_type=content_type,
        source_name=source_name,
        idempotency_key=idempotency_key,
    )
    outcome = await asyncio.get_running_loop().run_in_executor(
        request.app.state.upload_executor, contextvars.copy_context().run, accept
    )
    body = UploadAccepted(
        session_id=outcome.session.id,
        analysis_id=outcome.analysis.id,
        status=outcome.analysis.status,
        duplicate=outcome.duplicate,
    )
    return JSONResponse(
        body.model_dump(mode="json"),
        status_code=200 if outcome.duplicate else 202,
        headers={"Location": f"/api/v1/analyses/{outcome.analysis.id}", **CLOSE},
    )


@router.post(
    "/devices/{device_id}/sessions",
    status_code=202,
    response_model=UploadAccepted,
    responses={200: {"model": UploadAccepted, "description": "already uploaded"}},
)
async def upload_session_for_device(
    device_id: uuid.UUID,
    request: Request,
    user: CurrentUser,
    db: SessionDep,
    settings: SettingsDep,
    storage: StorageDep,
    origin: OriginDep,
    idempotency_key: Annotated[str | None, Header(alias="Idempotency-Key")] = None,
) -> Any:
    """A clinician uploads a session file on behalf of one of the organisation's devices (the
    dashboard's drag-and-drop): same body, validation and answers as ``/device/sessions``."""
    device = repo.get_device(db=db, principal=user, device_id=device_id)
    if device is None:
        raise service.not_found("device")
    if device.revoked_at is not None:
        raise ApiError(409, "the device is revoked; register a new one to upload for it")
    as_device = Principal(
        kind="device",
        id=device.id,
        organisation_id=device.organisation_id,
        patient_id=device.patient_id,
        afo_id=device.afo_id,
    )
    return await _accept(
        request=request,
        device=as_device,
        actor=user,
        db=db,
        settings=settings,
        storage=storage,
        origin=origin,
        idempotency_key=idempotency_key,
    )


@router.post("/devices/{device_id}/revoke", response_model=DeviceRead)
def revoke_device(
    device_id: uuid.UUID, db: SessionDep, user: CurrentUser, origin: OriginDep
) -> Any:
    """Revoke a device's token (it can no longer upload)."""
    return service.revoke_device(db=db, principal=user, origin=origin, device_id=device_id)
