"""Patients and what hangs off them: AFOs, devices, sessions, trends, what-if requests."""

from __future__ import annotations

import uuid
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request, status
from pydantic import AfterValidator

from app.api import service
from app.api.deps import CurrentUser, OriginDep, SessionDep, SettingsDep
from app.api.reads import ApiRead, PageDep, page
from app.api.results import latest_session, trend_point
from app.db import repository as repo
from app.schemas.common import Page, reject_control_characters
from app.schemas.domain import (
    AfoCreate,
    AfoRead,
    DeviceCreate,
    DeviceCreated,
    DeviceRead,
    PatientCreate,
    PatientListItem,
    PatientRead,
    PatientUpdate,
    SessionListItem,
    SessionRead,
    WhatifCreate,
    WhatifCreated,
)

router = APIRouter(prefix="/api/v1/patients", tags=["patients"])


@router.post("", status_code=status.HTTP_201_CREATED, response_model=PatientRead)
def create_patient(
    data: PatientCreate, db: SessionDep, user: CurrentUser, origin: OriginDep
) -> Any:
    return service.create_patient(db=db, principal=user, origin=origin, data=data)


@router.get("", response_model=Page[PatientListItem])
def list_patients(
    ctx: ApiRead,
    query: PageDep,
    q: Annotated[
        str | None,
        Query(max_length=100, description="MRN or name contains"),
        AfterValidator(lambda v: v if v is None else reject_control_characters(v)),
    ] = None,
) -> Any:
    """Patients of the caller's organisation, by name; each with ``latest_session`` (the newest
    session's analysis status and headline figures, or null), in two queries per page."""
    rows, total = repo.list_patients(
        db=ctx.db, principal=ctx.principal, q=q, limit=query.limit, offset=query.offset
    )
    latest = repo.latest_sessions(
        db=ctx.db, principal=ctx.principal, patient_ids=[r.id for r in rows]
    )
    ctx.audit("PatientList")
    items = [
        {
            **PatientRead.model_validate(r).model_dump(),
            "latest_session": latest_session(*latest[r.id]) if r.id in latest else None,
        }
        for r in rows
    ]
    return page(PatientListItem, items, total=total, query=query)


@router.get("/{patient_id}", response_model=PatientRead)
def get_patient(patient_id: uuid.UUID, ctx: ApiRead) -> Any:
    return ctx.patient(patient_id, audit_as="Patient")


@router.patch("/{patient_id}", response_model=PatientRead)
def update_patient(
    patient_id: uuid.UUID,
    data: PatientUpdate,
    db: SessionDep,
    user: CurrentUser,
    origin: OriginDep,
) -> Any:
    return service.update_patient(
        db=db, principal=user, origin=origin, patient_id=patient_id, data=data
    )


@router.post("/{patient_id}/afos", status_code=status.HTTP_201_CREATED, response_model=AfoRead)
def create_afo(
    patient_id: uuid.UUID, data: AfoCreate, db: SessionDep, user: CurrentUser, origin: OriginDep
) -> Any:
    return service.create_afo(
        db=db, principal=user, origin=origin, patient_id=patient_id, data=data
    )


@router.get("/{patient_id}/afos", response_model=list[AfoRead])
def list_afos(patient_id: uuid.UUID, ctx: ApiRead) -> Any:
    patient = ctx.patient(patient_id, audit_as="AfoList")
    return repo.list_afos(db=ctx.db, principal=ctx.principal, patient_id=patient.id)


@router.post(
    "/{patient_id}/devices", status_code=status.HTTP_201_CREATED, response_model=DeviceCreated
)
def create_device(
    patient_id: uuid.UUID,
    data: DeviceCreate,
    db: SessionDep,
    user: CurrentUser,
    origin: OriginDep,
) -> Any:
    """Register an IMU for the patient's AFO. The bearer ``token`` is returned only here."""
    device, token = service.create_device(
        db=db, principal=user, origin=origin, patient_id=patient_id, data=data
    )
    return DeviceCreated(**DeviceRead.model_validate(device).model_dump(), token=token)


@router.get("/{patient_id}/devices", response_model=list[DeviceRead])
def list_devices(patient_id: uuid.UUID, ctx: ApiRead) -> Any:
    patient = ctx.patient(patient_id, audit_as="DeviceList")
    return repo.list_devices(db=ctx.db, principal=ctx.principal, patient_id=patient.id)


@router.get("/{patient_id}/sessions", response_model=Page[SessionListItem])
def list_sessions(patient_id: uuid.UUID, ctx: ApiRead, query: PageDep) -> Any:
    """The patient's sessions, newest upload first, each with its latest analysis's state and
    whether its results (its newest succeeded analysis) are of another body or AFO side than
    the record now gives."""
    patient = ctx.patient(patient_id, audit_as="SessionList")
    rows, total = repo.list_sessions(
        db=ctx.db,
        principal=ctx.principal,
        patient_id=patient.id,
        limit=query.limit,
        offset=query.offset,
    )
    items = [{**SessionRead.model_validate(session).model_dump(), "latest_analysis": latest,
              "analysed_for_another_body": (
                  service.analysed_for_another_body(done, patient) if done else None)}
             for session, latest, done in rows]
    return page(SessionListItem, items, total=total, query=query)


@router.get("/{patient_id}/trends")
def trends(patient_id: uuid.UUID, ctx: ApiRead) -> dict[str, Any]:
    """Per analysed session, oldest first: date, symmetry indices, walking speed, step lengths
    and swing times (session means and SDs of the latest succeeded analysis)."""
    patient = ctx.patient(patient_id, audit_as="Trends")
    rows = repo.patient_summaries(db=ctx.db, principal=ctx.principal, patient_id=patient.id)
    return {
        "patient_id": str(patient.id),
        "sessions": [trend_point(session=s, summary=m) for s, m in rows],
    }


@router.post(
    "/{patient_id}/whatif", status_code=status.HTTP_202_ACCEPTED, response_model=WhatifCreated
)
def create_whatif(
    patient_id: uuid.UUID,
    data: WhatifCreate,
    request: Request,
    db: SessionDep,
    settings: SettingsDep,
    user: CurrentUser,
    origin: OriginDep,
) -> Any:
    """Queue an AFO-stiffness sweep; poll ``GET /api/v1/analyses/{id}``, then read
    ``GET /api/v1/whatif/{id}``."""
    analysis = service.create_whatif(
        db=db,
        dispatcher=request.app.state.dispatcher,
        settings=settings,
        principal=user,
        origin=origin,
        patient_id=patient_id,
        data=data,
    )
    return WhatifCreated(analysis_id=analysis.id, status=analysis.status,
                         lumped_parameters_source=analysis.parameters["lumped_parameters_source"])
