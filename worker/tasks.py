"""Celery tasks: thin wrappers that load rows, call :mod:`app.analysis`, and store results.

A session analysis is a chord: ``afogait.analyze_session`` parses the raw file, extracts the
cycles and solves the shared warm-start anchor, then fans out one ``afogait.analyze_cycle``
per cycle; ``afogait.aggregate_session`` summarises. A what-if sweep fans out one
``afogait.whatif_point`` per stiffness, then ``afogait.aggregate_whatif``.

Every task is idempotent (delivery is at least once): a cycle already stored is not computed or
inserted again (unique ``(analysis_id, index)``), and a finished analysis is left alone. The
analysis row carries status, progress and a lease that each task renews; the reaper in the API
process re-queues analyses whose lease expired.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
import uuid
from collections.abc import Iterator
from datetime import datetime, timedelta
from typing import Any, TypedDict

import sqlalchemy as sa
import sqlalchemy.exc
from celery import Task, chord, group
from celery.exceptions import SoftTimeLimitExceeded
from celery.signals import worker_process_init
from sqlalchemy.orm import Session

from app.db.engine import engine_for, sessionmaker_for
from app.db.models import (
    Analysis,
    CycleResult,
    GaitSession,
    SessionSummary,
    WhatifPrediction,
    utcnow,
)
from app.errors import InputError
from app.provenance import combined as combined_provenance
from app.provenance import model_version
from app.settings import get_settings
from app.storage import storage_from_settings
from worker.celery_app import celery_app

log = logging.getLogger("afogait.worker")

TRANSIENT = (sqlalchemy.exc.OperationalError, sqlalchemy.exc.InterfaceError, ConnectionError)


class _RetryOptions(TypedDict):
    autoretry_for: tuple[type[BaseException], ...]
    retry_backoff: int
    retry_backoff_max: int
    retry_jitter: bool
    max_retries: int


RETRY: _RetryOptions = {
    "autoretry_for": TRANSIENT,
    "retry_backoff": 2,
    "retry_backoff_max": 60,
    "retry_jitter": True,
    "max_retries": 5,
}


PART_OF = {
    "afogait.analyze_session": "while preparing the session",
    "afogait.analyze_cycle": "while analysing cycle {index}",
    "afogait.aggregate_session": "while summarising the cycles",
    "afogait.run_whatif": "while calibrating the what-if",
    "afogait.whatif_point": "while predicting stiffness {k_afo}",
    "afogait.aggregate_whatif": "while recommending a stiffness",
    "afogait.simulate": "while simulating",
}
"""Where in an analysis each task works (the message of a failure names it)."""


class AnalysisTask(Task):
    """The tasks' base: a task that fails for good (an error that is not an ``InputError``,
    which the tasks turn into a reason themselves, or a transient one past its retries, or the
    soft time limit where a task does not catch it) fails its analysis at once, with a reason
    a clinician can read and a reference into the worker's log, which has the traceback.
    Before, such an analysis stayed 'running' without a reason until the reaper gave up on it
    as 'worker lost' after three leases."""

    def on_failure(self, exc: BaseException, task_id: str, args: Any, kwargs: Any,
                   einfo: Any) -> None:
        if not args:
            return
        where = PART_OF.get(self.name, "while analysing")
        if self.name == "afogait.analyze_cycle" and len(args) > 1:
            where = where.format(index=args[1].get("index", "?"))
        elif self.name == "afogait.whatif_point" and len(args) > 2:
            where = where.format(k_afo=f"{float(args[2]):g} Nm/deg")
        if isinstance(exc, SoftTimeLimitExceeded):
            reason = f"the analysis exceeded the time limit {where}"
        else:
            reason = (f"an internal error stopped the analysis {where} (reference {task_id}; "
                      "the worker's log has the details)")
        log.error("analysis %s: task %s (%s) failed: %r", args[0], self.name, task_id, exc,
                  exc_info=einfo.exc_info if einfo is not None else None)
        try:
            _fail(uuid.UUID(str(args[0])), reason)
        except Exception as db_exc:  # the database is down too: the reaper's lease runs out
            log.warning("analysis %s: could not record the failure: %s", args[0], db_exc)


@contextlib.contextmanager
def _heartbeat(analysis_id: uuid.UUID) -> Iterator[None]:
    """Renew the analysis's lease every third of it while a long call runs (a periodic
    search, the anchor's solve, a calibration): the lease says the work is alive, and the
    reaper re-queues an analysis whose lease ran out. A worker that dies takes the thread with
    it, and the task time limit ends a call that hangs."""
    period = get_settings().analysis_lease_s / 3
    stop = threading.Event()

    def beat() -> None:
        while not stop.wait(period):
            try:
                _renew_running(analysis_id)
            except Exception as exc:  # a database hiccup: the next beat tries again
                log.warning("analysis %s: lease not renewed: %s", analysis_id, exc)

    thread = threading.Thread(target=beat, name=f"lease-{analysis_id}", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def _renew_running(analysis_id: uuid.UUID) -> None:
    """Extend the lease of a running analysis (of none once it finished or was re-queued)."""
    with _db() as db:
        db.execute(
            sa.update(Analysis)
            .where(Analysis.id == analysis_id, Analysis.status == "running")
            .values(lease_expires_at=_lease_end())
        )
        db.commit()


@worker_process_init.connect
def _fresh_engines(**_: Any) -> None:
    """A forked pool process must not share the parent's database connections."""
    engine_for.cache_clear()
    sessionmaker_for.cache_clear()


