"""Business operations behind the routes (keyword-only; the routes stay thin).

Each function works inside the caller's transaction and either commits everything it wrote or
raises before anything is committed.
"""

from __future__ import annotations

import hashlib
import logging
import re
import secrets
import uuid
from collections.abc import Callable
from dataclasses import dataclass, replace
from datetime import datetime, timedelta
from typing import TYPE_CHECKING, Any, TypeVar

import sqlalchemy.exc
from sqlalchemy.orm import Session

from app.api.deps import AUTOCOMMIT
from app.api.jobs import Dispatcher
from app.api.problems import ApiError, ServiceUnavailableError
from app.db import repository as repo
from app.db.engine import pop_after_commit_errors
from app.db.models import (
    Afo,
    Analysis,
    ApiClient,
    Device,
    GaitSession,
    Patient,
    User,
    utcnow,
)
from app.errors import InputError
from app.provenance import model_version
from app.schemas.domain import (
    AfoCreate,
    DeviceCreate,
    PatientCreate,
    PatientUpdate,
    SimulateRequest,
    WhatifCreate,
)
from app.security import audit
from app.security.audit import RequestOrigin
from app.security.passwords import (
    hash_password,
    new_client_secret,
    new_device_token,
    token_digest,
    verify_password,
)
from app.security.principal import CLIENT_SCOPES, Principal
from app.security.tokens import TokenClaims, issue_token
from app.settings import Settings
from app.storage import Storage, StorageError, session_key

if TYPE_CHECKING:
    from app.imu.session import SessionMetadata  # the science side, imported lazily

log = logging.getLogger("afogait.api")

LOCKOUT_AFTER = 5
LOCKOUT_S = 60
IN_FLIGHT = ("queued", "running")
"""The statuses of an analysis that has not ended: another one of the same session is not
queued beside it."""
SIMULATIONS_IN_FLIGHT_PER_ORGANISATION = 4
"""Queued or running simulation jobs one organisation may have at once (429 beyond)."""


def not_found(what: str) -> ApiError:
    return ApiError(404, f"{what} not found")


def commit_and_dispatch(*, db: Session, settings: Settings) -> None:
    """Commit; then, if a job could not be sent, answer 503 (the rows are committed and the
    reaper, or a retry of the same request, sends the job later)."""
    db.commit()
    if pop_after_commit_errors(db):
        raise ServiceUnavailableError(
            "stored, but the job queue is unavailable; the analysis starts when it is back",
            retry_after_s=settings.retry_after_s,
        )


# ---------------------------------------------------------------------- users and tokens
def create_user(*, db: Session, email: str, password: str, role: str, organisation: str) -> User:
    email = email.strip().lower()
    if "@" not in email or len(email) > 320:
        raise InputError("not an e-mail address", field="email")
    if role not in ("admin", "clinician"):
        raise InputError("role must be 'admin' or 'clinician'", field="role")
    if len(password) < 8:
        raise InputError("password must have at least 8 characters", field="password")
    if not organisation.strip():
        raise InputError("organisation name is empty", field="organisation")
    if repo.get_user_by_email(db=db, email=email) is not None:
        raise InputError(f"a user {email!r} exists already", field="email")
    org = repo.get_or_create_organisation(db=db, name=organisation.strip())
    user = User(
        organisation_id=org.id, email=email, password_hash=hash_password(password), role=role
    )
    return repo.add(db=db, row=user)


def create_client(
    *,
    db: Session,
    organisation: str,
    name: str,
    scopes: frozenset[str] = CLIENT_SCOPES,
    create_organisation: bool = False,
) -> tuple[ApiClient, str]:
    """An EHR client of an existing organisation (a typo must not mint a client of a new,
    empty one); ``create_organisation`` creates it when it does not exist."""
    unknown = scopes - CLIENT_SCOPES
    if unknown:
        raise InputError(f"unknown scopes {sorted(unknown)}", field="scope")
    if not organisation.strip():
        raise InputError("organisation name is empty", field="organisation")
    if create_organisation:
        org = repo.get_or_create_organisation(db=db, name=organisation.strip())
    else:
        found = repo.find_organisation(db=db, name=organisation.strip())
        if found is None:
            raise InputError(
                f"no organisation named {organisation.strip()!r} (names are exact); create "
                "its users first, or pass --create-organisation",
                field="organisation",
            )
        org = found
    secret = new_client_secret()
    client = ApiClient(
        organisation_id=org.id,
        name=name,
        client_id="ehr_" + secrets.token_hex(8),
        secret_hash=hash_password(secret),
        scopes=" ".join(sorted(scopes)),
    )
    return repo.add(db=db, row=client), secret


def password_token(
    *, db: Session, settings: Settings, username: str, password: str
) -> tuple[str, str]:
    """An access token for a user; repeated failures lock the account for a minute."""
    user = repo.get_user_by_email(db=db, email=username)
    now = utcnow()
    if user is not None and user.locked_until is not None and user.locked_until > now:
        raise ApiError(
            429,
            "too many failed logins; try again later",
            headers={"Retry-After": str(int((user.locked_until - now).total_seconds()) + 1)},
        )
    ok = verify_password(password, user.password_hash if user else None)
    if user is None or not ok or not user.is_active:
        if user is not None:
            user.failed_logins += 1
            if user.failed_logins >= LOCKOUT_AFTER:
                user.locked_until = now + timedelta(seconds=LOCKOUT_S)
                user.failed_logins = 0
            db.commit()
        raise ApiError(401, "wrong e-mail or password", headers={"WWW-Authenticate": "Bearer"})
    if user.failed_logins or user.locked_until:
        user.failed_logins, user.locked_until = 0, None
        db.commit()
    claims = TokenClaims(
        kind="user",
        subject_id=user.id,
        organisation_id=user.organisation_id,
        role=user.role,
        scopes=frozenset(),
    )
    return issue_token(
        claims=claims, secret=settings.signing_key, ttl_s=settings.access_token_ttl_s
    ), ""


