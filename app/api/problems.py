"""RFC 9457 problem details (``application/problem+json``) for every error the API returns.

Each body has ``type``, ``title``, ``status``, ``detail`` and, where the problem is in the
request, ``errors``: a list of ``{message, field, row, column, source}`` naming where it is.
Unexpected exceptions become a 500 problem without a stack trace; database and broker outages
become 503 with ``Retry-After``.

Under ``/fhir/`` the same errors (same status, same headers) are FHIR ``OperationOutcome``
resources (``application/fhir+json``) instead, rendered by :func:`app.fhir.outcome_response`.

A JSON request body is refused as a whole (422 on the field ``body``) when it is not JSON, not
in its encoding, nested too deeply for the parser, or (:func:`refuse_duplicate_keys`, a
dependency of every route) names a key of an object twice; and with 413 when it is larger than
``AFOGAIT_MAX_BODY_BYTES`` (:class:`BodyLimitMiddleware`).
"""

from __future__ import annotations

import email.message
import json
import logging
from collections.abc import Callable, Iterator
from typing import Any

import kombu.exceptions
import redis.exceptions
import sqlalchemy.exc
from fastapi import FastAPI, Request, params
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute
from starlette.datastructures import Headers
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.errors import InputError
from app.text_position import line_and_column

log = logging.getLogger("afogait.api")

PROBLEM_JSON = "application/problem+json"
TYPE_BASE = "https://afogait.example/problems/"
FHIR_PREFIX = "/fhir/"
"""Errors of requests under this path are FHIR OperationOutcomes, not problem details."""


class ApiError(Exception):
    """Raise from a route or service to answer with a problem body."""

    def __init__(
        self,
        status: int,
        detail: str,
        *,
        title: str | None = None,
        type: str = "about:blank",
        errors: list[dict[str, Any]] | None = None,
        headers: dict[str, str] | None = None,
    ) -> None:
        super().__init__(detail)
        self.status = status
        self.detail = detail
        self.title = title
        self.type = type
        self.errors = errors
        self.headers = headers


class ServiceUnavailableError(ApiError):
    def __init__(self, detail: str, *, retry_after_s: int = 5) -> None:
        super().__init__(
            503,
            detail,
            title="Service Unavailable",
            type=TYPE_BASE + "unavailable",
            headers={"Retry-After": str(retry_after_s)},
        )


_TITLES = {
    400: "Bad Request",
    401: "Unauthorized",
    403: "Forbidden",
    404: "Not Found",
    405: "Method Not Allowed",
    409: "Conflict",
    413: "Content Too Large",
    415: "Unsupported Media Type",
    422: "Unprocessable Content",
    429: "Too Many Requests",
    500: "Internal Server Error",
    503: "Service Unavailable",
}


def problem_response(
    *,
    status: int,
    detail: str,
    title: str | None = None,
    type: str = "about:blank",
    errors: list[dict[str, Any]] | None = None,
    headers: dict[str, str] | None = None,
    instance: str | None = None,
) -> JSONResponse:
    body: dict[str, Any] = {
        "type": type,
        "title": title or _TITLES.get(status, "Error"),
        "status": status,
        "detail": detail,
    }
    if instance:
        body["instance"] = instance
    if errors is not None:
        body["errors"] = errors
    return JSONResponse(body, status_code=status, headers=headers, media_type=PROBLEM_JSON)


def error_response(
    request: Request,
    *,
    status: int,
    detail: str,
    title: str | None = None,
    type: str = "about:blank",
    errors: list[dict[str, Any]] | None = None,
    headers: dict[str, str] | None = None,
    issue_code: str | None = None,
) -> JSONResponse:
    """The answer to an error of ``request``: an OperationOutcome under ``/fhir/``
    (``issue_code`` overrides the FHIR issue type the status implies), a problem otherwise."""
    if request.url.path.startswith(FHIR_PREFIX):
        from app.fhir import outcome_response  # app.fhir imports ApiError from here

        return outcome_response(
            status=status, detail=detail, errors=errors, headers=headers, issue_code=issue_code
        )
    return problem_response(
        status=status,
        detail=detail,
        title=title,
        type=type,
        errors=errors,
        headers=headers,
        instance=request.url.path,
    )


