"""Patients and what hangs off them: AFOs, devices, sessions, trends, what-if requests."""

from __future__ import annotations

import uuid
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request, status

from app.api import service
from app.api.deps import (
    ApiReader,
    CurrentUser,
    OriginDep,
    SessionDep,
    SettingsDep,
)
from app.api.results import trend_point
from app.db import repository as repo
from app.schemas.common import Page
from app.schemas.domain import (
    AfoCreate,
    AfoRead,
    AnalysisCreated,
    DeviceCreate,
    DeviceCreated,
    DeviceRead,
    PatientCreate,
    PatientRead,
    PatientUpdate,
    SessionRead,
    WhatifCreate,
)

router = APIRouter(prefix="/api/v1/patients", tags=["patients"])

Limit = Annotated[int, Query(ge=1, le=200)]
Offset = Annotated[int, Query(ge=0)]


@router.post("", status_code=status.HTTP_201_CREATED, response_model=PatientRead)
def create_patient(
    data: PatientCreate, db: SessionDep, user: CurrentUser, origin: OriginDep
) -> Any:
    return service.create_patient(db=db, principal=user, origin=origin, data=data)


@router.get("", response_model=Page[PatientRead])
def list_patients(
    db: SessionDep,
    reader: ApiReader,
    origin: OriginDep,
    q: Annotated[str | None, Query(max_length=100, description="MRN or name contains")] = None,
    limit: Limit = 50,
    offset: Offset = 0,
) -> Any:
    rows, total = repo.list_patients(db=db, principal=reader, q=q, limit=limit, offset=offset)
    service.audit_read(
        db=db,
        principal=reader,
        origin=origin,
        resource_type="PatientList",
        resource_id=None,
        patient_id=None,
    )
    return Page[PatientRead](
        items=[PatientRead.model_validate(r) for r in rows],
        total=total,
        limit=limit,
        offset=offset,
    )


@router.get("/{patient_id}", response_model=PatientRead)
def get_patient(patient_id: uuid.UUID, db: SessionDep, reader: ApiReader, origin: OriginDep) -> Any:
    patient = service.get_patient_or_404(db=db, principal=reader, patient_id=patient_id)
    service.audit_read(
        db=db,
        principal=reader,
        origin=origin,
        resource_type="Patient",
        resource_id=patient.id,
        patient_id=patient.id,
    )
    return patient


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
def list_afos(patient_id: uuid.UUID, db: SessionDep, reader: ApiReader, origin: OriginDep) -> Any:
    patient = service.get_patient_or_404(db=db, principal=reader, patient_id=patient_id)
    rows = repo.list_afos(db=db, principal=reader, patient_id=patient.id)
    service.audit_read(
        db=db,
        principal=reader,
        origin=origin,
        resource_type="AfoList",
        resource_id=None,
        patient_id=patient.id,
    )
    return rows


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
def list_devices(
    patient_id: uuid.UUID, db: SessionDep, reader: ApiReader, origin: OriginDep
) -> Any:
    patient = service.get_patient_or_404(db=db, principal=reader, patient_id=patient_id)
    rows = repo.list_devices(db=db, principal=reader, patient_id=patient.id)
    service.audit_read(
        db=db,
        principal=reader,
        origin=origin,
        resource_type="DeviceList",
        resource_id=None,
        patient_id=patient.id,
    )
    return rows


@router.get("/{patient_id}/sessions", response_model=Page[SessionRead])
def list_sessions(
    patient_id: uuid.UUID,
    db: SessionDep,
    reader: ApiReader,
    origin: OriginDep,
    limit: Limit = 50,
    offset: Offset = 0,
) -> Any:
    patient = service.get_patient_or_404(db=db, principal=reader, patient_id=patient_id)
    rows, total = repo.list_sessions(
        db=db, principal=reader, patient_id=patient.id, limit=limit, offset=offset
    )
    service.audit_read(
        db=db,
        principal=reader,
        origin=origin,
        resource_type="SessionList",
        resource_id=None,
        patient_id=patient.id,
    )
    return Page[SessionRead](
        items=[SessionRead.model_validate(r) for r in rows],
        total=total,
        limit=limit,
        offset=offset,
    )


@router.get("/{patient_id}/trends")
def trends(
    patient_id: uuid.UUID, db: SessionDep, reader: ApiReader, origin: OriginDep
) -> dict[str, Any]:
    """Per analysed session, oldest first: date, symmetry indices, walking speed, step lengths
    and swing times (session means and SDs of the latest succeeded analysis)."""
    patient = service.get_patient_or_404(db=db, principal=reader, patient_id=patient_id)
    rows = repo.patient_summaries(db=db, principal=reader, patient_id=patient.id)
    service.audit_read(
        db=db,
        principal=reader,
        origin=origin,
        resource_type="Trends",
        resource_id=None,
        patient_id=patient.id,
    )
    return {
        "patient_id": str(patient.id),
        "sessions": [trend_point(session=s, summary=m) for s, m in rows],
    }


@router.post(
    "/{patient_id}/whatif", status_code=status.HTTP_202_ACCEPTED, response_model=AnalysisCreated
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
    return AnalysisCreated(analysis_id=analysis.id, status=analysis.status)