def client_token(
    *, db: Session, settings: Settings, client_id: str, client_secret: str, scope: str | None
) -> tuple[str, str]:
    client = repo.get_client_by_client_id(db=db, client_id=client_id)
    ok = verify_password(client_secret, client.secret_hash if client else None)
    if client is None or not ok or client.revoked_at is not None:
        raise ApiError(401, "invalid client credentials", type="invalid_client")
    allowed = frozenset(client.scopes.split())
    requested = frozenset(scope.split()) if scope else allowed
    if not requested <= allowed:
        raise ApiError(
            400, f"scope not granted to this client: {' '.join(sorted(requested - allowed))}"
        )
    claims = TokenClaims(
        kind="client",
        subject_id=client.id,
        organisation_id=client.organisation_id,
        role=None,
        scopes=requested,
    )
    token = issue_token(
        claims=claims, secret=settings.signing_key, ttl_s=settings.access_token_ttl_s
    )
    return token, " ".join(sorted(requested))


# ---------------------------------------------------------------------- patients
def get_patient_or_404(*, db: Session, principal: Principal, patient_id: uuid.UUID) -> Patient:
    patient = repo.get_patient(db=db, principal=principal, patient_id=patient_id)
    if patient is None:
        raise not_found("patient")
    return patient


SUBJECT_KEYS = ("stature_m", "mass_kg", "sex", "upper_leg_m", "lower_leg_m", "ankle_height_m",
                "foot_length_m")
"""The patient's fields the model's body is made of (``subject_of``)."""


def check_patient_body(values: dict[str, Any]) -> None:
    """Refuse (422 naming the field) a patient's body the model cannot run: a measured
    segment length implausible for the stature (``app.model.anthropometry``), so it is
    refused when it is entered, not first by a what-if or an analysis. ``values``: the
    patient's fields as they would be stored."""
    from app.analysis.session import subject_anthropometry  # the science side; imported lazily

    subject_anthropometry(
        {k: values[k] for k in SUBJECT_KEYS if values.get(k) is not None}
    )


_Row = TypeVar("_Row")


def _in_use(
    *, what: str, field: str, label: str, held: str, holder: uuid.UUID, sent: str
) -> ApiError:
    """409 on ``field`` naming the ``what`` (``holder``) that holds ``held``, the identifier
    ``label`` compared ignoring case with the ``sent`` one."""
    detail = f"a {what} with {label} {held!r} exists already ({what} {holder})"
    if held != sent:
        detail += f"; {label}s are compared ignoring case, {sent!r} was sent"
    return ApiError(409, detail, errors=[{"message": "already in use", "field": field}])


def _add_unless_taken(*, db: Session, row: _Row, conflict: Callable[[], ApiError | None]) -> _Row:
    """Insert ``row`` (flushed) unless ``conflict`` finds its unique identifier held already
    and says so (a 409). When the same identifier is inserted concurrently, both look-ups
    find nothing and the database's unique index refuses the second insert: that
    IntegrityError (a 500) is rolled back and answered by ``conflict`` like a stored one.
    The rollback ends the whole transaction: call it before any other write of the request
    (both callers do), or those writes are lost with it."""
    found = conflict()
    if found is not None:
        raise found
    try:
        return repo.add(db=db, row=row)
    except sqlalchemy.exc.IntegrityError:
        db.rollback()
        found = conflict()
        if found is None:
            raise
        raise found from None


def create_patient(
    *, db: Session, principal: Principal, origin: RequestOrigin, data: PatientCreate
) -> Patient:
    """Store a new patient; 409 naming the patient that holds its MRN already in the
    organisation, compared ignoring case ('ab123' is 'AB123')."""
    check_patient_body(data.model_dump())

    def mrn_conflict() -> ApiError | None:
        held = repo.patient_with_mrn(
            db=db, organisation_id=principal.organisation_id, mrn=data.mrn
        )
        if held is None:
            return None
        return _in_use(what="patient", field="mrn", label="MRN", held=held.mrn,
                       holder=held.id, sent=data.mrn)  # fmt: skip

    patient = _add_unless_taken(
        db=db,
        row=Patient(organisation_id=principal.organisation_id, **data.model_dump()),
        conflict=mrn_conflict,
    )
    audit.record(
        db=db,
        principal=principal,
        origin=origin,
        action="create",
        resource_type="Patient",
        resource_id=patient.id,
        patient_id=patient.id,
    )
    db.commit()
    return patient


def update_patient(
    *,
    db: Session,
    principal: Principal,
    origin: RequestOrigin,
    patient_id: uuid.UUID,
    data: PatientUpdate,
) -> Patient:
    patient = get_patient_or_404(db=db, principal=principal, patient_id=patient_id)
    changes = data.model_dump(exclude_unset=True)
    if any(key in SUBJECT_KEYS for key in changes):
        try:
            check_patient_body({**subject_of(patient), **changes})
        except InputError as exc:
            unchanged = [p.field for p in exc.problems if p.field not in changes]
            if not unchanged:
                raise
            # a stored value the change makes implausible (e.g. a shorter stature_m for the
            # stored upper_leg_m): say so, naming the stored field
            raise InputError(
                problems=[
                    replace(p, message=f"{p.message} (the stored value, with this change; "
                            f"send a new {p.field} or null with it)")
                    if p.field not in changes else p
                    for p in exc.problems
                ]
            ) from None
    for key, value in changes.items():
        setattr(patient, key, value)
    audit.record(
        db=db,
        principal=principal,
        origin=origin,
        action="update",
        resource_type="Patient",
        resource_id=patient.id,
        patient_id=patient.id,
    )
    db.commit()
    return patient