def _db() -> Session:
    return sessionmaker_for(get_settings().effective_database_url)()


def _lease_end() -> datetime:
    """When a lease taken or renewed now runs out."""
    return utcnow() + timedelta(seconds=get_settings().analysis_lease_s)


def _renew(analysis: Analysis) -> None:
    analysis.lease_expires_at = _lease_end()


def _fail(analysis_id: uuid.UUID, message: str) -> None:
    with _db() as db:
        analysis = db.get(Analysis, analysis_id, with_for_update=True)
        if analysis is None or analysis.status in ("succeeded", "failed"):
            return
        analysis.status = "failed"
        analysis.error = message[:4000]
        analysis.finished_at = utcnow()
        analysis.lease_expires_at = None
        db.commit()
    log.info("analysis %s failed: %s", analysis_id, message)


def _claim(analysis_id: uuid.UUID, kind: str) -> dict[str, Any] | None:
    """Mark the analysis running (one more attempt) and return what the task needs."""
    settings = get_settings()
    with _db() as db:
        analysis = db.get(Analysis, analysis_id, with_for_update=True)
        if analysis is None or analysis.kind != kind:
            log.warning("no %s analysis %s", kind, analysis_id)
            return None
        if analysis.status in ("succeeded", "failed"):
            return None
        lease = analysis.lease_expires_at
        if analysis.status == "running" and lease is not None and lease > utcnow():
            # another worker holds it: a duplicate message (the reaper re-sends analyses that
            # waited in a long queue past their lease) must not redo the anchor and the chord
            log.info("analysis %s is running elsewhere (lease until %s)", analysis_id, lease)
            return None
        if analysis.status == "queued":
            analysis.attempts += 1
        if analysis.attempts > settings.analysis_max_attempts:
            analysis.status = "failed"
            analysis.error = f"gave up after {settings.analysis_max_attempts} attempts"
            analysis.finished_at = utcnow()
            db.commit()
            return None
        analysis.status = "running"
        analysis.started_at = analysis.started_at or utcnow()
        analysis.stage = analysis.stage or "starting"
        _renew(analysis)
        info: dict[str, Any] = {
            "parameters": dict(analysis.parameters),
            "result": dict(analysis.result or {}),
            "session_id": analysis.session_id,
        }
        if analysis.session_id is not None:
            session = db.get(GaitSession, analysis.session_id)
            assert session is not None
            info.update(
                storage_key=session.storage_key,
                source_name=session.source_name,
                content_type=session.content_type,
            )
        db.commit()
    return info


