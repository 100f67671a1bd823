"""Analyses, sessions, results, trajectories, what-if results and the synchronous simulate."""

from __future__ import annotations

import uuid
from typing import Any

from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool

from app.api import service
from app.api.deps import ApiReader, CurrentUser, OriginDep, SessionDep
from app.api.problems import ApiError
from app.db import repository as repo
from app.db.models import Analysis
from app.schemas.domain import AnalysisRead, SessionDetail, SessionRead, SimulateRequest
from app.security.principal import Principal

router = APIRouter(prefix="/api/v1", tags=["analyses"])


def _analysis_or_404(*, db: Any, principal: Principal, analysis_id: uuid.UUID) -> Analysis:
    analysis = repo.get_analysis(db=db, principal=principal, analysis_id=analysis_id)
    if analysis is None:
        raise service.not_found("analysis")
    return analysis


def _not_ready(analysis: Analysis) -> ApiError:
    if analysis.status == "failed":
        return ApiError(409, f"the analysis failed: {analysis.error}")
    return ApiError(
        409,
        f"the analysis is {analysis.status} ({analysis.progress:.0f} %); poll "
        f"/api/v1/analyses/{analysis.id}",
        headers={"Retry-After": "2"},
    )


@router.get("/analyses/{analysis_id}", response_model=AnalysisRead)
def get_analysis(
    analysis_id: uuid.UUID, db: SessionDep, reader: ApiReader, origin: OriginDep
) -> Any:
    """Status (queued / running / succeeded / failed), progress 0-100, error, timings."""
    analysis = _analysis_or_404(db=db, principal=reader, analysis_id=analysis_id)
    service.audit_read(
        db=db,
        principal=reader,
        origin=origin,
        resource_type="Analysis",
        resource_id=analysis.id,
        patient_id=analysis.patient_id,
    )
    return analysis


@router.get("/sessions/{session_id}", response_model=SessionDetail)
def get_session(session_id: uuid.UUID, db: SessionDep, reader: ApiReader, origin: OriginDep) -> Any:
    """Session metadata with its latest analysis and, once succeeded, the session summary."""
    session = repo.get_session(db=db, principal=reader, session_id=session_id)
    if session is None:
        raise service.not_found("session")
    latest = repo.latest_session_analysis(db=db, principal=reader, session_id=session.id)
    summary = None
    if latest is not None and latest.status == "succeeded":
        row = repo.session_summary(db=db, principal=reader, analysis_id=latest.id)
        summary = row.summary if row else None
    service.audit_read(
        db=db,
        principal=reader,
        origin=origin,
        resource_type="Session",
        resource_id=session.id,
        patient_id=session.patient_id,
    )
    return SessionDetail(
        **SessionRead.model_validate(session).model_dump(),
        latest_analysis=AnalysisRead.model_validate(latest) if latest else None,
        summary=summary,
    )


def _succeeded_analysis(*, db: Any, principal: Principal, session_id: uuid.UUID) -> Analysis:
    session = repo.get_session(db=db, principal=principal, session_id=session_id)
    if session is None:
        raise service.not_found("session")
    done = repo.latest_session_analysis(
        db=db, principal=principal, session_id=session.id, status="succeeded"
    )
    if done is None:
        latest = repo.latest_session_analysis(db=db, principal=principal, session_id=session.id)
        assert latest is not None
        raise _not_ready(latest)
    return done


@router.get("/sessions/{session_id}/results")
def session_results(
    session_id: uuid.UUID, db: SessionDep, reader: ApiReader, origin: OriginDep
) -> dict[str, Any]:
    """The ``afogait analyze --json`` document of the latest succeeded analysis: ``{cycles,
    summary, session}`` (409 while it is queued or running, or when it failed)."""
    analysis = _succeeded_analysis(db=db, principal=reader, session_id=session_id)
    cycles = repo.cycle_results(db=db, principal=reader, analysis_id=analysis.id)
    summary = repo.session_summary(db=db, principal=reader, analysis_id=analysis.id)
    assert summary is not None
    service.audit_read(
        db=db,
        principal=reader,
        origin=origin,
        resource_type="SessionResults",
        resource_id=session_id,
        patient_id=analysis.patient_id,
    )
    return {
        "cycles": [c.result for c in cycles],
        "summary": summary.summary,
        "session": (analysis.result or {}).get("session"),
    }


@router.get("/sessions/{session_id}/cycles/{index}/trajectory")
def cycle_trajectory(
    session_id: uuid.UUID, index: int, db: SessionDep, reader: ApiReader, origin: OriginDep
) -> dict[str, Any]:
    """The forward-pass ``trajectory`` (``simulate`` shape) and ``anthropometry`` of one cycle,
    for the animated stick figure."""
    analysis = _succeeded_analysis(db=db, principal=reader, session_id=session_id)
    row = repo.cycle_result(db=db, principal=reader, analysis_id=analysis.id, index=index)
    if row is None or row.trajectory is None:
        raise service.not_found(f"trajectory of cycle {index}")
    service.audit_read(
        db=db,
        principal=reader,
        origin=origin,
        resource_type="CycleTrajectory",
        resource_id=f"{session_id}/{index}",
        patient_id=analysis.patient_id,
    )
    return {"session_id": str(session_id), "index": index, **row.trajectory}


@router.get("/whatif/{analysis_id}")
def whatif_results(
    analysis_id: uuid.UUID, db: SessionDep, reader: ApiReader, origin: OriginDep
) -> dict[str, Any]:
    """The ``afogait whatif --json`` document of a succeeded what-if analysis:
    ``{results, recommendation, trade_off}`` (results in ascending stiffness)."""
    analysis = _analysis_or_404(db=db, principal=reader, analysis_id=analysis_id)
    if analysis.kind != "whatif":
        raise service.not_found("what-if analysis")
    if analysis.status != "succeeded":
        raise _not_ready(analysis)
    points = repo.whatif_predictions(db=db, principal=reader, analysis_id=analysis.id)
    service.audit_read(
        db=db,
        principal=reader,
        origin=origin,
        resource_type="WhatIf",
        resource_id=analysis.id,
        patient_id=analysis.patient_id,
    )
    result = analysis.result or {}
    return {
        "results": [p.result for p in points],
        "recommendation": result.get("recommendation"),
        "trade_off": result.get("trade_off"),
    }


@router.post("/simulate")
async def simulate(data: SimulateRequest, user: CurrentUser) -> dict[str, Any]:
    """One synchronous forward pass (the Appendix G demo): the ``afogait simulate --json``
    document."""
    from app.model.anthropometry import anthropometry_from_stature  # science side, lazily
    from app.model.cycle import simulate as run_simulation
    from app.model.parameters import LumpedParameters

    def run() -> dict[str, Any]:
        anthropometry = anthropometry_from_stature(data.stature_m, data.mass_kg, data.sex)
        params = LumpedParameters.from_dict(data.params or {})
        result = run_simulation(
            anthropometry,
            params,
            k_afo_nm_per_deg=data.k_afo_nm_per_deg,
            afo_side=data.afo_side,
            start_side=data.start_side,
            output_dt_s=data.output_dt_s,
        )
        return result.to_dict()

    return await run_in_threadpool(run)