def audit_read(
    *,
    db: Session,
    principal: Principal,
    origin: RequestOrigin,
    resource_type: str,
    resource_id: uuid.UUID | str | None,
    patient_id: uuid.UUID | None,
) -> None:
    audit.record(
        db=db,
        principal=principal,
        origin=origin,
        action="read",
        resource_type=resource_type,
        resource_id=resource_id,
        patient_id=patient_id,
    )
    if db.info.get(AUTOCOMMIT):
        db.flush()  # the INSERT is its own transaction; the connection stays for the read
    else:
        db.commit()


# ---------------------------------------------------------------------- AFOs and devices
def create_afo(
    *,
    db: Session,
    principal: Principal,
    origin: RequestOrigin,
    patient_id: uuid.UUID,
    data: AfoCreate,
) -> Afo:
    patient = get_patient_or_404(db=db, principal=principal, patient_id=patient_id)
    afo = repo.add(
        db=db,
        row=Afo(
            organisation_id=patient.organisation_id, patient_id=patient.id, **data.model_dump()
        ),
    )
    audit.record(
        db=db,
        principal=principal,
        origin=origin,
        action="create",
        resource_type="Afo",
        resource_id=afo.id,
        patient_id=patient.id,
    )
    db.commit()
    return afo


def create_device(
    *,
    db: Session,
    principal: Principal,
    origin: RequestOrigin,
    patient_id: uuid.UUID,
    data: DeviceCreate,
) -> tuple[Device, str]:
    patient = get_patient_or_404(db=db, principal=principal, patient_id=patient_id)
    afo = repo.get_afo(db=db, principal=principal, afo_id=data.afo_id)
    if afo is None or afo.patient_id != patient.id:
        raise ApiError(
            422,
            "afo_id is not an AFO of this patient",
            errors=[{"message": "not an AFO of this patient", "field": "afo_id"}],
        )
    organisation_id, patient_id, afo_id = patient.organisation_id, patient.id, afo.id

    def serial_conflict() -> ApiError | None:
        held = repo.device_with_serial(db=db, organisation_id=organisation_id, serial=data.serial)
        if held is None:
            return None
        return _in_use(what="device", field="serial", label="serial", held=held.serial,
                       holder=held.id, sent=data.serial)  # fmt: skip

    token = new_device_token()
    device = _add_unless_taken(
        db=db,
        row=Device(
            organisation_id=organisation_id,
            patient_id=patient_id,
            afo_id=afo_id,
            serial=data.serial,
            token_hash=token_digest(token),
        ),
        conflict=serial_conflict,
    )
    audit.record(
        db=db,
        principal=principal,
        origin=origin,
        action="create",
        resource_type="Device",
        resource_id=device.id,
        patient_id=patient.id,
    )
    db.commit()
    return device, token


def revoke_device(
    *, db: Session, principal: Principal, origin: RequestOrigin, device_id: uuid.UUID
) -> Device:
    device = repo.get_device(db=db, principal=principal, device_id=device_id)
    if device is None:
        raise not_found("device")
    if device.revoked_at is None:
        device.revoked_at = utcnow()
    audit.record(
        db=db,
        principal=principal,
        origin=origin,
        action="update",
        resource_type="Device",
        resource_id=device.id,
        patient_id=device.patient_id,
    )
    db.commit()
    return device


# ---------------------------------------------------------------------- uploads
def _population_defaults(patient: Patient) -> dict[str, float]:
    """The model's default lumped parameters for this patient's body (scaled to its mass and
    leg length: ``app.model.parameters.default_lumped_parameters``)."""
    from app.analysis.session import subject_anthropometry  # the science side; imported lazily
    from app.model.parameters import default_lumped_parameters

    return default_lumped_parameters(subject_anthropometry(subject_of(patient))).to_dict()


def subject_of(patient: Patient) -> dict[str, Any]:
    subject: dict[str, Any] = {
        "stature_m": patient.stature_m,
        "mass_kg": patient.mass_kg,
        "sex": patient.sex,
    }
    for key in SUBJECT_KEYS[3:]:
        value = getattr(patient, key)
        if value is not None:
            subject[key] = value
    return subject


@dataclass
class UploadOutcome:
    session: GaitSession
    analysis: Analysis
    duplicate: bool


def _parse_recorded_at(metadata: SessionMetadata) -> datetime | None:
    """The session's ``recorded_at``: the file's ``start_time`` in UTC as ``app.imu.io`` read
    it (a value without an offset is UTC; one it cannot read, or that is implausible, is
    refused there with a 422 naming ``start_time``), or None without a start_time."""
    return metadata.start_time_utc


@dataclass
class RecordedAtBackfill:
    """What :func:`backfill_recorded_at` did: the sessions it filled (or, in a dry run, would
    fill) with their start time in UTC, and those it cannot fill with the reason."""

    filled: list[tuple[uuid.UUID, datetime]]
    unfilled: list[tuple[uuid.UUID, str, str]]
    """(session id, source name, reason)."""


