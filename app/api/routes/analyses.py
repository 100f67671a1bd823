"""Analyses, sessions, results, trajectories, what-if results and simulation jobs."""

from __future__ import annotations

import uuid
from typing import Annotated, Any

from fastapi import APIRouter, Path, Request, status
from fastapi.responses import JSONResponse

from app.api import service
from app.api.deps import CurrentUser, OriginDep, SessionDep, SettingsDep
from app.api.problems import ApiError
from app.api.reads import ApiRead, ReadContext
from app.api.results import trajectory_sides
from app.db import repository as repo
from app.db.models import Analysis
from app.schemas.domain import (
    AnalysisRead,
    ReanalysisCreated,
    SessionDetail,
    SessionRead,
    SimulateRequest,
    SimulationJobRead,
)

router = APIRouter(prefix="/api/v1", tags=["analyses"])

MAX_CYCLE_INDEX = 1_000_000
"""Largest cycle index a path may name (an hour at 100 Hz has far fewer cycles)."""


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
def get_analysis(analysis_id: uuid.UUID, ctx: ApiRead) -> Any:
    """Status (queued / running / succeeded / failed), progress 0-100, error, timings."""
    return ctx.get_audited(Analysis, analysis_id, "analysis", audit_as="Analysis", own=True)


@router.get("/sessions/{session_id}", response_model=SessionDetail)
def get_session(session_id: uuid.UUID, ctx: ApiRead) -> Any:
    """Session metadata with its latest analysis and the summary of its newest succeeded one
    (also while a re-analysis is queued or running, or after one failed)."""
    session = ctx.get(repo.get_session, "session", session_id=session_id)
    latest = repo.latest_session_analysis(db=ctx.db, principal=ctx.principal, session_id=session.id)
    done = latest if latest is None or latest.status == "succeeded" else (
        repo.latest_session_analysis(db=ctx.db, principal=ctx.principal, session_id=session.id,
                                     status="succeeded"))
    summary = None
    if done is not None:
        row = repo.session_summary(db=ctx.db, principal=ctx.principal, analysis_id=done.id)
        summary = row.summary if row else None
    patient = repo.get_patient(db=ctx.db, principal=ctx.principal, patient_id=session.patient_id)
    ctx.audit("Session", resource_id=session.id, patient_id=session.patient_id)
    return SessionDetail(
        **SessionRead.model_validate(session).model_dump(),
        latest_analysis=AnalysisRead.model_validate(latest) if latest else None,
        summary=summary,
        analysed_for_another_body=(
            service.analysed_for_another_body(done, patient) if done and patient else None),
        reanalysis_reason=service.reanalysis_reason(
            db=ctx.db, principal=ctx.principal, session=session, patient=patient,
            latest=latest) if patient else None,
    )


@router.post(
    "/sessions/{session_id}/analyses",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=ReanalysisCreated,
    responses={409: {"description": "an analysis is queued or running, or the latest one "
                     "already ran for the patient's record as it is, with this model"}},
)
def reanalyse_session(
    session_id: uuid.UUID,
    request: Request,
    db: SessionDep,
    settings: SettingsDep,
    user: CurrentUser,
    origin: OriginDep,
) -> Any:
    """Analyse a stored session again, for the patient's record as it is now (after a
    corrected stature or mass, measured segments, a changed AFO side, or a newer model):
    the same file, the same pipeline as an upload. The earlier analyses are kept; every read
    (results, trends, what-if fits, FHIR) then uses the newest succeeded one. Poll
    ``GET /api/v1/analyses/{id}``."""
    analysis, reason = service.reanalyse_session(
        db=db,
        dispatcher=request.app.state.dispatcher,
        settings=settings,
        principal=user,
        origin=origin,
        session_id=session_id,
    )
    body = ReanalysisCreated(analysis_id=analysis.id, status=analysis.status,
                             session_id=session_id, reason=reason)
    return JSONResponse(body.model_dump(mode="json"), status_code=status.HTTP_202_ACCEPTED,
                        headers={"Location": f"/api/v1/analyses/{analysis.id}"})


def _succeeded_analysis(ctx: ReadContext, session_id: uuid.UUID) -> Analysis:
    session = ctx.get(repo.get_session, "session", session_id=session_id)
    done = repo.latest_session_analysis(
        db=ctx.db, principal=ctx.principal, session_id=session.id, status="succeeded"
    )
    if done is None:
        latest = repo.latest_session_analysis(
            db=ctx.db, principal=ctx.principal, session_id=session.id
        )
        assert latest is not None
        raise _not_ready(latest)
    return done


@router.get("/sessions/{session_id}/results")
def session_results(session_id: uuid.UUID, ctx: ApiRead) -> dict[str, Any]:
    """The ``afogait analyze --json`` document of the latest succeeded analysis: ``{cycles,
    summary, session}`` (409 while it is queued or running, or when it failed)."""
    analysis = _succeeded_analysis(ctx, session_id)
    cycles = repo.cycle_results(db=ctx.db, principal=ctx.principal, analysis_id=analysis.id)
    summary = repo.session_summary(db=ctx.db, principal=ctx.principal, analysis_id=analysis.id)
    assert summary is not None
    ctx.audit("SessionResults", resource_id=session_id, patient_id=analysis.patient_id)
    return {
        "cycles": [c.result for c in cycles],
        "summary": summary.summary,
        "session": (analysis.result or {}).get("session"),
    }


