"""Every query of tenant data lives here, and every read starts from a statement already
filtered by the caller's organisation (:func:`readable`), so a route cannot forget the check.

Functions are keyword-only; they add to the session and flush but never commit (the caller owns
the transaction).
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from datetime import datetime
from functools import lru_cache
from typing import Any, TypeVar, cast, get_args

import sqlalchemy as sa
from sqlalchemy.orm import Session, aliased

from app.db.models import (
    Afo,
    Analysis,
    ApiClient,
    AuditEvent,
    Base,
    CycleResult,
    Device,
    GaitSession,
    Organisation,
    Patient,
    SessionSummary,
    User,
    WhatifPrediction,
    fold_identifier,
    utcnow,
)
from app.security.principal import Principal

TenantModel = (
    Patient | Afo | Device | GaitSession | Analysis | CycleResult | SessionSummary
    | WhatifPrediction
)  # fmt: skip
"""The tenant data models (each row has ``id`` and ``organisation_id``)."""
TENANT_MODELS: tuple[type[TenantModel], ...] = get_args(TenantModel)
PatientModel = Patient | Afo | Device | GaitSession | Analysis
"""The tenant models whose rows name a patient (the patient itself, or ``patient_id``)."""

M = TypeVar("M", bound=TenantModel)
P = TypeVar("P", bound=PatientModel)


def readable(principal: Principal, model: type[M]) -> sa.Select[M]:
    """``SELECT model`` restricted to what ``principal`` may read. Devices read nothing; EHR
    clients read no simulation jobs (analyses of kind ``simulate``)."""
    return _readable(principal.kind, principal.organisation_id, model)


def _readable(kind: str, organisation_id: Any, model: type[M]) -> sa.Select[M]:
    """:func:`readable` for a caller of ``kind`` in ``organisation_id`` (a value, or a bind
    parameter in a statement built once and run with each caller's organisation)."""
    if model not in TENANT_MODELS:
        raise TypeError(f"{model.__name__} is not tenant data")
    stmt = sa.select(model)
    if kind == "device":
        return stmt.where(sa.false())
    stmt = stmt.where(model.organisation_id == organisation_id)
    if model is Analysis and kind == "client":
        # a simulation job is a clinician's work item, not a patient result: EHR clients do
        # not see it at all (404 like any id they may not read)
        stmt = stmt.where(Analysis.kind != "simulate")
    return stmt


def count(*, db: Session, stmt: sa.Select[Any]) -> int:
    """How many rows ``stmt`` selects."""
    return db.scalar(sa.select(sa.func.count()).select_from(stmt.subquery())) or 0


def paginate(
    *,
    db: Session,
    stmt: sa.Select[M],
    order_by: Sequence[Any],
    limit: int,
    offset: int,
    whole_rows: bool = False,
) -> tuple[Sequence[Any], int]:
    """One page of ``stmt`` (a :func:`readable` statement) in a stable order, and the total:
    one statement (the total as ``count(*) OVER ()`` of each row), a second one only for a
    page past the end (no row to carry the total). Each item is the row's first entity, or
    with ``whole_rows`` the tuple of all the statement's columns."""
    total = sa.func.count().over().label("afogait_total")
    result = db.execute(stmt.add_columns(total).order_by(*order_by).limit(limit).offset(offset))
    rows = result.all()
    if not rows:
        return [], count(db=db, stmt=stmt) if offset else 0
    items = [tuple(row[:-1]) if whole_rows else row[0] for row in rows]
    return items, int(rows[0][-1])


_AUDIT_GIVEN = (
    "id", "at", "organisation_id", "actor_kind", "actor_id", "action", "resource_type",
    "client_ip", "route",
)  # fmt: skip


@lru_cache(maxsize=64)
def _audited_statement(model: type[Any], kind: str, resource_is_row: bool) -> sa.Select[Any]:
    """``SELECT model WHERE id = :row_id`` (filtered as :func:`readable` filters for a caller
    of ``kind``, the organisation a bind parameter) with the audit insert a data-modifying CTE
    of it; the audit row's fields are bind parameters ``audit_<column>``, its ``patient_id``
    (and with ``resource_is_row`` its ``resource_id``) come from the row. Built once per
    (model, kind): building the CTE and its column collections costs about as much CPU as the
    rest of a read."""
    found = (
        _readable(kind, sa.bindparam("organisation_id", type_=sa.Uuid()), model)
        .where(model.id == sa.bindparam("row_id", type_=sa.Uuid()))
        .cte("found")
    )
    columns = AuditEvent.__table__.c
    given = list(_AUDIT_GIVEN) + ([] if resource_is_row else ["resource_id"])
    values = [sa.bindparam(f"audit_{k}", type_=columns[k].type).label(k) for k in given]
    values.append(found.c["id" if model is Patient else "patient_id"].label("patient_id"))
    if resource_is_row:
        values.append(sa.cast(found.c.id, sa.String).label("resource_id"))
    insert = sa.insert(AuditEvent).from_select(
        [v.name for v in values], sa.select(*values).select_from(found), include_defaults=False
    )
    return sa.select(aliased(model, found)).add_cte(insert.cte("audited"))


def get_audited(
    *,
    db: Session,
    principal: Principal,
    model: type[P],
    row_id: uuid.UUID,
    event: AuditEvent,
    resource_is_row: bool,
) -> P | None:
    """The row of ``model`` with ``row_id`` that ``principal`` may read (:func:`readable`), and,
    if there is one, ``event`` (the audit entry of this read, not yet added) written with its
    ``patient_id`` (and with ``resource_is_row`` its ``resource_id``) taken from the row.

    On PostgreSQL one statement (the insert a data-modifying CTE of the select: one round trip,
    both or neither), elsewhere a select and, if found, an insert. The caller commits (or runs
    in autocommit)."""
    if principal.kind == "device" or db.get_bind().dialect.name != "postgresql":
        row = db.scalar(readable(principal, model).where(model.id == row_id))
        if row is not None:
            event.patient_id = row.id if isinstance(row, Patient) else row.patient_id
            if resource_is_row:
                event.resource_id = str(row.id)
            db.add(event)
            db.flush()
        return row
    params = {f"audit_{k}": getattr(event, k) for k in _AUDIT_GIVEN}
    params["audit_id"] = params["audit_id"] or uuid.uuid4()
    params["audit_at"] = params["audit_at"] or utcnow()
    if not resource_is_row:
        params["audit_resource_id"] = event.resource_id
    mapped: type[Base] = model  # mypy takes type[P] (bound to a union) for unhashable
    stmt = _audited_statement(mapped, principal.kind, resource_is_row)
    return db.scalar(
        stmt, {"organisation_id": principal.organisation_id, "row_id": row_id, **params}
    )


# ---------------------------------------------------------------------- organisations / users
def find_organisation(*, db: Session, name: str) -> Organisation | None:
    return db.scalar(sa.select(Organisation).where(Organisation.name == name))


def get_or_create_organisation(*, db: Session, name: str) -> Organisation:
    org = find_organisation(db=db, name=name)
    if org is None:
        org = Organisation(name=name)
        db.add(org)
        db.flush()
    return org


def get_user_by_email(*, db: Session, email: str) -> User | None:
    return db.scalar(sa.select(User).where(User.email == email.strip().lower()))


def get_user(*, db: Session, user_id: uuid.UUID) -> User | None:
    return db.get(User, user_id)


def get_client_by_client_id(*, db: Session, client_id: str) -> ApiClient | None:
    return db.scalar(sa.select(ApiClient).where(ApiClient.client_id == client_id))


def get_api_client(*, db: Session, id: uuid.UUID) -> ApiClient | None:
    return db.get(ApiClient, id)


def get_organisation(*, db: Session, id: uuid.UUID) -> Organisation | None:
    return db.get(Organisation, id)


# ---------------------------------------------------------------------- patients
def get_patient(*, db: Session, principal: Principal, patient_id: uuid.UUID) -> Patient | None:
    return db.scalar(readable(principal, Patient).where(Patient.id == patient_id))


def list_patients(
    *, db: Session, principal: Principal, q: str | None, limit: int, offset: int
) -> tuple[Sequence[Patient], int]:
    stmt = readable(principal, Patient)
    if q:

        def contains(text: str) -> str:
            return "%" + text.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_") + "%"

        stmt = stmt.where(
            sa.or_(
                sa.func.lower(Patient.display_name).like(contains(q.lower()), escape="\\"),
                # the MRN by its folded copy, the rule its uniqueness uses (every letter, on
                # SQLite too, where lower() folds ASCII only)
                Patient.mrn_folded.like(contains(fold_identifier(q)), escape="\\"),
            )
        )
    return paginate(
        db=db, stmt=stmt, order_by=(Patient.display_name, Patient.id), limit=limit, offset=offset
    )


def patient_with_mrn(*, db: Session, organisation_id: uuid.UUID, mrn: str) -> Patient | None:
    """The organisation's patient whose MRN is ``mrn`` ignoring case ('ab123' finds 'AB123',
    'äb-1' finds 'ÄB-1'), as the unique constraint on ``mrn_folded`` compares them
    (:func:`fold_identifier`; a system check: it is how a new patient's MRN is refused)."""
    stmt = sa.select(Patient).where(
        Patient.organisation_id == organisation_id,
        Patient.mrn_folded == fold_identifier(mrn),
    )
    return db.scalar(stmt)


def add(*, db: Session, row: Any) -> Any:
    db.add(row)
    db.flush()
    return row


# ---------------------------------------------------------------------- AFOs and devices
def get_afo(*, db: Session, principal: Principal, afo_id: uuid.UUID) -> Afo | None:
    return db.scalar(readable(principal, Afo).where(Afo.id == afo_id))


def list_afos(*, db: Session, principal: Principal, patient_id: uuid.UUID) -> Sequence[Afo]:
    stmt = readable(principal, Afo).where(Afo.patient_id == patient_id)
    return db.scalars(stmt.order_by(Afo.created_at, Afo.id)).all()


def list_devices(*, db: Session, principal: Principal, patient_id: uuid.UUID) -> Sequence[Device]:
    stmt = readable(principal, Device).where(Device.patient_id == patient_id)
    return db.scalars(stmt.order_by(Device.created_at, Device.id)).all()


def get_device(*, db: Session, principal: Principal, device_id: uuid.UUID) -> Device | None:
    return db.scalar(readable(principal, Device).where(Device.id == device_id))


def device_with_serial(*, db: Session, organisation_id: uuid.UUID, serial: str) -> Device | None:
    """The organisation's device whose serial is ``serial`` ignoring case ('ab-12' finds
    'AB-12', 'äb-1' finds 'ÄB-1'), as the unique constraint on ``serial_folded`` compares
    them (:func:`fold_identifier`; a system check: it is how a new device's serial is
    refused)."""
    stmt = sa.select(Device).where(
        Device.organisation_id == organisation_id,
        Device.serial_folded == fold_identifier(serial),
    )
    return db.scalar(stmt)


def _device_with_patient_and_afo() -> sa.Select[Device, Patient, Afo]:
    return (
        sa.select(Device, Patient, Afo)
        .join(Patient, Patient.id == Device.patient_id)
        .join(Afo, Afo.id == Device.afo_id)
    )


def device_by_token_hash(
    *, db: Session, token_hash: str
) -> tuple[Device, Patient, Afo] | None:
    """Authentication lookup (not a tenant read): the active device holding this token, with
    its patient and AFO (an upload needs them: one statement, not three)."""
    row = db.execute(
        _device_with_patient_and_afo().where(
            Device.token_hash == token_hash, Device.revoked_at.is_(None)
        )
    ).one_or_none()
    return None if row is None else (row[0], row[1], row[2])


def uploading_device(
    *, db: Session, device_id: uuid.UUID
) -> tuple[Device, Patient, Afo] | None:
    """An upload's device with its patient and AFO (not a tenant read: the caller is the
    device, or a clinician the route has checked): from the session's identity map when this
    request loaded them already (the device's authentication), else in one statement."""
    device = db.identity_map.get(db.identity_key(Device, device_id))
    if isinstance(device, Device):
        patient = db.identity_map.get(db.identity_key(Patient, device.patient_id))
        afo = db.identity_map.get(db.identity_key(Afo, device.afo_id))
        if isinstance(patient, Patient) and isinstance(afo, Afo):
            return device, patient, afo
    row = db.execute(_device_with_patient_and_afo().where(Device.id == device_id)).one_or_none()
    return None if row is None else (row[0], row[1], row[2])


# ---------------------------------------------------------------------- sessions
def find_uploaded_session(
    *, db: Session, device: Device, sha256: str, idempotency_key: str | None
) -> GaitSession | None:
    """The session a retried upload refers to: same ``Idempotency-Key`` from this device, or
    the same content for this device's patient."""
    if idempotency_key is not None:
        found = db.scalar(
            sa.select(GaitSession).where(
                GaitSession.device_id == device.id,
                GaitSession.idempotency_key == idempotency_key,
            )
        )
        if found is not None:
            return found
    return db.scalar(
        sa.select(GaitSession).where(
            GaitSession.patient_id == device.patient_id, GaitSession.sha256 == sha256
        )
    )


def storage_key_in_use(*, db: Session, storage_key: str) -> bool:
    """Whether a committed session refers to ``storage_key`` (a system check: the stored file
    is shared by every session of the organisation with the same bytes)."""
    stmt = sa.select(GaitSession.id).where(GaitSession.storage_key == storage_key).limit(1)
    return db.scalar(stmt) is not None


def lock_storage_key(*, db: Session, storage_key: str, after_writes: bool = False) -> None:
    """Wait for, and hold until this transaction ends, the lock on ``storage_key`` under which
    an upload writes the file and commits its session, and under which a failed upload's
    clean-up asks :func:`storage_key_in_use` and removes the file: so the clean-up never sees
    "no committed session" while another upload of the same bytes has found the file stored
    and is about to commit. PostgreSQL: a transaction-level advisory lock on the key's hash.
    SQLite: the database's write lock (a write that changes nothing takes it; with
    ``after_writes``, the transaction's flushed inserts hold it already and nothing is sent)."""
    if db.get_bind().dialect.name == "postgresql":
        key = sa.func.hashtextextended(storage_key, 0)
        db.execute(sa.select(sa.func.pg_advisory_xact_lock(key)))
    elif not after_writes:
        _sqlite_write_lock(db, sa.false())


def _sqlite_write_lock(db: Session, where: sa.ColumnElement[bool]) -> None:
    """Take SQLite's database write lock until this transaction ends: a write of the sessions
    ``where`` selects that changes nothing (none at all for ``sa.false()``)."""
    db.execute(
        sa.update(GaitSession)
        .where(where)
        .values(storage_key=GaitSession.storage_key)
        .execution_options(synchronize_session=False)
    )


def get_session(*, db: Session, principal: Principal, session_id: uuid.UUID) -> GaitSession | None:
    return db.scalar(readable(principal, GaitSession).where(GaitSession.id == session_id))


def lock_session(*, db: Session, session_id: uuid.UUID) -> None:
    """Wait for, and hold until this transaction ends, the lock on the session's row, so that
    two requests do not both find it without a running analysis and queue one each
    (PostgreSQL: ``SELECT ... FOR UPDATE``; SQLite: the database's write lock, taken by a
    write that changes nothing)."""
    if db.get_bind().dialect.name == "postgresql":
        db.execute(sa.select(GaitSession.id).where(GaitSession.id == session_id).with_for_update())
    else:
        _sqlite_write_lock(db, GaitSession.id == session_id)


def list_sessions(
    *, db: Session, principal: Principal, patient_id: uuid.UUID, limit: int, offset: int
) -> tuple[Sequence[tuple[GaitSession, Analysis | None, Analysis | None]], int]:
    """One page of the patient's sessions (newest upload first), each with its latest
    analysis and its newest succeeded one (None without), in one statement."""
    of_patient = Analysis.patient_id == patient_id
    latest = _ranked_session_analyses(principal.organisation_id, of_patient)
    done = _ranked_session_analyses(principal.organisation_id, of_patient, status="succeeded")
    succeeded = aliased(Analysis)
    stmt = (
        readable(principal, GaitSession)
        .add_columns(Analysis, succeeded)
        .outerjoin(latest, sa.and_(latest.c.session_id == GaitSession.id, latest.c.rank == 1))
        .outerjoin(Analysis, Analysis.id == latest.c.analysis_id)
        .outerjoin(done, sa.and_(done.c.session_id == GaitSession.id, done.c.rank == 1))
        .outerjoin(succeeded, succeeded.id == done.c.analysis_id)
        .where(GaitSession.patient_id == patient_id)
    )
    return paginate(
        db=db,
        stmt=stmt,
        order_by=(GaitSession.uploaded_at.desc(), GaitSession.id),
        limit=limit,
        offset=offset,
        whole_rows=True,
    )


def sessions_without_recorded_at(
    *, db: Session, after: uuid.UUID | None, limit: int
) -> Sequence[GaitSession]:
    """Up to ``limit`` sessions of every organisation whose ``recorded_at`` is not known,
    ordered by id, after the id ``after`` (a system read: ``afogait db backfill-recorded-at``
    walks them page by page)."""
    stmt = sa.select(GaitSession).where(GaitSession.recorded_at.is_(None))
    if after is not None:
        stmt = stmt.where(GaitSession.id > after)
    return db.scalars(stmt.order_by(GaitSession.id).limit(limit)).all()


def fill_recorded_at(*, db: Session, session_id: uuid.UUID, recorded_at: datetime) -> bool:
    """Set a session's ``recorded_at`` unless it has one already; whether it was set."""
    result = db.execute(
        sa.update(GaitSession)
        .where(GaitSession.id == session_id, GaitSession.recorded_at.is_(None))
        .values(recorded_at=recorded_at)
    )
    return bool(getattr(result, "rowcount", 0))


# ---------------------------------------------------------------------- analyses and results
def get_analysis(*, db: Session, principal: Principal, analysis_id: uuid.UUID) -> Analysis | None:
    return db.scalar(readable(principal, Analysis).where(Analysis.id == analysis_id))


def count_analyses(
    *, db: Session, principal: Principal, kind: str, statuses: Sequence[str]
) -> int:
    stmt = readable(principal, Analysis).where(
        Analysis.kind == kind, Analysis.status.in_(statuses)
    )
    return count(db=db, stmt=stmt)


def latest_session_analysis(
    *, db: Session, principal: Principal, session_id: uuid.UUID, status: str | None = None
) -> Analysis | None:
    stmt = readable(principal, Analysis).where(
        Analysis.session_id == session_id, Analysis.kind == "session"
    )
    if status is not None:
        stmt = stmt.where(Analysis.status == status)
    return db.scalar(stmt.order_by(Analysis.created_at.desc(), Analysis.id).limit(1))


def cycle_results(
    *, db: Session, principal: Principal, analysis_id: uuid.UUID
) -> Sequence[CycleResult]:
    stmt = readable(principal, CycleResult).where(CycleResult.analysis_id == analysis_id)
    return db.scalars(stmt.order_by(CycleResult.index)).all()


def cycle_result(
    *, db: Session, principal: Principal, analysis_id: uuid.UUID, index: int
) -> CycleResult | None:
    stmt = readable(principal, CycleResult).where(
        CycleResult.analysis_id == analysis_id, CycleResult.index == index
    )
    return db.scalar(stmt)


def session_summary(
    *, db: Session, principal: Principal, analysis_id: uuid.UUID
) -> SessionSummary | None:
    stmt = readable(principal, SessionSummary).where(SessionSummary.analysis_id == analysis_id)
    return db.scalar(stmt)


def get_session_summary(
    *, db: Session, principal: Principal, summary_id: uuid.UUID
) -> SessionSummary | None:
    return db.scalar(readable(principal, SessionSummary).where(SessionSummary.id == summary_id))


def summary_history(
    *, db: Session, principal: Principal, session_ids: Sequence[uuid.UUID]
) -> dict[uuid.UUID, list[SessionSummary]]:
    """Every session summary of each session, its analyses' oldest first (a session analysed
    again has one per succeeded analysis), in one query."""
    if not session_ids:
        return {}
    stmt = (
        readable(principal, SessionSummary)
        .join(Analysis, Analysis.id == SessionSummary.analysis_id)
        .where(SessionSummary.session_id.in_(session_ids))
        .order_by(Analysis.created_at, Analysis.id)
    )
    history: dict[uuid.UUID, list[SessionSummary]] = {}
    for summary in db.scalars(stmt).all():
        history.setdefault(summary.session_id, []).append(summary)
    return history


def whatif_predictions(
    *, db: Session, principal: Principal, analysis_id: uuid.UUID
) -> Sequence[WhatifPrediction]:
    stmt = readable(principal, WhatifPrediction).where(WhatifPrediction.analysis_id == analysis_id)
    return db.scalars(stmt.order_by(WhatifPrediction.index)).all()


def patient_summaries(
    *, db: Session, principal: Principal, patient_id: uuid.UUID
) -> Sequence[tuple[GaitSession, SessionSummary]]:
    """Each session of the patient with the summary of its latest succeeded analysis."""
    stmt = _patient_summaries_statement(principal.kind)
    params = {"organisation_id": principal.organisation_id, "patient_id": patient_id}
    return [(row[0], row[1]) for row in db.execute(stmt, params).all()]


@lru_cache(maxsize=8)
def _patient_summaries_statement(kind: str) -> sa.Select[GaitSession, SessionSummary]:
    """:func:`patient_summaries`' statement for a caller of ``kind``, built once (the subquery
    and its column collection cost more CPU than running it), the organisation and the patient
    bind parameters."""
    organisation_id = sa.bindparam("organisation_id", type_=sa.Uuid())
    patient_id = sa.bindparam("patient_id", type_=sa.Uuid())
    # the newest succeeded analysis by creation, as every other read chooses
    # (latest_session_analysis): one per session, whatever the workers' clocks say
    latest = _ranked_session_analyses(organisation_id, Analysis.patient_id == patient_id,
                                      status="succeeded")
    return (
        _readable(kind, organisation_id, GaitSession)
        .add_columns(SessionSummary)
        .join(SessionSummary, SessionSummary.session_id == GaitSession.id)
        .join(latest, sa.and_(latest.c.analysis_id == SessionSummary.analysis_id,
                              latest.c.rank == 1))
        .where(GaitSession.patient_id == patient_id)
        .order_by(
            sa.func.coalesce(GaitSession.recorded_at, GaitSession.uploaded_at), GaitSession.id
        )
    )


def latest_sessions(
    *, db: Session, principal: Principal, patient_ids: Sequence[uuid.UUID]
) -> dict[uuid.UUID, tuple[GaitSession, Analysis | None, SessionSummary | None]]:
    """Per patient: the newest session (by upload), its latest session analysis and the
    summary of its newest succeeded one (None before any succeeded: a re-analysis queued,
    running or failed keeps the earlier figures). One query for any number of patients
    (window functions), for the patient list."""
    if not patient_ids or principal.kind == "device":
        return {}
    org = principal.organisation_id
    newest = (
        sa.select(
            GaitSession.id.label("session_id"),
            sa.func.row_number()
            .over(
                partition_by=GaitSession.patient_id,
                order_by=(GaitSession.uploaded_at.desc(), GaitSession.id),
            )
            .label("rank"),
        )
        .where(GaitSession.organisation_id == org, GaitSession.patient_id.in_(patient_ids))
        .subquery()
    )
    where = Analysis.patient_id.in_(patient_ids)
    latest = _ranked_session_analyses(org, where)
    done = _ranked_session_analyses(org, where, status="succeeded")
    stmt = (
        readable(principal, GaitSession)
        .add_columns(Analysis, SessionSummary)
        .join(newest, sa.and_(newest.c.session_id == GaitSession.id, newest.c.rank == 1))
        .outerjoin(latest, sa.and_(latest.c.session_id == GaitSession.id, latest.c.rank == 1))
        .outerjoin(Analysis, Analysis.id == latest.c.analysis_id)
        .outerjoin(done, sa.and_(done.c.session_id == GaitSession.id, done.c.rank == 1))
        .outerjoin(SessionSummary, SessionSummary.analysis_id == done.c.analysis_id)
    )
    return {row[0].patient_id: (row[0], row[1], row[2]) for row in db.execute(stmt).all()}


def _ranked_session_analyses(
    organisation_id: Any, where: sa.ColumnElement[bool], status: str | None = None
) -> sa.Subquery:
    """Session analyses (of ``status``, else any) ranked per session, newest first by
    creation (rank 1: the session's latest), as the other reads choose
    (:func:`latest_session_analysis`)."""
    stmt = sa.select(
        Analysis.id.label("analysis_id"),
        Analysis.session_id.label("session_id"),
        sa.func.row_number()
        .over(partition_by=Analysis.session_id,
              order_by=(Analysis.created_at.desc(), Analysis.id))
        .label("rank"),
    ).where(Analysis.organisation_id == organisation_id, Analysis.kind == "session", where)
    if status is not None:
        stmt = stmt.where(Analysis.status == status)
    return stmt.subquery()


def purge_finished_simulations(*, db: Session, finished_before: datetime) -> int:
    """Delete the simulation jobs (kind ``simulate``, no patient) that finished (succeeded or
    failed) before ``finished_before``; returns how many (across organisations: a system
    task). Nothing else is touched: session and what-if analyses keep their rows."""
    stmt = (
        sa.delete(Analysis)
        .where(
            Analysis.kind == "simulate",
            Analysis.patient_id.is_(None),
            Analysis.status.in_(("succeeded", "failed")),
            sa.func.coalesce(Analysis.finished_at, Analysis.created_at) < finished_before,
        )
        .execution_options(synchronize_session=False)
    )
    # a DELETE runs on a cursor; Session.execute declares a plain Result (no rowcount)
    result = cast(sa.CursorResult[Any], db.execute(stmt))
    return int(result.rowcount or 0)


def stale_analyses(
    *, db: Session, now: datetime, undispatched_before: datetime, lock: bool
) -> Sequence[Analysis]:
    """Analyses the reaper must look at (across organisations: a system task)."""
    stmt = sa.select(Analysis).where(
        sa.or_(
            sa.and_(
                Analysis.status == "queued",
                sa.or_(
                    sa.and_(
                        Analysis.dispatched_at.is_(None),
                        Analysis.created_at < undispatched_before,
                    ),
                    Analysis.lease_expires_at < now,
                ),
            ),
            sa.and_(Analysis.status == "running", Analysis.lease_expires_at < now),
        )
    )
    if lock:
        stmt = stmt.with_for_update(skip_locked=True)
    return db.scalars(stmt.limit(100)).all()