def backfill_recorded_at(
    *, db: Session, storage: Storage, settings: Settings, dry_run: bool = False
) -> RecordedAtBackfill:
    """Give each session stored without ``recorded_at`` (uploaded before its file's
    ``start_time`` was read) the start time of its stored file, read by
    :func:`app.imu.io.load_session` as an upload reads it (in UTC; a value without an offset is
    UTC). A session it cannot fill is listed with the reason: its file has no start_time, is
    missing, cannot be read, or does not parse as a session (the file is never changed).
    Each filled session is committed at once, so a run that stops keeps what it did;
    a second run finds only the sessions it could not fill. ``dry_run``: nothing is written."""
    from app.imu.io import SessionLimits, load_session  # the science side; imported lazily

    done = RecordedAtBackfill(filled=[], unfilled=[])
    after: uuid.UUID | None = None
    while batch := repo.sessions_without_recorded_at(db=db, after=after, limit=100):
        after = batch[-1].id
        todo = [(s.id, s.storage_key, s.source_name, s.content_type) for s in batch]
        db.rollback()  # no transaction held open while the files are read
        for session_id, key, source_name, content_type in todo:
            try:
                raw = storage.get(key=key)
            except (StorageError, OSError) as exc:
                reason = (
                    "the stored file is missing"
                    if isinstance(exc.__cause__ or exc, FileNotFoundError)
                    else f"the stored file cannot be read: {getattr(exc, 'strerror', None) or exc}"
                )
                done.unfilled.append((session_id, source_name, reason))
                continue
            try:
                limits = SessionLimits(max_bytes=max(settings.max_upload_bytes, len(raw)),
                                       metadata_text_rule=False)  # as it was accepted
                imu = load_session(
                    raw, source_name=source_name, content_type=content_type, limits=limits
                )
            except InputError as exc:
                reason = f"the stored file does not parse as a session: {exc}"
                done.unfilled.append((session_id, source_name, reason))
                continue
            recorded_at = imu.metadata.start_time_utc
            if recorded_at is None:
                done.unfilled.append((session_id, source_name, "the file has no start_time"))
                continue
            if not dry_run:
                filled = repo.fill_recorded_at(
                    db=db, session_id=session_id, recorded_at=recorded_at
                )
                db.commit()
                if not filled:  # by another run meanwhile
                    continue
            done.filled.append((session_id, recorded_at))
    return done


def _existing_outcome(
    *,
    db: Session,
    principal: Principal,
    dispatcher: Dispatcher,
    settings: Settings,
    session: GaitSession,
    sha256: str,
    idempotency_key: str | None,
) -> UploadOutcome:
    if (
        idempotency_key is not None
        and session.idempotency_key == idempotency_key
        and (session.sha256 != sha256)
    ):
        raise ApiError(
            422,
            "Idempotency-Key was already used for a different file",
            errors=[{"message": "reused with a different body", "field": "Idempotency-Key"}],
        )
    analysis = repo.latest_session_analysis(db=db, principal=principal, session_id=session.id)
    assert analysis is not None  # a session is always created with its analysis
    if analysis.status == "queued" and analysis.dispatched_at is None:
        try:
            dispatcher.send(analysis_id=analysis.id, kind=analysis.kind)
        except Exception as exc:
            raise ServiceUnavailableError(
                "stored, but the job queue is unavailable; the analysis starts when it is back",
                retry_after_s=settings.retry_after_s,
            ) from exc
    return UploadOutcome(session=session, analysis=analysis, duplicate=True)


def accept_upload(
    *,
    db: Session,
    storage: Storage,
    dispatcher: Dispatcher,
    settings: Settings,
    principal: Principal,
    origin: RequestOrigin,
    raw: bytes,
    actor: Principal | None = None,
    content_type: str,
    source_name: str,
    idempotency_key: str | None,
) -> UploadOutcome:
    """Validate, store and queue one uploaded session for the device ``principal`` (``actor``,
    default the device, is who the audit log names: a clinician uploading on its behalf). A
    retry of the same upload (same ``Idempotency-Key`` or same bytes for the same patient)
    returns the existing session."""
    sha256 = hashlib.sha256(raw).hexdigest()
    found = repo.uploading_device(db=db, device_id=principal.id)
    if found is None or found[0].revoked_at is not None:
        raise ApiError(401, "unknown or revoked device token")
    device, patient, afo = found
    readable = Principal(kind="system", id=device.id, organisation_id=device.organisation_id)

    def existing_outcome() -> UploadOutcome | None:
        """The outcome of this upload's earlier (or concurrent) copy, if one is committed."""
        existing = repo.find_uploaded_session(
            db=db, device=device, sha256=sha256, idempotency_key=idempotency_key
        )
        if existing is None:
            return None
        return _existing_outcome(
            db=db,
            principal=readable,
            dispatcher=dispatcher,
            settings=settings,
            session=existing,
            sha256=sha256,
            idempotency_key=idempotency_key,
        )

    earlier = existing_outcome()
    if earlier is not None:
        return earlier

    from app.imu.io import SessionLimits, load_session  # the science side; imported lazily

    imu = load_session(
        raw,
        source_name=source_name,
        content_type=content_type,
        limits=SessionLimits(max_bytes=settings.max_upload_bytes),
    )
    if afo is not None:
        _check_afo_stiffness(afo, whose="the device's AFO",
                             remedy="(or assign the device another AFO) before uploading")
    if imu.metadata.side is not None and imu.metadata.side != patient.afo_side:
        # known now, and the analysis would only fail on it (app.imu.pipeline.extract_cycles)
        raise InputError(
            f"the session was recorded on the {imu.metadata.side} side (metadata 'side'), but "
            f"the patient's AFO is on the {patient.afo_side} side",
            source=source_name,
            **imu.metadata.place("side"),
        )
    key = session_key(organisation_id=device.organisation_id, sha256=sha256)
    meta = {
        "n_samples": imu.n_samples,
        "duration_s": imu.duration_s,
        "sample_rate_hz": imu.sample_rate_hz,
        "device": imu.metadata.to_dict(),
    }
    # one transaction for the session, its analysis (marked dispatched: the task is published
    # right after the commit), the device's last_seen_at and the audit entry
    session = GaitSession(
        organisation_id=device.organisation_id,
        patient_id=patient.id,
        device_id=device.id,
        afo_id=afo.id,
        sha256=sha256,
        size_bytes=len(raw),
        content_type=content_type,
        source_name=source_name,
        storage_key=key,
        idempotency_key=idempotency_key,
        meta=meta,
        recorded_at=_parse_recorded_at(imu.metadata),
    )
    # the rows are written (flushed) before the file is stored, and a file this upload stored
    # is removed again when its rows are not committed: no file without its session. The
    # file is written and the rows committed under the storage key's lock, which a failed
    # upload's clean-up takes too: it cannot remove the file that a concurrent upload of the
    # same bytes found stored and is committing (the lock is taken after the inserts: an
    # identical upload for the same patient waits on the unique index, not on the lock)
    stored_here = False
    try:
        db.add(session)
        db.flush()  # before its analysis (no ORM relationship orders the two inserts)
        analysis = _add_session_analysis(
            db=db,
            dispatcher=dispatcher,
            principal=actor or principal,
            origin=origin,
            device=device,
            patient=patient,
            afo=afo,
            session=session,
        )
        db.flush()
        repo.lock_storage_key(db=db, storage_key=key, after_writes=True)
        stored_here = not storage.exists(key=key)
        storage.put(key=key, data=raw)
        db.commit()
    except BaseException as exc:
        db.rollback()
        if stored_here:
            _discard_uncommitted_file(db=db, storage=storage, key=key)
        if not isinstance(exc, sqlalchemy.exc.IntegrityError):
            raise
        # the same upload committed concurrently: answer with that one
        concurrent = existing_outcome()
        if concurrent is None:
            raise
        return concurrent
    try:
        dispatcher.publish_committed(db=db, analysis=analysis)
    except Exception as exc:
        raise ServiceUnavailableError(
            "stored, but the job queue is unavailable; the analysis starts when it is back",
            retry_after_s=settings.retry_after_s,
        ) from exc
    return UploadOutcome(session=session, analysis=analysis, duplicate=False)


