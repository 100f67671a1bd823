"""``POST /api/v1/auth/token`` (OAuth2 password and client-credentials grants) and ``/me``."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Form, Request

from app.api import service
from app.api.deps import OptionalPrincipal, SessionDep, SettingsDep
from app.api.problems import ApiError
from app.db import repository as repo
from app.schemas.domain import MeRead, OrganisationRead, TokenResponse

router = APIRouter(prefix="/api/v1", tags=["auth"])


@router.post("/auth/token", response_model=TokenResponse)
def token(
    request: Request,
    db: SessionDep,
    settings: SettingsDep,
    grant_type: Annotated[str, Form()] = "password",
    username: Annotated[str | None, Form()] = None,
    password: Annotated[str | None, Form()] = None,
    client_id: Annotated[str | None, Form()] = None,
    client_secret: Annotated[str | None, Form()] = None,
    scope: Annotated[str | None, Form()] = None,
) -> TokenResponse:
    """OAuth2 token endpoint. ``grant_type=password`` (``username`` = e-mail) for clinicians
    and administrators; ``grant_type=client_credentials`` for EHR clients (read-only scopes
    ``api.read`` and ``fhir.read``)."""
    request.app.state.rate_limiter.login(
        client_ip=request.client.host if request.client else None,
        account=(username if grant_type == "password" else client_id) or "",
    )
    if grant_type == "password":
        missing = [n for n, v in (("username", username), ("password", password)) if not v]
        if missing:
            raise ApiError(
                422,
                f"missing form fields: {', '.join(missing)}",
                errors=[{"message": "required", "field": n} for n in missing],
            )
        access, scopes = service.password_token(
            db=db, settings=settings, username=username or "", password=password or ""
        )
    elif grant_type == "client_credentials":
        missing = [
            n for n, v in (("client_id", client_id), ("client_secret", client_secret)) if not v
        ]
        if missing:
            raise ApiError(
                422,
                f"missing form fields: {', '.join(missing)}",
                errors=[{"message": "required", "field": n} for n in missing],
            )
        access, scopes = service.client_token(
            db=db,
            settings=settings,
            client_id=client_id or "",
            client_secret=client_secret or "",
            scope=scope,
        )
    else:
        raise ApiError(
            400,
            f"unsupported grant_type {grant_type!r}; use password or client_credentials",
            errors=[{"message": "unsupported", "field": "grant_type"}],
        )
    return TokenResponse(access_token=access, expires_in=settings.access_token_ttl_s, scope=scopes)


@router.get("/me", response_model=MeRead)
def me(principal: OptionalPrincipal, db: SessionDep) -> MeRead:
    """Who the bearer token belongs to (users and EHR clients)."""
    if principal is None:
        raise ApiError(401, "missing bearer token", headers={"WWW-Authenticate": "Bearer"})
    if principal.kind not in ("user", "client"):
        raise ApiError(403, "this route is for users and clients")
    org = repo.get_organisation(db=db, id=principal.organisation_id)
    assert org is not None
    if principal.kind == "user":
        user = repo.get_user(db=db, user_id=principal.id)
        assert user is not None
        return MeRead(
            kind="user",
            id=user.id,
            email=user.email,
            role=user.role,
            organisation=OrganisationRead.model_validate(org),
        )
    client = repo.get_api_client(db=db, id=principal.id)
    assert client is not None
    return MeRead(
        kind="client",
        id=client.id,
        name=client.name,
        scopes=sorted(principal.scopes),
        organisation=OrganisationRead.model_validate(org),
    )
