"""What every read route does the same way: find the caller's row (filtered by organisation in
:mod:`app.db.repository`) or answer 404, write the audit entry of the read, and shape a page.

``ReadContext`` bundles the database session, the caller and the request origin (one
dependency instead of three in each route): ``ctx.found(row, "session")``,
``ctx.patient(patient_id, audit_as="Trends")``, ``ctx.audit("Analysis", resource_id=...,
patient_id=...)``; :func:`page` builds the ``{items, total, limit, offset}`` answer.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Annotated, Any, TypeVar

from fastapi import Depends, Query, Request
from pydantic import BaseModel
from sqlalchemy.orm import Session

from app.api import service
from app.api.deps import (
    AUTOCOMMIT,
    check_reader,
    get_principal,
    origin_of,
    request_session,
)
from app.db import repository as repo
from app.db.models import Patient
from app.schemas.common import Page
from app.security import audit
from app.security.audit import RequestOrigin
from app.security.principal import SCOPE_API_READ, SCOPE_FHIR_READ, Principal

T = TypeVar("T")
M = TypeVar("M", bound=BaseModel)
P = TypeVar("P", bound=repo.PatientModel)


@dataclass(frozen=True)
class PageQuery:
    limit: int
    offset: int


MAX_OFFSET = 1_000_000_000
"""Largest page offset (bounded so it fits the database's 64-bit integers)."""


async def page_query(
    limit: Annotated[int, Query(ge=1, le=200)] = 50,
    offset: Annotated[int, Query(ge=0, le=MAX_OFFSET)] = 0,
) -> PageQuery:
    return PageQuery(limit=limit, offset=offset)


PageDep = Annotated[PageQuery, Depends(page_query)]


def page(model: type[M], rows: Sequence[Any], *, total: int, query: PageQuery) -> Page[M]:
    """One page of ``rows`` (ORM rows or dicts) as ``model`` items."""
    # a generic parametrised at run time (pydantic builds Page[model]); mypy reads ``model``
    # as a variable, not a type
    return Page[model](  # type: ignore[valid-type]
        items=[model.model_validate(r) for r in rows],
        total=total,
        limit=query.limit,
        offset=query.offset,
    )


@dataclass(frozen=True)
class ReadContext:
    db: Session
    principal: Principal
    origin: RequestOrigin

    def audit(
        self,
        resource_type: str,
        *,
        resource_id: uuid.UUID | str | None = None,
        patient_id: uuid.UUID | None = None,
    ) -> None:
        service.audit_read(
            db=self.db,
            principal=self.principal,
            origin=self.origin,
            resource_type=resource_type,
            resource_id=resource_id,
            patient_id=patient_id,
        )

    def found(self, row: T | None, what: str) -> T:
        """``row`` (already filtered by the caller's organisation), or 404 naming ``what``."""
        if row is None:
            raise service.not_found(what)
        return row

    def get(self, lookup: Callable[..., T | None], what: str, **key: Any) -> T:
        """``lookup(db=, principal=, **key)`` from :mod:`app.db.repository`, or 404."""
        return self.found(lookup(db=self.db, principal=self.principal, **key), what)

    def get_audited(
        self, model: type[P], row_id: uuid.UUID, what: str, *, audit_as: str, own: bool
    ) -> P:
        """The caller's row of ``model`` with ``row_id`` or 404, its read audited as
        ``audit_as`` about the row's patient (``resource_id`` the row itself when ``own``),
        in one statement on PostgreSQL (:func:`app.db.repository.get_audited`)."""
        event = audit.entry(
            principal=self.principal, origin=self.origin, action="read", resource_type=audit_as
        )
        row = repo.get_audited(
            db=self.db, principal=self.principal, model=model, row_id=row_id, event=event,
            resource_is_row=own,
        )  # fmt: skip
        if row is not None and not self.db.info.get(AUTOCOMMIT):
            self.db.commit()  # as service.audit_read: the entry is committed before the answer
        return self.found(row, what)

    def patient(self, patient_id: uuid.UUID, *, audit_as: str | None = None) -> Patient:
        """The caller's patient or 404; with ``audit_as``, the read of that resource type about
        this patient is audited (``resource_id`` is the patient for ``Patient`` reads)."""
        if audit_as is None:
            return self.get(repo.get_patient, "patient", patient_id=patient_id)
        own = audit_as in ("Patient", "fhir:Patient")
        return self.get_audited(Patient, patient_id, "patient", audit_as=audit_as, own=own)


def _context(scope: str) -> Callable[[Request], Iterator[ReadContext]]:
    """One dependency for a read: the session, the caller (who must read with ``scope``) and
    the origin. FastAPI solves each dependency of a route separately, and runs each plain
    ``def`` one on a thread; this is one hand-over to a thread to enter (the caller's lookup
    is a database round trip) and one to leave, with the same checks as
    :data:`~app.api.deps.SessionDep` + :data:`~app.api.deps.ApiReader` +
    :data:`~app.api.deps.OriginDep`."""

    def dependency(request: Request) -> Iterator[ReadContext]:
        with request_session(request) as db:
            principal = get_principal(request, db, request.app.state.settings)
            yield ReadContext(
                db=db, principal=check_reader(principal, scope), origin=origin_of(request)
            )

    return dependency


ApiRead = Annotated[ReadContext, Depends(_context(SCOPE_API_READ))]
"""A clinician, or an EHR client with ``api.read``."""
FhirRead = Annotated[ReadContext, Depends(_context(SCOPE_FHIR_READ))]
"""A clinician, or an EHR client with ``fhir.read``."""