def _discard_uncommitted_file(*, db: Session, storage: Storage, key: str) -> None:
    """Remove the file an upload stored when its rows were rolled back, unless a committed
    session (another upload of the same bytes in the organisation) refers to it; asked under
    the storage key's lock (:func:`repo.lock_storage_key`), so an upload of the same bytes
    that found the file stored commits first and is seen. Best effort: the upload's own error
    is what the client is told."""
    try:
        repo.lock_storage_key(db=db, storage_key=key)
        if not repo.storage_key_in_use(db=db, storage_key=key):
            storage.delete(key=key)
        db.rollback()  # end the read transaction
    except Exception as exc:  # pragma: no cover - the database or the disk failing as well
        log.warning("could not remove the uncommitted upload %s: %s", key, exc)


def _check_afo_stiffness(afo: Afo, *, whose: str, remedy: str) -> None:
    """422 on ``stiffness_nm_per_deg`` for an AFO whose stiffness the model cannot run (one
    stored before the API bounded it)."""
    from app.model.cycle import K_AFO_RANGE_NM_PER_DEG  # the science side; imported lazily

    lo, hi = K_AFO_RANGE_NM_PER_DEG
    if not lo <= afo.stiffness_nm_per_deg <= hi:
        raise ApiError(
            422,
            f"{whose} '{afo.label}' has a stiffness of {afo.stiffness_nm_per_deg:g} Nm/deg, "
            f"outside the model's range {lo:g}-{hi:g} Nm/deg; correct the AFO's stiffness "
            f"{remedy}",
            errors=[{"message": "AFO stiffness outside the model's range",
                     "field": "stiffness_nm_per_deg"}],
        )


def _session_analysis_parameters(patient: Patient, afo: Afo) -> dict[str, Any]:
    """What a session analysis runs on: the patient's body and AFO side as recorded now and
    the stiffness of the AFO worn in the session (the worker reads nothing else)."""
    return {
        "subject": subject_of(patient),
        "k_afo_nm_per_deg": afo.stiffness_nm_per_deg,
        "afo_side": patient.afo_side,
        "afo_id": str(afo.id),
        "seed": 0,
    }


def _add_session_analysis(
    *,
    db: Session,
    dispatcher: Dispatcher,
    principal: Principal,
    origin: RequestOrigin,
    device: Device,
    patient: Patient,
    afo: Afo,
    session: GaitSession,
) -> Analysis:
    """The session's analysis (marked dispatched: the task is published right after the
    commit), the device's last_seen_at and the audit entry, in the session's transaction."""
    now = utcnow()
    analysis = Analysis(
        organisation_id=device.organisation_id,
        patient_id=patient.id,
        session_id=session.id,
        kind="session",
        model_version=model_version(),
        parameters=_session_analysis_parameters(patient, afo),
        **dispatcher.lease(now),
    )
    db.add(analysis)
    device.last_seen_at = now
    audit.record(
        db=db,
        principal=principal,
        origin=origin,
        action="create",
        resource_type="Session",
        resource_id=session.id,
        patient_id=patient.id,
    )
    return analysis


def _queue(
    *, db: Session, dispatcher: Dispatcher, settings: Settings, principal: Principal,
    origin: RequestOrigin, analysis: Analysis, audited_as: str,
) -> None:
    """Store a new patient analysis with its audit entry (``create`` of ``audited_as``) and
    send its task once committed (503 when the queue is down: the rows stay, the reaper sends
    it later)."""
    repo.add(db=db, row=analysis)
    audit.record(
        db=db,
        principal=principal,
        origin=origin,
        action="create",
        resource_type=audited_as,
        resource_id=analysis.id,
        patient_id=analysis.patient_id,
    )
    dispatcher.send_after_commit(db=db, analysis=analysis)
    commit_and_dispatch(db=db, settings=settings)


# ---------------------------------------------------------------------- re-analysis
def _reanalysis_reason(latest: Analysis | None, parameters: dict[str, Any]) -> str | None:
    """Why a new analysis on ``parameters`` (by this build) would differ from ``latest``, in
    words, or None when it would repeat a succeeded one (the analysis is deterministic)."""
    from app.analysis.session import failed_on_its_file  # the science side; imported lazily

    if latest is None:
        return "the session has no analysis"
    body = _analysed_for_another_body(latest, parameters["subject"],
                                      afo_side=parameters["afo_side"])
    reasons = [body] if body else []
    k_then = (latest.parameters or {}).get("k_afo_nm_per_deg")
    k_now = parameters["k_afo_nm_per_deg"]
    if k_then is not None and k_then != k_now:  # corrected in the database: no route changes it
        reasons.append(f"k_afo_nm_per_deg {k_then:g} then, {k_now:g} now")
    if latest.model_version != model_version():
        reasons.append(f"model {latest.model_version} then, {model_version()} now")
    if reasons:
        return "; ".join(reasons)
    if latest.status == "failed" and not failed_on_its_file(latest.error):
        return "its latest analysis failed"  # a time limit or a lost worker: may not repeat
    return None