def _line_column(text: str, pos: int) -> str:
    """`` (line L, column C)`` of the 0-based character offset ``pos`` when it is past the
    first line of ``text``, else nothing; lines end at LF, CRLF or CR
    (:func:`app.text_position.line_and_column`, as the IMU loader counts)."""
    line, column = line_and_column(text, pos)
    return f" (line {line}, column {column})" if line > 1 else ""


def _body_error(message: str) -> dict[str, Any]:
    return {"message": message, "field": "body", "source": "body", "row": None, "column": None}


def _malformed_json(err: dict[str, Any], doc: Any) -> dict[str, Any]:
    """FastAPI's ``json_invalid`` error (``loc`` ``("body", <character offset>)``, the
    decoder's reason in ``ctx.error``) as a problem on the field ``body``: "malformed JSON at
    character 8: Expecting value" (0-based, as Python's json module counts; with the line and
    column when the body has more than one line)."""
    pos = err["loc"][1]
    reason = str((err.get("ctx") or {}).get("error") or "not valid JSON")
    message = f"malformed JSON at character {pos}: {reason}"
    if isinstance(doc, str):
        message += _line_column(doc, pos)
    return _body_error(message)


def _undecodable_body(exc: UnicodeDecodeError, body: bytes) -> dict[str, Any]:
    """A JSON body whose bytes are not in its encoding (UTF-8, or the UTF-16/32 that Python's
    json module detects from a byte order mark or NUL bytes) as a problem on the field
    ``body``: "not valid UTF-8 at byte 10 (0xFF): invalid start byte" (the 0-based offset in
    ``body`` of the first byte that cannot be decoded; with the line and column when the body
    has more than one line)."""
    # the codec decoded a suffix of the body: the part after a UTF-8 byte order mark
    start = exc.start + len(body) - len(exc.object)
    encoding = exc.encoding.upper()
    message = f"not valid {encoding} at byte {start} (0x{body[start]:02X}): {exc.reason}"
    # decoded as json.loads decodes (a lone surrogate's three UTF-8 bytes are one character)
    before = bytes(exc.object[: exc.start]).decode(exc.encoding, errors="surrogatepass")
    return _body_error(message + _line_column(before, len(before)))


DEEP_BODY_SHOWN = 100
"""A JSON body too deeply nested for the parser is located at the bracket that opens level
101: no body of this API nests more than a few levels, and the parser gives up after several
hundred (Python's recursion limit)."""


def _too_deep_body(body: bytes) -> dict[str, Any]:
    """A JSON body nested too deeply for Python's (recursive) JSON parser as a problem on the
    field ``body``: "nested too deeply at byte 100: an array or object opens there at depth
    101, ..." (the 0-based offset in ``body`` of the bracket that opens level 101; with the line
    and column when the body has more than one line)."""
    from app.imu.io import json_nesting_exceeded  # numpy and pyarrow: only on this error path

    encoding = json.detect_encoding(body)  # as json.loads decodes bytes
    text = body.decode(encoding, "surrogatepass")
    pos = json_nesting_exceeded(text, DEEP_BODY_SHOWN)
    if pos is None:  # pragma: no cover - the parser gives up far deeper
        return _body_error("nested too deeply to be parsed")
    start = len(text[:pos].encode(encoding, "surrogatepass"))  # a byte order mark included
    return _body_error(
        f"nested too deeply at byte {start}{_line_column(text, pos)}: an array or object opens "
        f"there at depth {DEEP_BODY_SHOWN + 1}, and the body is nested deeper than the JSON "
        f"parser can follow"
    )


def _reads_body(route: Any) -> bool:
    """Whether FastAPI reads a request's body whole for ``route`` before it runs (a JSON body
    or a form); uploads read, and limit, their body themselves."""
    return isinstance(route, APIRoute) and route.body_field is not None


