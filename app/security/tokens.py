"""Signed, expiring access tokens (JWT, HS256) for users and EHR clients."""

from __future__ import annotations

import time
import uuid
from dataclasses import dataclass

import jwt

ALGORITHM = "HS256"
ISSUER = "afogait"


@dataclass(frozen=True)
class TokenClaims:
    kind: str  # "user" | "client"
    subject_id: uuid.UUID
    organisation_id: uuid.UUID
    role: str | None
    scopes: frozenset[str]


def issue_token(*, claims: TokenClaims, secret: str, ttl_s: int, now: float | None = None) -> str:
    iat = int(now if now is not None else time.time())
    payload = {
        "iss": ISSUER,
        "sub": f"{claims.kind}:{claims.subject_id}",
        "org": str(claims.organisation_id),
        "role": claims.role,
        "scope": " ".join(sorted(claims.scopes)),
        "iat": iat,
        "exp": iat + ttl_s,
        "jti": uuid.uuid4().hex,
    }
    return jwt.encode(payload, secret, algorithm=ALGORITHM)


def decode_token(*, token: str, secret: str) -> TokenClaims | None:
    """The claims of a valid, unexpired token signed with ``secret``; None otherwise."""
    try:
        payload = jwt.decode(
            token,
            secret,
            algorithms=[ALGORITHM],
            issuer=ISSUER,
            options={"require": ["exp", "iat", "sub", "org"]},
        )
        kind, _, raw_id = str(payload["sub"]).partition(":")
        if kind not in ("user", "client"):
            return None
        return TokenClaims(
            kind=kind,
            subject_id=uuid.UUID(raw_id),
            organisation_id=uuid.UUID(payload["org"]),
            role=payload.get("role"),
            scopes=frozenset(str(payload.get("scope") or "").split()),
        )
    except (jwt.PyJWTError, ValueError, KeyError):
        return None