def reanalysis_reason(
    *, db: Session, principal: Principal, session: GaitSession, patient: Patient,
    latest: Analysis | None,
) -> str | None:
    """What analysing the session again now would change (:func:`_reanalysis_reason`), or None
    when it would repeat its latest analysis or one is queued or running: whether the
    dashboard offers it."""
    if latest is not None and latest.status in IN_FLIGHT:
        return None
    afo = repo.get_afo(db=db, principal=principal, afo_id=session.afo_id)
    if afo is None:  # pragma: no cover - an AFO is never deleted while a session refers to it
        return None
    return _reanalysis_reason(latest, _session_analysis_parameters(patient, afo))


def reanalyse_session(
    *,
    db: Session,
    dispatcher: Dispatcher,
    settings: Settings,
    principal: Principal,
    origin: RequestOrigin,
    session_id: uuid.UUID,
) -> tuple[Analysis, str]:
    """Queue a new analysis of a stored session for the patient's record as it is now (a
    corrected stature, mass or segment, a changed AFO side, a newer model), and why it was
    needed. The earlier analyses are kept; reads use the newest succeeded one. 409 while one
    is queued or running, or when the new one would repeat the latest (same body, AFO side and
    stiffness, same model: its results, or its failure on the file); 422 when the session
    cannot be analysed for the record (recorded on the other side than the AFO now is, or an
    AFO stiffness outside the model's range)."""
    session = repo.get_session(db=db, principal=principal, session_id=session_id)
    if session is None:
        raise not_found("session")
    repo.lock_session(db=db, session_id=session.id)  # one new analysis for concurrent requests
    patient = get_patient_or_404(db=db, principal=principal, patient_id=session.patient_id)
    latest = repo.latest_session_analysis(db=db, principal=principal, session_id=session.id)
    if latest is not None and latest.status in IN_FLIGHT:
        raise ApiError(
            409,
            f"the session's analysis is {latest.status} ({latest.progress:.0f} %); re-analyse "
            f"when it has finished (poll /api/v1/analyses/{latest.id})",
            headers={"Retry-After": "2"},
        )
    afo = repo.get_afo(db=db, principal=principal, afo_id=session.afo_id)
    if afo is None:  # pragma: no cover - an AFO is never deleted while a session refers to it
        raise not_found("AFO of the session")
    _check_afo_stiffness(afo, whose="the AFO worn in the session",
                         remedy="before re-analysing")
    recorded_side = ((session.meta or {}).get("device") or {}).get("side")
    if recorded_side is not None and recorded_side != patient.afo_side:
        message = (f"the session was recorded on the {recorded_side} side (its metadata "
                   f"'side'), but the patient's AFO is now on the {patient.afo_side} side: "
                   f"a session is analysed on the AFO side's shank")
        raise ApiError(422, message, errors=[{"message": "recorded on the other side",
                                              "field": "afo_side"}])
    parameters = _session_analysis_parameters(patient, afo)
    reason = _reanalysis_reason(latest, parameters)
    if reason is None:
        assert latest is not None
        if latest.status == "failed":
            raise ApiError(
                409,
                f"analysis {latest.id} failed on the session's file ({latest.error}); the "
                f"analysis is deterministic, so for the same record and model "
                f"({latest.model_version}) a new one would fail the same way",
                errors=[{"message": "failed on the file for the record as it is"}],
            )
        raise ApiError(
            409,
            f"analysis {latest.id} already analysed the session for the patient's record as it "
            f"is now, with this model ({latest.model_version}); the analysis is deterministic, "
            f"so a new one would give the same results",
            errors=[{"message": "already analysed for the record as it is"}],
        )
    analysis = Analysis(
        organisation_id=patient.organisation_id,
        patient_id=patient.id,
        session_id=session.id,
        kind="session",
        model_version=model_version(),
        parameters=parameters,
    )
    _queue(db=db, dispatcher=dispatcher, settings=settings, principal=principal,
           origin=origin, analysis=analysis, audited_as="SessionReanalysis")
    return analysis, reason


# ---------------------------------------------------------------------- what-if
def fitted_parameters(
    *, db: Session, principal: Principal, patient: Patient, session_id: uuid.UUID | None
) -> tuple[dict[str, float] | None, str, dict[str, Any] | None]:
    """The patient's lumped parameters for a what-if: the mean over the feasible cycles of
    the given (or else the latest analysed) session, or None (the model's defaults); where they
    came from; and that session's baseline (its AFO stiffness and what the IMU measured,
    ``session_targets``, None when nothing usable was measured) for the current stiffness and
    the calibration, or None."""
    from app.analysis.whatif import (  # the science side; imported lazily
        mean_lumped_parameters,
        session_targets,
    )

    rows = repo.patient_summaries(db=db, principal=principal, patient_id=patient.id)
    candidates = [s for s, m in reversed(rows) if session_id is None or s.id == session_id]
    skipped = 0
    for session in candidates:
        analysis = repo.latest_session_analysis(
            db=db, principal=principal, session_id=session.id, status="succeeded"
        )
        if analysis is None:
            continue
        differs = analysed_for_another_body(analysis, patient)
        if differs and session_id is not None:
            message = (f"session {session_id} was analysed for another body or AFO side than "
                       f"the patient's record now gives ({differs}): its fitted lumped "
                       f"parameters are not this patient's (send lumped_parameters_basis: "
                       f"population_defaults to predict from the model's defaults for the "
                       f"record as it is)")
            raise ApiError(422, message, errors=[{"message": ANALYSED_FOR_ANOTHER_BODY,
                                                  "field": "session_id"}])
        if differs:  # the latest such session is not the patient as recorded now
            skipped += 1
            continue
        cycles = [c.result for c in repo.cycle_results(db=db, principal=principal,
                                                         analysis_id=analysis.id)]
        mean, n = mean_lumped_parameters(cycles)
        if mean is not None:
            targets = session_targets(cycles)
            k_afo = (analysis.parameters or {}).get("k_afo_nm_per_deg")
            baseline = (
                {"session_id": str(session.id), "k_afo_nm_per_deg": float(k_afo),
                 "targets": targets or None}
                if isinstance(k_afo, (int, float)) else None
            )
            return mean, f"mean of {n} feasible cycles of session {session.id}", baseline
    others = (f"; {skipped} analysed session{'s' if skipped > 1 else ''} skipped: analysed "
              f"for another body or AFO side than the patient's record now gives"
              if skipped else "")
    return None, ("model defaults scaled to the patient's mass and leg length (no analysed "
                  f"session with feasible cycles{others})"), None