class BodyTooLarge(StarletteHTTPException):
    """A request body over :class:`BodyLimitMiddleware`'s limit: 413 on the field ``body``."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"the request body is larger than the limit of {limit} bytes")
        self.error = _body_error(f"over {limit} bytes")


def declared_over(headers: Headers, limit: int) -> bool:
    """Whether the request's ``Content-Length`` already says its body is over ``limit`` bytes
    (a chunked body declares none; a malformed value is left to the byte count)."""
    declared = headers.get("content-length")
    return (declared is not None and declared.isascii() and declared.isdigit()
            and int(declared) > limit)


def counted_receive(receive: Receive, limit: int,
                    too_large: Callable[[], Exception]) -> Receive:
    """``receive`` that raises ``too_large()`` once more than ``limit`` bytes of the body have
    come in, whatever the ``Content-Length`` says: what the body limits count with
    (:class:`BodyLimitMiddleware`, the uploads' multipart reader)."""
    received = 0

    async def counted() -> Message:
        nonlocal received
        message = await receive()
        if message["type"] == "http.request":
            received += len(message.get("body", b""))
            if received > limit:
                raise too_large()
        return message

    return counted


class BodyLimitMiddleware:
    """Refuses (413, :class:`BodyTooLarge`) a body of more than ``max_bytes`` on the routes
    whose body FastAPI reads whole into memory (JSON bodies, the token form): by its
    ``Content-Length`` before any of it is read, else (chunked) as soon as the bytes read pass
    the limit. Uploads, which limit theirs (``AFOGAIT_MAX_UPLOAD_BYTES``), are left alone.

    Plain ASGI, like :class:`app.api.middleware.SecurityHeadersMiddleware`. The route is known
    only once the router has matched it (``scope["route"]``), which is before the body is read:
    the check is made in ``receive``, and its exception goes through FastAPI's body reading to
    the ``HTTPException`` handler, which answers with the problem."""

    def __init__(self, app: ASGIApp, *, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.max_bytes
        counted = counted_receive(receive, limit, lambda: BodyTooLarge(limit))
        first = True

        async def receive_limited() -> Message:
            nonlocal first
            if not _reads_body(scope.get("route")):
                return await receive()
            if first:
                first = False
                if declared_over(Headers(scope=scope), limit):
                    raise BodyTooLarge(limit)
            return await counted()

        await self.app(scope, receive_limited, send)


class _Object(dict[str, Any]):
    """A JSON object as :func:`refuse_duplicate_keys` parses it: ``repeated`` holds each key
    it names more than once, with how many times, in the order the body first names them
    (set only on such an object; a slot, as an attribute in a ``__dict__`` of every object
    would double the parse's time)."""

    __slots__ = ("repeated",)
    repeated: list[tuple[str, int]]


_Path = tuple[str | int, ...]


def _members(path: _Path, node: Any) -> Iterator[tuple[_Path, Any, int]]:
    """``node``'s members in the body's order as (path, value, 0), each key it names more
    than once preceded by (path, None, the times it is named)."""
    if isinstance(node, _Object):
        repeated = dict(getattr(node, "repeated", ()))
        for key, value in node.items():
            if key in repeated:
                yield (*path, key), None, repeated[key]
            yield (*path, key), value, 0
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield (*path, i), value, 0


def _duplicate_keys(doc: Any, limit: int) -> list[tuple[_Path, int]]:
    """The location (keys and list indices from the top) of the first ``limit`` keys that
    ``doc``'s objects name more than once, with how many times, in the order the body first
    names them; the walk stops at the ``limit``-th."""
    found: list[tuple[_Path, int]] = []
    # a stack of iterators, not recursion: the document may be nested as deep as json.loads
    # allows; each is advanced only as far as the walk gets
    stack = [_members((), doc)]
    while stack:
        member = next(stack[-1], None)
        if member is None:
            stack.pop()
            continue
        path, value, times = member
        if times:
            found.append((path, times))
            if len(found) == limit:
                break
        elif isinstance(value, dict | list):
            stack.append(_members(path, value))
    return found


def _is_json(content_type: str | None) -> bool:
    """Whether FastAPI parses a body of this Content-Type as JSON (``application/json`` or
    ``application/*+json``, parameters allowed)."""
    if not content_type:
        return False
    message = email.message.Message()
    message["content-type"] = content_type
    subtype = message.get_content_subtype()
    return message.get_content_maintype() == "application" and (
        subtype == "json" or subtype.endswith("+json")
    )


def _refused_body(error: dict[str, Any]) -> ApiError:
    """A body refused as a whole: the 422 validation problem of ``error`` (on ``body``)."""
    return ApiError(
        422, f"body: {error['message']}", type=TYPE_BASE + "validation", errors=[error]
    )


async def refuse_duplicate_keys(request: Request) -> None:
    """A dependency of every route: a JSON request body that names a key twice in one object
    (``{"mrn": "A1", "mrn": "B2"}``, which JSON parsers read as the last value, silently) is a
    422 on each such key, located as pydantic locates a field (``body``, ``mrn``); the first
    :data:`app.imu.io.MAX_COLUMN_PROBLEMS` (20) of them, in the body's order, then one error on
    ``body`` counting the rest, so the answer stays small whatever the body holds. A body this
    (recursive) parse cannot follow is refused as nested too deeply, as FastAPI's own parse
    is: in the stack it runs in it gives up a few frames earlier than FastAPI's. Routes that
    read their body themselves (uploads) or take a form are left alone."""
    route = request.scope.get("route")
    if not (
        isinstance(route, APIRoute)
        and route.body_field is not None
        and not isinstance(route.body_field.field_info, params.Form)
        and _is_json(request.headers.get("content-type"))
    ):
        return
    body = await request.body()  # read and parsed by FastAPI before any dependency runs
    repeated = 0  # keys named more than once, counted once in each object

    def pairs(items: list[tuple[str, Any]]) -> _Object:
        nonlocal repeated
        obj = _Object(items)
        if len(obj) < len(items):
            counts = dict.fromkeys(obj, 0)  # in the order the object first names them
            for key, _ in items:
                counts[key] += 1
            obj.repeated = [(k, n) for k, n in counts.items() if n > 1]
            repeated += len(obj.repeated)
        return obj

    try:
        doc = json.loads(body, object_pairs_hook=pairs) if body else None
    except ValueError:  # refused before (malformed, undecodable)
        return
    except RecursionError:  # FastAPI's parse got through, a few frames higher up the stack
        raise _refused_body(_too_deep_body(body)) from None
    if not repeated:
        return
    from app.imu.io import MAX_COLUMN_PROBLEMS  # numpy and pyarrow: only on this error path

    errors: list[dict[str, Any]] = [
        {
            "type": "duplicate_key",
            "loc": ("body", *path),
            "msg": f"duplicate key: named {n} times in one object (a key may appear once)",
            "input": None,
        }
        for path, n in _duplicate_keys(doc, MAX_COLUMN_PROBLEMS)
    ]
    if repeated > MAX_COLUMN_PROBLEMS:
        errors.append(
            {
                "type": "duplicate_key",
                "loc": ("body",),
                "msg": f"and {repeated - MAX_COLUMN_PROBLEMS} more duplicate keys (the first "
                f"{MAX_COLUMN_PROBLEMS} of {repeated} are listed)",
                "input": None,
            }
        )
    raise RequestValidationError(errors, body=doc)


def _unparsed_body(exc: RequestValidationError) -> bool:
    """Whether a JSON route was sent a body it did not parse as JSON (its Content-Type is not
    JSON): the body's model was handed the raw bytes."""
    return any(
        tuple(err.get("loc", ())) == ("body",) and isinstance(err.get("input"), bytes | bytearray)
        for err in exc.errors()
    )


def _validation_errors(exc: RequestValidationError) -> list[dict[str, Any]]:
    out = []
    for err in exc.errors():
        loc_raw = tuple(err.get("loc", ()))
        if (err.get("type") == "json_invalid" and len(loc_raw) == 2 and loc_raw[0] == "body"
                and isinstance(loc_raw[1], int)):
            out.append(_malformed_json(err, exc.body))
            continue
        loc = [str(p) for p in loc_raw]
        where = loc[0] if loc else None
        path = loc[1:] if where in ("body", "query", "path", "header", "cookie", "form") else loc
        out.append(
            {
                "message": err.get("msg", "invalid"),
                "field": ".".join(path) or where,
                "source": where,
                "row": None,
                "column": None,
            }
        )
    return out


def install(app: FastAPI, *, retry_after_s: int) -> None:
    @app.exception_handler(ApiError)
    async def _api_problem(request: Request, exc: ApiError) -> JSONResponse:
        return error_response(
            request,
            status=exc.status,
            detail=exc.detail,
            title=exc.title,
            type=exc.type,
            errors=exc.errors,
            headers=exc.headers,
            issue_code=getattr(exc, "issue_code", None),
        )

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        cause = exc.__cause__
        if isinstance(cause, UnicodeDecodeError | RecursionError):
            # FastAPI answers a JSON body it cannot decode, or nested too deeply for the
            # parser, with a bare 400 "There was an error parsing the body"; it is a malformed
            # body like any other
            body = await request.body()
            error = (
                _undecodable_body(cause, body)
                if isinstance(cause, UnicodeDecodeError)
                else _too_deep_body(body)
            )
            return await _api_problem(request, _refused_body(error))
        return error_response(
            request,
            status=exc.status_code,
            detail=str(exc.detail),
            headers=getattr(exc, "headers", None),
            errors=[exc.error] if isinstance(exc, BodyTooLarge) else None,
        )

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        if _unparsed_body(exc):
            # FastAPI parses a body as JSON only when it is sent as JSON; any other (or no)
            # Content-Type leaves the route's model the raw bytes
            media = (request.headers.get("content-type") or "").split(";")[0].strip()
            detail = (f"Content-Type {media or '(none)'!r} is not accepted; send the body as "
                      f"application/json")
            return error_response(
                request,
                status=415,
                detail=detail,
                errors=[{"message": "unsupported media type", "field": "Content-Type"}],
            )
        errors = _validation_errors(exc)
        detail = "; ".join(f"{e['field']}: {e['message']}" for e in errors) or "invalid request"
        return error_response(
            request,
            status=422,
            detail=detail,
            type=TYPE_BASE + "validation",
            errors=errors,
        )

    @app.exception_handler(InputError)
    async def _input(request: Request, exc: InputError) -> JSONResponse:
        return error_response(
            request,
            status=exc.status_hint if 400 <= exc.status_hint < 500 else 422,
            detail=str(exc),
            type=TYPE_BASE + "invalid-input",
            errors=exc.to_dict()["problems"],
        )

    @app.exception_handler(sqlalchemy.exc.DataError)
    async def _bad_value(request: Request, exc: sqlalchemy.exc.DataError) -> JSONResponse:
        # a value the database refuses (out of range, an invalid byte): the request's fault
        log.warning("database refused a value: %s", type(exc.orig).__name__)
        # a read's values come from the query string (a search term, a date), a write's from
        # its body; the database does not say which column it refused
        source = "query" if request.method in ("GET", "HEAD") else "body"
        return error_response(
            request,
            status=422,
            detail="a value of the request cannot be stored or searched (out of range or "
            "an invalid character)",
            type=TYPE_BASE + "validation",
            errors=[{"message": "value refused by the database", "field": None,
                     "source": source, "row": None, "column": None}],
        )

    @app.exception_handler(sqlalchemy.exc.OperationalError)
    @app.exception_handler(sqlalchemy.exc.InterfaceError)
    @app.exception_handler(sqlalchemy.exc.TimeoutError)
    async def _db_down(request: Request, exc: Exception) -> JSONResponse:
        log.warning("database unavailable: %s", type(exc).__name__)
        return error_response(
            request,
            status=503,
            detail="the database is unavailable; retry later",
            type=TYPE_BASE + "unavailable",
            headers={"Retry-After": str(retry_after_s)},
        )

    @app.exception_handler(kombu.exceptions.OperationalError)
    @app.exception_handler(redis.exceptions.ConnectionError)
    async def _broker_down(request: Request, exc: Exception) -> JSONResponse:
        log.warning("broker unavailable: %s", type(exc).__name__)
        return error_response(
            request,
            status=503,
            detail="the job queue is unavailable; retry later",
            type=TYPE_BASE + "unavailable",
            headers={"Retry-After": str(retry_after_s)},
        )

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return error_response(
            request,
            status=500,
            detail="internal error; it has been logged",
        )