def _set_progress(db: Session, analysis: Analysis | uuid.UUID, progress: float,
                  stage: str) -> None:
    """Raise progress monotonically (concurrent tasks may finish in any order), of a running
    analysis only (given as the row or its id): a part that finishes after another failed the
    analysis moves nothing. Stored to 0.1 % (a percentage, not 16.538461538461537)."""
    aid = analysis if isinstance(analysis, uuid.UUID) else analysis.id
    greatest = sa.func.greatest if db.get_bind().dialect.name == "postgresql" else sa.func.max
    db.execute(
        sa.update(Analysis)
        .where(Analysis.id == aid, Analysis.status == "running")
        .values(
            progress=greatest(Analysis.progress, round(min(max(progress, 0.0), 100.0), 1)),
            stage=stage,
            lease_expires_at=_lease_end(),
        )
    )


def _report_part_done(
    db: Session,
    aid: Any,
    part_table: type[CycleResult] | type[WhatifPrediction],
    *,
    start: float,
    span: float,
    unit: str,
) -> None:
    """After one part of a fanned-out analysis is stored: progress from the stored part count.

    Counting the stored rows (not incrementing a counter) keeps progress right when a
    redelivered task stores nothing new.
    """
    analysis = db.get(Analysis, aid)
    assert analysis is not None
    n_done = (
        db.scalar(
            sa.select(sa.func.count()).select_from(part_table).where(part_table.analysis_id == aid)
        )
        or 0
    )
    total = analysis.n_tasks or n_done or 1
    _set_progress(db, analysis, start + span * n_done / total, f"{n_done}/{total} {unit}")
    db.commit()