ANALYSED_FOR_ANOTHER_BODY = "analysed for another body or AFO side"
"""The ``errors[].message`` of that refusal (the dashboard offers the population defaults on
it; the problem's ``detail`` says what differs)."""


def _analysed_for_another_body(
    analysis: Analysis, now: dict[str, Any], *, afo_side: str | None
) -> str | None:
    """What differs between the body and AFO side a session analysis was run for (its
    ``parameters.subject`` and ``afo_side``) and the patient's record now (``now``:
    :func:`subject_of` the patient, and its ``afo_side``; a stature corrected or a side changed
    by a PATCH since), in words; None when nothing does, or for an analysis that did not
    record them. ``afo_side`` None: the side is not compared."""
    recorded = analysis.parameters or {}
    subject, side = recorded.get("subject"), recorded.get("afo_side")
    differs = [f"{key} {subject.get(key)} then, {now.get(key)} now"
               for key in sorted(set(subject) | set(now)) if subject.get(key) != now.get(key)
               ] if isinstance(subject, dict) else []
    if afo_side is not None and side is not None and side != afo_side:
        differs.append(f"afo_side {side} then, {afo_side} now")
    return "; ".join(differs) or None


def analysed_for_another_body(analysis: Analysis, patient: Patient) -> str | None:
    """:func:`_analysed_for_another_body` for the patient's record as it is now."""
    return _analysed_for_another_body(analysis, subject_of(patient), afo_side=patient.afo_side)


def _with_current_stiffness(
    values: list[float], *, db: Session, principal: Principal,
    session: GaitSession | None, baseline: dict[str, Any] | None,
) -> list[float]:
    """The default sweep with the patient's current AFO stiffness among its points (the
    stiffness of the chosen ``session``'s AFO, else of the session the parameters came from),
    so the current gait is a computed point, not the nearest neighbour of one."""
    from app.model.cycle import K_AFO_RANGE_NM_PER_DEG  # the science side; imported lazily

    current: float | None = None
    if session is not None:
        afo = repo.get_afo(db=db, principal=principal, afo_id=session.afo_id)
        current = afo.stiffness_nm_per_deg if afo else None
    elif baseline is not None:
        current = baseline.get("k_afo_nm_per_deg")
    lo, hi = K_AFO_RANGE_NM_PER_DEG
    if current is None or not lo <= current <= hi:  # outside the model's range: the default
        return values
    return sorted({*values, float(current)})


def _no_fitted_parameters(session_id: uuid.UUID, why: str) -> ApiError:
    message = (f"session {session_id} has {why}; it has no fitted lumped parameters (send "
               f"lumped_parameters_basis: population_defaults to predict from the model's "
               f"defaults)")
    return ApiError(422, message, errors=[{"message": message, "field": "session_id"}])


def _check_whatif_session(*, db: Session, principal: Principal, session_id: uuid.UUID) -> None:
    """A chosen session must have an analysis that can have fitted parameters: 409 while it
    is queued or running, 422 when there is none or it failed (never a silent fall-back to the
    model defaults). Whether a succeeded one has feasible cycles is :func:`fitted_parameters`'
    to find (one read of its cycle results); ``create_whatif`` answers 422 when it found none."""
    latest = repo.latest_session_analysis(db=db, principal=principal, session_id=session_id)
    if latest is not None and latest.status in IN_FLIGHT:
        raise ApiError(
            409,
            f"the analysis of session {session_id} is {latest.status} "
            f"({latest.progress:.0f} %); retry when it has succeeded (poll "
            f"/api/v1/analyses/{latest.id})",
            errors=[{"message": f"analysis {latest.status}", "field": "session_id"}],
            headers={"Retry-After": "2"},
        )
    succeeded = repo.latest_session_analysis(
        db=db, principal=principal, session_id=session_id, status="succeeded"
    )
    if succeeded is None:
        why = "no analysis" if latest is None else f"a {latest.status} analysis"
        raise _no_fitted_parameters(session_id, why)


