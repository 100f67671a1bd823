"""RFC 9457 problem details (``application/problem+json``) for every error the API returns.

Each body has ``type``, ``title``, ``status``, ``detail`` and, where the problem is in the
request, ``errors``: a list of ``{message, field, row, column, source}`` naming where it is.
Unexpected exceptions become a 500 problem without a stack trace; database and broker outages
become 503 with ``Retry-After``.

Under ``/fhir/`` the same errors (same status, same headers) are FHIR ``OperationOutcome``
resources (``application/fhir+json``) instead, rendered by :func:`app.fhir.outcome_response`.

A JSON request body is refused as a whole (422 on the field ``body``) when it is not JSON, not
in its encoding, nested too deeply for the parser, or (:func:`refuse_duplicate_keys`, a
dependency of every route) names a key of an object twice.
"""

from __future__ import annotations

import email.message
import json
import logging
from collections import Counter
from typing import Any

import kombu.exceptions
import redis.exceptions
import sqlalchemy.exc
from fastapi import FastAPI, Request, params
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.errors import InputError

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
    """`` (line L, column C)`` of the 0-based offset ``pos`` when ``text`` has a line break
    before it, else nothing."""
    if "\n" not in text[:pos]:
        return ""
    line = text.count("\n", 0, pos) + 1
    column = pos - text.rfind("\n", 0, pos)
    return f" (line {line}, column {column})"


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
    before = bytes(exc.object[: exc.start]).decode(exc.encoding, errors="replace")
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


class _Object(dict[str, Any]):
    """A JSON object as :func:`refuse_duplicate_keys` parses it: ``repeated`` holds each key
    it names more than once, with how many times, in the order the body first names them."""

    repeated: tuple[tuple[str, int], ...] = ()


def _duplicate_keys(doc: Any) -> list[tuple[tuple[str | int, ...], int]]:
    """The location (keys and list indices from the top) of every key that ``doc``'s objects
    name more than once, with how many times, in the order the body first names them."""
    found: list[tuple[tuple[str | int, ...], int]] = []
    # (path, a value to look into) or (path, the times its key is named): not recursive, the
    # document may be nested as deep as json.loads allows
    stack: list[tuple[tuple[str | int, ...], Any, int]] = [((), doc, 0)]
    while stack:
        path, node, times = stack.pop()
        if times:
            found.append((path, times))
            continue
        todo: list[tuple[tuple[str | int, ...], Any, int]] = []
        if isinstance(node, _Object):
            repeated = dict(node.repeated)
            for key, value in node.items():
                if key in repeated:
                    todo.append(((*path, key), None, repeated[key]))
                todo.append(((*path, key), value, 0))
        elif isinstance(node, list):
            todo = [((*path, i), value, 0) for i, value in enumerate(node)]
        stack.extend(reversed(todo))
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


async def refuse_duplicate_keys(request: Request) -> None:
    """A dependency of every route: a JSON request body that names a key twice in one object
    (``{"mrn": "A1", "mrn": "B2"}``, which JSON parsers read as the last value, silently) is a
    422 on each such key, located as pydantic locates a field (``body``, ``mrn``). Routes that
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
    repeated = False

    def pairs(items: list[tuple[str, Any]]) -> _Object:
        nonlocal repeated
        obj = _Object(items)
        if len(obj) < len(items):
            repeated = True
            obj.repeated = tuple((k, n) for k, n in Counter(k for k, _ in items).items() if n > 1)
        return obj

    try:
        doc = json.loads(body, object_pairs_hook=pairs) if body else None
    except (ValueError, RecursionError):  # refused before (malformed, undecodable)
        return
    if not repeated:
        return
    raise RequestValidationError(
        [
            {
                "type": "duplicate_key",
                "loc": ("body", *path),
                "msg": f"duplicate key: named {n} times in one object (a key may appear once)",
                "input": None,
            }
            for path, n in _duplicate_keys(doc)
        ],
        body=doc,
    )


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
            return error_response(
                request,
                status=422,
                detail=f"body: {error['message']}",
                type=TYPE_BASE + "validation",
                errors=[error],
            )
        return error_response(
            request,
            status=exc.status_code,
            detail=str(exc.detail),
            headers=getattr(exc, "headers", None),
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