def finite(value: Any) -> Any:
    """A JSON-safe copy: non-finite floats (never valid JSON) become None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    return value


def _still_running(db: Session, aid: uuid.UUID) -> bool:
    """Whether the analysis is still running, read under a row lock (PostgreSQL) in the
    transaction that stores a part: a part that finishes after another one failed the
    analysis (or after the reaper re-queued it) is not stored into it."""
    analysis = db.get(Analysis, aid, with_for_update=True)
    return analysis is not None and analysis.status == "running"


def _insert_once(db: Session, row: Any) -> bool:
    """Insert ``row`` unless its unique key exists (a redelivered task); True if inserted."""
    try:
        with db.begin_nested():
            db.add(row)
        return True
    except sqlalchemy.exc.IntegrityError:
        return False


# ------------------------------------------------------------------------ session analysis
@celery_app.task(name="afogait.analyze_session", bind=True, base=AnalysisTask, **RETRY)
def analyze_session(self: Any, analysis_id: str) -> None:
    from app.analysis.session import (
        NO_GAIT_CYCLE,
        SESSION_UNREADABLE,
        prepare_session,
        solve_anchor,
    )

    aid = uuid.UUID(analysis_id)
    info = _claim(aid, "session")
    if info is None:
        return
    params = info["parameters"]
    t0 = time.perf_counter()
    try:
        raw = storage_from_settings(get_settings()).get(key=info["storage_key"])
        with _heartbeat(aid):
            prepared = prepare_session(
                raw,
                source_name=info["source_name"],
                content_type=info["content_type"],
                afo_side=params["afo_side"],
                stored=True,  # accepted at upload: read as it was accepted
            )
    except InputError as exc:
        _fail(aid, f"{SESSION_UNREADABLE}: {exc}")
        return
    cycles = prepared.cycles
    if not cycles:
        _fail(aid, NO_GAIT_CYCLE)
        return
    session_doc = prepared.to_dict()
    session_doc.pop("cycles")
    job = {
        "subject": params["subject"],
        "k_afo_nm_per_deg": params["k_afo_nm_per_deg"],
        "afo_side": params["afo_side"],
        "seed": params.get("seed", 0),
    }
    anchor = info["result"].get("anchor")
    if anchor is None:
        with _db() as db:
            analysis = db.get(Analysis, aid)
            assert analysis is not None
            analysis.n_tasks = len(cycles)
            _set_progress(db, analysis, 5.0, f"{len(cycles)} cycles: solving the anchor")
            db.commit()
        try:
            with _heartbeat(aid):
                anchor = solve_anchor(cycles, **job)
        except InputError as exc:
            _fail(aid, f"{SESSION_UNREADABLE}: {exc}")
            return
    with _db() as db:
        analysis = db.get(Analysis, aid, with_for_update=True)
        assert analysis is not None
        if analysis.status != "running":
            return
        analysis.n_tasks = len(cycles)
        analysis.result = {"session": session_doc, "anchor": anchor}
        analysis.timings = {**analysis.timings, "prepare_s": time.perf_counter() - t0}
        _set_progress(db, analysis, 10.0, f"0/{len(cycles)} cycles")
        done = set(
            db.scalars(sa.select(CycleResult.index).where(CycleResult.analysis_id == aid)).all()
        )
        db.commit()
    job["warm_start"] = anchor
    missing = [c for c in cycles if c["index"] not in done]
    callback = aggregate_session.si(analysis_id)
    if missing:
        chord(group(analyze_cycle.s(analysis_id, c, job) for c in missing))(callback)
    else:
        callback.delay()


@celery_app.task(name="afogait.analyze_cycle", bind=True, base=AnalysisTask, **RETRY)
def analyze_cycle(self: Any, analysis_id: str, cycle: dict[str, Any], job: dict[str, Any]) -> None:
    from app.analysis.session import analyze_cycle as run_cycle
    from app.analysis.session import cycle_unreadable

    aid = uuid.UUID(analysis_id)
    index = int(cycle["index"])
    with _db() as db:
        analysis = db.get(Analysis, aid)
        if analysis is None or analysis.status != "running":
            return
        exists = db.scalar(
            sa.select(CycleResult.id).where(
                CycleResult.analysis_id == aid, CycleResult.index == index
            )
        )
        org = analysis.organisation_id
    if exists is not None:
        return
    t0 = time.perf_counter()
    try:
        with _heartbeat(aid):
            entry = run_cycle(cycle, include_trajectory=True, **job)
    except SoftTimeLimitExceeded:
        _fail(aid, f"cycle {index} exceeded the time limit")
        return
    except InputError as exc:
        _fail(aid, f"{cycle_unreadable(index)}: {exc}")
        return
    trajectory = {
        "trajectory": entry.pop("trajectory", None),
        "anthropometry": entry.pop("anthropometry", None),
    }
    with _db() as db:
        if not _still_running(db, aid):  # another part failed it meanwhile: store nothing
            return
        _insert_once(
            db,
            CycleResult(
                organisation_id=org,
                analysis_id=aid,
                index=index,
                result=entry,
                trajectory=trajectory,
            ),
        )
        _report_part_done(db, aid, CycleResult, start=10.0, span=85.0, unit="cycles")
    log.info("analysis %s cycle %d done in %.1f s", aid, index, time.perf_counter() - t0)


def _computed_by(summary: dict[str, Any], aid: uuid.UUID) -> str:
    """The model version that computed a job's parts (a session's cycles, a what-if's points:
    the analysis row's label, which the enqueueing API set to its own build); several builds
    (a rolling upgrade mid-analysis) are named as such and listed in the ``provenance``."""
    versions = (summary.get("provenance") or {}).get("model_versions") or [model_version()]
    if len(versions) > 1:
        log.warning("analysis %s: cycles computed by %d model builds: %s", aid, len(versions),
                    ", ".join(versions))
        return f"mixed ({len(versions)} builds)"
    return str(versions[0])


@celery_app.task(name="afogait.aggregate_session", bind=True, base=AnalysisTask, **RETRY)
def aggregate_session(self: Any, analysis_id: str) -> None:
    from app.analysis.session import summarize_cycles

    aid = uuid.UUID(analysis_id)
    with _db() as db:
        analysis = db.get(Analysis, aid, with_for_update=True)
        if analysis is None or analysis.status != "running":
            return
        rows = db.scalars(
            sa.select(CycleResult).where(CycleResult.analysis_id == aid).order_by(CycleResult.index)
        ).all()
        if analysis.n_tasks is not None and len(rows) < analysis.n_tasks:
            # a cycle task was lost (e.g. its worker died past the retry budget): let the
            # reaper re-run the analysis; stored cycles are kept
            log.warning("analysis %s: %d/%d cycles stored", aid, len(rows), analysis.n_tasks)
            return
        summary = summarize_cycles(
            [r.result for r in rows], afo_side=(analysis.parameters or {}).get("afo_side")
        )
        analysis.model_version = _computed_by(summary, aid)
        assert analysis.session_id is not None
        _insert_once(
            db,
            SessionSummary(
                organisation_id=analysis.organisation_id,
                analysis_id=aid,
                session_id=analysis.session_id,
                summary=summary,
            ),
        )
        now = utcnow()
        analysis.status = "succeeded"
        analysis.progress = 100.0
        analysis.stage = "done"
        analysis.finished_at = now
        analysis.lease_expires_at = None
        if analysis.started_at is not None:
            analysis.timings = {
                **analysis.timings,
                "total_s": (now - analysis.started_at).total_seconds(),
            }
        db.commit()


# ------------------------------------------------------------------------ what-if sweeps
@celery_app.task(name="afogait.run_whatif", bind=True, base=AnalysisTask, **RETRY)
def run_whatif(self: Any, analysis_id: str) -> None:
    """Fan a stiffness sweep out: one ``afogait.whatif_point`` per stiffness (each its own
    periodic search, no continuation between neighbours, so the points are independent), then
    ``afogait.aggregate_whatif``."""
    aid = uuid.UUID(analysis_id)
    info = _claim(aid, "whatif")
    if info is None:
        return
    values = list(info["parameters"]["k_afo_values"])
    calibration = None
    if info["parameters"].get("session_baseline") and not info["parameters"].get("calibration"):
        try:
            with _heartbeat(aid):
                calibration = _calibrate(info["parameters"])
        except InputError as exc:
            _fail(aid, f"the patient's gait could not be calibrated to the session: {exc}")
            return
    with _db() as db:
        analysis = db.get(Analysis, aid, with_for_update=True)
        assert analysis is not None
        if analysis.status != "running":  # failed or re-queued during the calibration
            return
        if calibration is not None:
            analysis.parameters = {**analysis.parameters, "calibration": calibration}
        analysis.n_tasks = len(values)
        _set_progress(db, analysis, 5.0, f"0/{len(values)} stiffnesses")
        done = set(
            db.scalars(
                sa.select(WhatifPrediction.index).where(WhatifPrediction.analysis_id == aid)
            ).all()
        )
        db.commit()
    missing = [(i, k) for i, k in enumerate(values) if i not in done]
    callback = aggregate_whatif.si(analysis_id)
    if missing:
        chord(group(whatif_point.s(analysis_id, i, k) for i, k in missing))(callback)
    else:
        callback.delay()


def _whatif_lumped_parameters(params: dict[str, Any], anthropometry: Any) -> Any:
    """A what-if analysis's lumped parameters: the patient's fit, else the defaults resolved
    when it was queued (``lumped_parameters_defaults``; analyses from before that was
    recorded: the body's defaults resolved now)."""
    from app.model.parameters import lumped_parameters_for

    return lumped_parameters_for(anthropometry, params.get("lumped_parameters")
                                 or params.get("lumped_parameters_defaults"))


def _calibrate(params: dict[str, Any]) -> dict[str, Any]:
    """The patient's periodic gait at the session's AFO stiffness, matched to what its IMU
    measured (``app.analysis.whatif.calibrate_to_session``); the what-if's points start
    from it."""
    from app.analysis.session import subject_anthropometry
    from app.analysis.whatif import calibrate_to_session

    baseline = params["session_baseline"]
    anthropometry = subject_anthropometry(params["subject"])
    return calibrate_to_session(
        anthropometry,
        _whatif_lumped_parameters(params, anthropometry),
        k_afo_nm_per_deg=float(baseline["k_afo_nm_per_deg"]),
        afo_side=params["afo_side"],
        targets=dict(baseline["targets"]),
    )


@celery_app.task(name="afogait.whatif_point", bind=True, base=AnalysisTask, **RETRY)
def whatif_point(self: Any, analysis_id: str, index: int, k_afo: float) -> None:
    from app.analysis.session import subject_anthropometry
    from app.analysis.whatif import calibrated_start, calibration_used
    from app.analysis.whatif import whatif_point as predict

    aid = uuid.UUID(analysis_id)
    with _db() as db:
        analysis = db.get(Analysis, aid)
        if analysis is None or analysis.status != "running":
            return
        exists = db.scalar(
            sa.select(WhatifPrediction.id).where(
                WhatifPrediction.analysis_id == aid, WhatifPrediction.index == index
            )
        )
        params, org = dict(analysis.parameters), analysis.organisation_id
    if exists is not None:
        return
    try:
        anthropometry = subject_anthropometry(params["subject"])
        calibration = params.get("calibration")
        seed = None
        if calibration_used(calibration):  # from the patient's calibrated gait
            lumped, seed = calibrated_start(calibration)
        else:
            lumped = _whatif_lumped_parameters(params, anthropometry)
        with _heartbeat(aid):
            doc = predict(anthropometry, lumped, float(k_afo), afo_side=params["afo_side"],
                          adaptation=params.get("adaptation", "none"), seed_state=seed)
    except SoftTimeLimitExceeded:
        _fail(aid, f"stiffness {k_afo:g} Nm/deg exceeded the time limit")
        return
    except InputError as exc:
        _fail(aid, f"stiffness {k_afo:g} Nm/deg cannot be predicted: {exc}")
        return
    with _db() as db:
        if not _still_running(db, aid):
            return
        _insert_once(
            db,
            WhatifPrediction(
                organisation_id=org,
                analysis_id=aid,
                index=index,
                k_afo_nm_per_deg=float(k_afo),
                result=finite(doc),
            ),
        )
        _report_part_done(db, aid, WhatifPrediction, start=5.0, span=90.0, unit="stiffnesses")


@celery_app.task(name="afogait.aggregate_whatif", bind=True, base=AnalysisTask, **RETRY)
def aggregate_whatif(self: Any, analysis_id: str) -> None:
    """The sweep's points stored: the cross-check for other periodic gaits
    (``app.analysis.whatif.alternative_gaits``, the parameters as given only: as
    ``run_whatif``), the recommendation and the trade-off curves."""
    from app.analysis.session import subject_anthropometry
    from app.analysis.whatif import (
        by_objective,
        calibration_used,
        cross_check_sweep,
        recommend,
        trade_off,
    )

    aid = uuid.UUID(analysis_id)
    with _db() as db:  # the cross-check searches run without holding the analysis's lock
        analysis = db.get(Analysis, aid)
        if analysis is None or analysis.status != "running":
            return
        rows = db.scalars(
            sa.select(WhatifPrediction)
            .where(WhatifPrediction.analysis_id == aid)
            .order_by(WhatifPrediction.index)
        ).all()
        if analysis.n_tasks is not None and len(rows) < analysis.n_tasks:
            log.warning("what-if %s: %d/%d points stored", aid, len(rows), analysis.n_tasks)
            return
        params = dict(analysis.parameters)
        results = [r.result for r in rows]  # stored once each: the same rows under the lock

    def progress(fraction: float, stage: str) -> None:  # 95-99 %: the points are 5-95
        try:
            with _db() as db:
                _set_progress(db, aid, 95.0 + 4.0 * fraction,
                              f"checking for other periodic gaits ({stage})")
                db.commit()
        except SoftTimeLimitExceeded:
            raise
        except Exception as exc:  # a progress line is not worth the cross-check's work
            log.warning("what-if %s: progress not recorded: %s", aid, exc)

    try:
        with _heartbeat(aid):
            anthropometry = subject_anthropometry(params["subject"])
            alternatives, cross_check = cross_check_sweep(
                anthropometry, _whatif_lumped_parameters(params, anthropometry), results,
                adaptation="minimal" if params.get("calibration")
                else params.get("adaptation", "none"),
                afo_side=params["afo_side"], progress=progress)
    except Exception as exc:  # the points and the recommendation stand without it
        reason = ("exceeded the time limit" if isinstance(exc, SoftTimeLimitExceeded)
                  else "failed")
        log.exception("what-if %s: the cross-check for other periodic gaits %s", aid, reason)
        alternatives = []
        cross_check = {"checked": False, "reason": f"not checked: the cross-check {reason}"}
    with _db() as db:
        analysis = db.get(Analysis, aid, with_for_update=True)
        if analysis is None or analysis.status != "running":  # finished or re-queued meanwhile
            return
        now = utcnow()
        provenance = combined_provenance(
            [r["provenance"] for r in results if isinstance(r.get("provenance"), dict)])
        analysis.model_version = _computed_by({"provenance": provenance}, aid)
        analysis.result = finite(
            {
                "provenance": provenance,
                "recommendation": recommend(
                    results, params["objective"], params.get("weights"),
                    params.get("calibration"), alternatives,
                ),
                "trade_off": trade_off(results, alternatives),
                "by_objective": by_objective(results, params.get("weights"), alternatives),
                "alternative_gaits": alternatives,
                "cross_check": cross_check,
                # whether the points started from the calibration (a failed one is not used)
                "calibration_used": calibration_used(params.get("calibration")),
            }
        )
        analysis.status = "succeeded"
        analysis.progress = 100.0
        analysis.stage = "done"
        analysis.finished_at = now
        analysis.lease_expires_at = None
        if analysis.started_at is not None:
            analysis.timings = {
                **analysis.timings,
                "total_s": (now - analysis.started_at).total_seconds(),
            }
        db.commit()


# ------------------------------------------------------------------------ simulation jobs
@celery_app.task(name="afogait.simulate", bind=True, base=AnalysisTask, **RETRY)
def simulate(self: Any, analysis_id: str) -> None:
    """One ``POST /api/v1/simulate`` without an initial state: the periodic-state search and
    the forward pass of its state (``app.model.cycle.simulate``); the simulate document is the
    job's ``result``."""
    from app.api.service import run_simulation

    aid = uuid.UUID(analysis_id)
    info = _claim(aid, "simulate")
    if info is None:
        return
    with _db() as db:
        analysis = db.get(Analysis, aid)
        assert analysis is not None
        _set_progress(db, analysis, 5.0, "searching the periodic gait")
        db.commit()
    t0 = time.perf_counter()
    try:
        with _heartbeat(aid):
            doc = run_simulation(info["parameters"])
    except SoftTimeLimitExceeded:
        _fail(aid, "the simulation exceeded the time limit")
        return
    except InputError as exc:
        _fail(aid, f"the simulation cannot run: {exc}")
        return
    with _db() as db:
        analysis = db.get(Analysis, aid, with_for_update=True)
        if analysis is None or analysis.status != "running":
            return
        now = utcnow()
        analysis.model_version = model_version()
        analysis.result = finite(doc)
        analysis.status = "succeeded"
        analysis.progress = 100.0
        analysis.stage = "done"
        analysis.finished_at = now
        analysis.lease_expires_at = None
        analysis.timings = {**analysis.timings, "simulate_s": time.perf_counter() - t0}
        db.commit()