def create_whatif(
    *,
    db: Session,
    dispatcher: Dispatcher,
    settings: Settings,
    principal: Principal,
    origin: RequestOrigin,
    patient_id: uuid.UUID,
    data: WhatifCreate,
) -> Analysis:
    from app.analysis.whatif import validate_request  # the science side; imported lazily

    patient = get_patient_or_404(db=db, principal=principal, patient_id=patient_id)
    try:
        values, weights = validate_request(
            data.stiffnesses_nm_per_deg, data.objective, patient.afo_side, data.weights,
            data.adaptation or "none",
        )
    except InputError as exc:  # name the API's fields, not the function's arguments
        raise exc.renamed(
            lambda f: "stiffnesses_nm_per_deg" if f == "k_afo_values" else f
        ) from None
    session_id = data.session_id
    session = None
    if session_id is not None:
        session = repo.get_session(db=db, principal=principal, session_id=session_id)
        if session is None or session.patient_id != patient.id:
            raise ApiError(
                422,
                "session_id is not a session of this patient",
                errors=[{"message": "not a session of this patient", "field": "session_id"}],
            )
    if data.lumped_parameters_basis == "population_defaults":  # never the patient's fit
        params, baseline = None, None
        params_source = ("model defaults scaled to the patient's mass and leg length "
                         "(population defaults requested)")
    else:
        if session_id is not None:
            _check_whatif_session(db=db, principal=principal, session_id=session_id)
        params, params_source, baseline = fitted_parameters(
            db=db, principal=principal, patient=patient, session_id=session_id
        )
        if session_id is not None and params is None:
            raise _no_fitted_parameters(session_id, "an analysis with no feasible cycles")
    if data.stiffnesses_nm_per_deg is None:
        values = _with_current_stiffness(
            values, db=db, principal=principal, session=session, baseline=baseline
        )
    # the defaults are resolved now, so the analysis records the parameters it will run on and a
    # sweep queued across a change of the defaults is not computed with two sets
    resolved_defaults = None if params is not None else _population_defaults(patient)
    adaptation = data.adaptation or ("minimal" if params is not None else "none")
    if adaptation != "minimal" or not (baseline and baseline["targets"]):
        baseline = None  # held fixed, or nothing measured: no calibration to the session
    analysis = Analysis(
        organisation_id=patient.organisation_id,
        patient_id=patient.id,
        session_id=session_id,
        kind="whatif",
        model_version=model_version(),
        parameters={
            "subject": subject_of(patient),
            "afo_side": patient.afo_side,
            "k_afo_values": values,
            "objective": data.objective,
            "weights": weights,
            "session_id": None if session_id is None else str(session_id),
            "lumped_parameters": params,
            "lumped_parameters_defaults": resolved_defaults,
            "lumped_parameters_source": params_source,
            "adaptation": adaptation,
            "session_baseline": baseline,
        },
        n_tasks=len(values),
    )
    _queue(db=db, dispatcher=dispatcher, settings=settings, principal=principal,
           origin=origin, analysis=analysis, audited_as="WhatIf")
    return analysis


# ---------------------------------------------------------------------- simulation jobs
def _request_field(field: str | None) -> str | None:
    """The request's name of a field the model names (``k_afo``, ``theta_deg[0]``)."""
    if field is None:
        return None
    if field == "k_afo":
        return "k_afo_nm_per_deg"
    match = re.fullmatch(r"(theta_deg|thetadot_deg_s)\[(\d+)\]", field)
    if match:  # as pydantic names a list entry of the body
        return f"initial_state.{match[1]}.{match[2]}"
    return field


def validate_simulation(data: SimulateRequest) -> None:
    """The checks the worker would make, made before anything is queued (422 on bad input,
    naming the request's fields: ``k_afo_nm_per_deg``, ``params.k_112``)."""
    from app.model.cycle import validate_common  # the science side; imported lazily
    from app.model.parameters import LumpedParameters

    try:
        validate_common(data.k_afo_nm_per_deg, data.afo_side, data.start_side)
    except InputError as exc:
        raise exc.renamed(_request_field) from None
    try:
        LumpedParameters.from_dict(data.params or {})
    except InputError as exc:
        raise exc.renamed(lambda f: f"params.{f}" if f else "params") from None


def simulate_now(data: SimulateRequest) -> dict[str, Any]:
    """One forward pass from the request's initial state, answered at once: the checks of
    :func:`validate_simulation`, then :func:`run_simulation` (its errors naming the request's
    fields, ``initial_state.theta_deg.0``)."""
    validate_simulation(data)
    try:
        return run_simulation(data.model_dump(mode="json"))
    except InputError as exc:
        raise exc.renamed(_request_field) from None


def run_simulation(parameters: dict[str, Any]) -> dict[str, Any]:
    """The ``afogait simulate --json`` document of a validated request (its ``model_dump``)."""
    from app.model.anthropometry import anthropometry_from_stature
    from app.model.cycle import simulate
    from app.model.parameters import lumped_parameters_for

    anthropometry = anthropometry_from_stature(
        parameters["stature_m"], parameters["mass_kg"], parameters["sex"]
    )
    initial = parameters.get("initial_state")
    result = simulate(
        anthropometry,
        lumped_parameters_for(anthropometry, parameters.get("params")),
        k_afo_nm_per_deg=parameters["k_afo_nm_per_deg"],
        afo_side=parameters["afo_side"],
        start_side=parameters["start_side"],
        initial_state=dict(initial) if initial else None,
        output_dt_s=parameters["output_dt_s"],
    )
    return result.to_dict()


def create_simulation(
    *,
    db: Session,
    dispatcher: Dispatcher,
    settings: Settings,
    principal: Principal,
    data: SimulateRequest,
) -> Analysis:
    """Queue a periodic-search simulation (an analysis of kind ``simulate``, no patient) for
    the worker; at most :data:`SIMULATIONS_IN_FLIGHT_PER_ORGANISATION` at once."""
    validate_simulation(data)
    in_flight = repo.count_analyses(
        db=db, principal=principal, kind="simulate", statuses=IN_FLIGHT
    )
    if in_flight >= SIMULATIONS_IN_FLIGHT_PER_ORGANISATION:
        raise ApiError(
            429,
            f"{in_flight} simulations of this organisation are queued or running (at most "
            f"{SIMULATIONS_IN_FLIGHT_PER_ORGANISATION}); retry when one has finished",
            headers={"Retry-After": str(settings.retry_after_s)},
        )
    analysis = repo.add(
        db=db,
        row=Analysis(
            organisation_id=principal.organisation_id,
            kind="simulate",
            model_version=model_version(),
            parameters=data.model_dump(mode="json"),
            n_tasks=1,
        ),
    )
    dispatcher.send_after_commit(db=db, analysis=analysis)
    commit_and_dispatch(db=db, settings=settings)
    return analysis
