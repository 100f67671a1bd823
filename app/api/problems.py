"""RFC 9457 problem details (``application/problem+json``) for every error the API returns.

Each body has ``type``, ``title``, ``status``, ``detail`` and, where the problem is in the
request, ``errors``: a list of ``{message, field, row, column, source}`` naming where it is.
Unexpected exceptions become a 500 problem without a stack trace; database and broker outages
become 503 with ``Retry-After``.

Under ``/fhir/`` the same errors (same status, same headers) are FHIR ``OperationOutcome``
resources (``application/fhir+json``) instead, rendered by :func:`app.fhir.outcome_response`.
"""

from __future__ import annotations

import logging
from typing import Any

import kombu.exceptions
import redis.exceptions
import sqlalchemy.exc
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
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


def _malformed_json(err: dict[str, Any], doc: Any) -> dict[str, Any]:
    """FastAPI's ``json_invalid`` error (``loc`` ``("body", <character offset>)``, the
    decoder's reason in ``ctx.error``) as a problem on the field ``body``: "malformed JSON at
    character 8: Expecting value" (0-based, as Python's json module counts; with the line and
    column when the body has more than one line)."""
    pos = err["loc"][1]
    reason = str((err.get("ctx") or {}).get("error") or "not valid JSON")
    message = f"malformed JSON at character {pos}: {reason}"
    if isinstance(doc, str) and "\n" in doc[:pos]:
        line = doc.count("\n", 0, pos) + 1
        column = pos - doc.rfind("\n", 0, pos)
        message += f" (line {line}, column {column})"
    return {"message": message, "field": "body", "source": "body", "row": None, "column": None}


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
