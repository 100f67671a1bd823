"""The audit log: one row per read or write of patient data (who, what, when, from where).

Rows are added to the caller's database session, so a write and its audit entry commit (or roll
back) together; reads commit their entry before the response is sent.
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass

from sqlalchemy.orm import Session

from app.db.models import AuditEvent
from app.security.principal import Principal


@dataclass(frozen=True)
class RequestOrigin:
    client_ip: str | None
    route: str | None


def entry(
    *,
    principal: Principal | None,
    origin: RequestOrigin | None,
    action: str,
    resource_type: str,
    resource_id: uuid.UUID | str | None = None,
    patient_id: uuid.UUID | None = None,
) -> AuditEvent:
    """The audit row (not added to a session)."""
    return AuditEvent(
        organisation_id=principal.organisation_id if principal else None,
        actor_kind=principal.kind if principal else "anonymous",
        actor_id=str(principal.id) if principal else None,
        action=action,
        resource_type=resource_type,
        resource_id=str(resource_id) if resource_id is not None else None,
        patient_id=patient_id,
        client_ip=origin.client_ip if origin else None,
        route=origin.route if origin else None,
    )


def record(
    *,
    db: Session,
    principal: Principal | None,
    origin: RequestOrigin | None,
    action: str,
    resource_type: str,
    resource_id: uuid.UUID | str | None = None,
    patient_id: uuid.UUID | None = None,
) -> None:
    db.add(
        entry(
            principal=principal,
            origin=origin,
            action=action,
            resource_type=resource_type,
            resource_id=resource_id,
            patient_id=patient_id,
        )
    )