@router.get("/sessions/{session_id}/cycles/{index}/trajectory")
def cycle_trajectory(
    session_id: uuid.UUID,
    index: Annotated[int, Path(ge=0, le=MAX_CYCLE_INDEX, description="0-based cycle index")],
    ctx: ApiRead,
) -> dict[str, Any]:
    """The forward-pass ``trajectory`` (``simulate`` shape) and ``anthropometry`` of one cycle,
    for the animated stick figure, with ``start_side`` (whose toe-off starts the cycle), the
    patient's ``afo_side`` and the forward pass's ``diagnostics`` as the cycle's result keeps
    them (``min_swing_toe_clearance_m``, ``heel_height_before_strike_m``; ``null`` for a cycle
    analysed before results kept them)."""
    analysis = _succeeded_analysis(ctx, session_id)
    row = repo.cycle_result(
        db=ctx.db, principal=ctx.principal, analysis_id=analysis.id, index=index
    )
    if row is None or row.trajectory is None:
        raise service.not_found(f"trajectory of cycle {index}")
    ctx.audit(
        "CycleTrajectory", resource_id=f"{session_id}/{index}", patient_id=analysis.patient_id
    )
    return {
        "session_id": str(session_id),
        "index": index,
        **row.trajectory,
        **trajectory_sides(row.trajectory, analysis),
        "diagnostics": (row.result or {}).get("diagnostics"),
    }


@router.get("/whatif/{analysis_id}")
def whatif_results(analysis_id: uuid.UUID, ctx: ApiRead) -> dict[str, Any]:
    """The ``afogait whatif --json`` document of a succeeded what-if analysis:
    ``{results, recommendation, trade_off, alternative_gaits}`` (results in ascending
    stiffness), with where its lumped parameters came from and the adaptation used."""
    analysis = ctx.get(repo.get_analysis, "analysis", analysis_id=analysis_id)
    if analysis.kind != "whatif":
        raise service.not_found("what-if analysis")
    if analysis.status != "succeeded":
        raise _not_ready(analysis)
    points = repo.whatif_predictions(db=ctx.db, principal=ctx.principal, analysis_id=analysis.id)
    ctx.audit("WhatIf", resource_id=analysis.id, patient_id=analysis.patient_id)
    result = analysis.result or {}
    return {
        "results": [p.result for p in points],
        "recommendation": result.get("recommendation"),
        # each objective's choice and whether it is decisive (null: analysed before)
        "by_objective": result.get("by_objective"),
        "trade_off": result.get("trade_off"),
        # other periodic gaits at the sweep's stiffnesses (app.analysis.whatif.alternative_gaits)
        "alternative_gaits": result.get("alternative_gaits", []),
        "cross_check": result.get("cross_check") or {
            "checked": False, "reason": "not checked: analysed before the cross-check existed"},
        "lumped_parameters_source": (analysis.parameters or {}).get("lumped_parameters_source"),
        # "session": fitted to one of the patient's sessions; "population_defaults": the
        # model's defaults (no analysed session with feasible cycles), not the patient's gait
        "lumped_parameters_basis": (
            "session" if (analysis.parameters or {}).get("lumped_parameters")
            else "population_defaults"
        ),
        "adaptation": (analysis.parameters or {}).get("adaptation", "none"),
        "calibration": (analysis.parameters or {}).get("calibration"),
        # whether the points started from it (app.analysis.whatif.calibration_used); an
        # analysis stored before the flag started from any calibration it had
        "calibration_used": result.get(
            "calibration_used", (analysis.parameters or {}).get("calibration") is not None),
    }


@router.post(
    "/simulate",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=SimulationJobRead,
    responses={
        200: {"description": "with ``initial_state``: the ``afogait simulate --json`` document"},
        429: {"description": "rate limit, or too many simulations in flight"},
    },
)
def simulate(
    data: SimulateRequest,
    request: Request,
    db: SessionDep,
    user: CurrentUser,
    settings: SettingsDep,
) -> Any:
    """The Appendix G demo. Without ``initial_state`` the periodic-state search (1 s to about
    25 s) runs on the worker: 202 with a job, polled at ``GET /api/v1/simulations/{id}``. With
    ``initial_state``: one forward pass from it (milliseconds), answered at once (200)."""
    request.app.state.rate_limiter.simulate(user_id=str(user.id))
    if data.initial_state is not None:
        return JSONResponse(service.simulate_now(data))
    job = service.create_simulation(
        db=db,
        dispatcher=request.app.state.dispatcher,
        settings=settings,
        principal=user,
        data=data,
    )
    return JSONResponse(
        SimulationJobRead.model_validate(job).model_dump(mode="json"),
        status_code=status.HTTP_202_ACCEPTED,
        headers={"Location": f"/api/v1/simulations/{job.id}"},
    )


@router.get("/simulations/{job_id}", response_model=SimulationJobRead)
def get_simulation(job_id: uuid.UUID, db: SessionDep, user: CurrentUser) -> Any:
    """A simulation job: status, progress, and the simulate document once succeeded."""
    job = repo.get_analysis(db=db, principal=user, analysis_id=job_id)
    if job is None or job.kind != "simulate":
        raise service.not_found("simulation")
    return job
