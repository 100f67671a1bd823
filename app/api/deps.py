"""``Annotated`` dependencies so routes read as plain functions: the database session, the
settings, and who is calling (anonymous callers get 401; callers of the wrong kind 403).

The dependencies that do no I/O are ``async def``: FastAPI runs them on the event loop, where a
plain ``def`` dependency would be one more hand-over to a thread and back (under load each
hand-over waits for a CPU, like a database round trip). Those that may block (the database
session, the caller's lookup) stay ``def``.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Annotated

from fastapi import Depends, Request
from sqlalchemy.orm import Session, sessionmaker

from app.api.problems import ApiError
from app.db import repository as repo
from app.security.audit import RequestOrigin
from app.security.passwords import token_digest
from app.security.principal import SCOPE_API_READ, SCOPE_FHIR_READ, Principal
from app.security.tokens import decode_token
from app.settings import Settings
from app.storage import Storage

DEVICE_TOKEN_PREFIX = "afod_"


async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


async def get_storage(request: Request) -> Storage:
    return request.app.state.storage


READ_METHODS = frozenset({"GET", "HEAD"})
AUTOCOMMIT = "afogait_autocommit"
"""``Session.info`` key set on the sessions of read requests (see :func:`get_db`)."""


def read_sessionmaker(request: Request) -> sessionmaker[Session]:
    """Sessions on the app's engine whose connections run in autocommit: each statement is its
    own transaction, so a read sends no BEGIN, COMMIT or ROLLBACK (one round trip each, and a
    second pool checkout, with its pre-ping, after a commit). Built once per app."""
    factory = getattr(request.app.state, "read_sessionmaker", None)
    if factory is None:
        engine = request.app.state.engine.execution_options(isolation_level="AUTOCOMMIT")
        factory = sessionmaker(engine, expire_on_commit=False, info={AUTOCOMMIT: True})
        request.app.state.read_sessionmaker = factory
    return factory


def get_db(request: Request) -> Iterator[Session]:
    """The request's database session. GET and HEAD requests only read (and write the audit
    entry of the read, one row): their session is in autocommit (:func:`read_sessionmaker`);
    every other method gets a transaction the route commits."""
    with request_session(request) as db:
        yield db


@contextmanager
def request_session(request: Request) -> Iterator[Session]:
    """:func:`get_db`'s session, rolled back (a no-op in autocommit) and closed after."""
    if request.method in READ_METHODS:
        db = read_sessionmaker(request)()
    else:
        db = request.app.state.sessionmaker()
    try:
        yield db
    finally:
        db.rollback()
        db.close()


SettingsDep = Annotated[Settings, Depends(get_settings)]
SessionDep = Annotated[Session, Depends(get_db)]
StorageDep = Annotated[Storage, Depends(get_storage)]


def _unauthorized(detail: str = "missing or invalid bearer token") -> ApiError:
    return ApiError(401, detail, headers={"WWW-Authenticate": "Bearer"})


def _forbidden(detail: str) -> ApiError:
    return ApiError(403, detail)


def get_principal(request: Request, db: SessionDep, settings: SettingsDep) -> Principal | None:
    header = request.headers.get("authorization")
    if not header:
        return None
    scheme, _, token = header.partition(" ")
    token = token.strip()
    if scheme.lower() != "bearer" or not token:
        raise _unauthorized()
    if token.startswith(DEVICE_TOKEN_PREFIX):
        rows = repo.device_by_token_hash(db=db, token_hash=token_digest(token))
        if rows is None:
            raise _unauthorized("unknown or revoked device token")
        device = rows[0]
        # held for the request: the session's identity map keeps rows only while referenced,
        # and the upload reads these three again (then without a statement)
        request.state.device_rows = rows
        return Principal(
            kind="device",
            id=device.id,
            organisation_id=device.organisation_id,
            patient_id=device.patient_id,
            afo_id=device.afo_id,
        )
    claims = decode_token(token=token, secret=settings.signing_key)
    if claims is None:
        raise _unauthorized("invalid or expired access token")
    if claims.kind == "user":
        user = repo.get_user(db=db, user_id=claims.subject_id)
        if user is None or not user.is_active or user.organisation_id != claims.organisation_id:
            raise _unauthorized("user no longer active")
        return Principal(
            kind="user", id=user.id, organisation_id=user.organisation_id, role=user.role
        )
    client = repo.get_api_client(db=db, id=claims.subject_id)
    if client is None or client.revoked_at is not None:
        raise _unauthorized("client revoked")
    return Principal(
        kind="client",
        id=client.id,
        organisation_id=client.organisation_id,
        scopes=claims.scopes & frozenset(client.scopes.split()),
    )


OptionalPrincipal = Annotated[Principal | None, Depends(get_principal)]


async def require_user(principal: OptionalPrincipal) -> Principal:
    if principal is None:
        raise _unauthorized()
    if principal.kind != "user":
        raise _forbidden("this route is for clinicians and administrators")
    return principal


async def require_admin(principal: Annotated[Principal, Depends(require_user)]) -> Principal:
    if principal.role != "admin":
        raise _forbidden("this route is for administrators")
    return principal


def check_reader(principal: Principal | None, scope: str) -> Principal:
    """``principal`` if it may read with ``scope`` (a clinician, or a client granted it)."""
    if principal is None:
        raise _unauthorized()
    if not principal.can_read(scope):
        raise _forbidden(f"needs a clinician or a client with scope {scope!r}")
    return principal


def _reader(scope: str):
    async def dependency(principal: OptionalPrincipal) -> Principal:
        return check_reader(principal, scope)

    return dependency


async def require_device(principal: OptionalPrincipal) -> Principal:
    if principal is None:
        raise _unauthorized()
    if principal.kind != "device":
        raise _forbidden("this route is for devices")
    return principal


async def get_origin(request: Request) -> RequestOrigin:
    return origin_of(request)


def origin_of(request: Request) -> RequestOrigin:
    route = request.scope.get("route")
    return RequestOrigin(
        client_ip=request.client.host if request.client else None,
        route=f"{request.method} {getattr(route, 'path', request.url.path)}",
    )


CurrentUser = Annotated[Principal, Depends(require_user)]
CurrentAdmin = Annotated[Principal, Depends(require_admin)]
ApiReader = Annotated[Principal, Depends(_reader(SCOPE_API_READ))]
FhirReader = Annotated[Principal, Depends(_reader(SCOPE_FHIR_READ))]
CurrentDevice = Annotated[Principal, Depends(require_device)]
OriginDep = Annotated[RequestOrigin, Depends(get_origin)]
