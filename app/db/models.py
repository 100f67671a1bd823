"""SQLAlchemy 2 models. Every tenant-owned row carries ``organisation_id`` so that repositories
can filter each statement by the caller's organisation before anything else touches it."""

from __future__ import annotations

import uuid
from datetime import UTC, datetime
from typing import Any, ClassVar

import sqlalchemy as sa
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, validates
from sqlalchemy.types import TypeDecorator

NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def utcnow() -> datetime:
    return datetime.now(UTC)


def fold_identifier(value: str) -> str:
    """An MRN or serial as its uniqueness compares it: Unicode case folding
    (:meth:`str.casefold`), done in Python so SQLite and PostgreSQL agree ('ÄB-1' is 'äb-1';
    'STRASSE' is 'straße', as casefold folds 'ß' to 'ss')."""
    return value.casefold()


FOLD_GROWTH = 3
"""The most characters :meth:`str.casefold` writes for one ('ß' is 'ss', 'ΐ' U+0390 three
code points): a folded column holds this many times its identifier's length (migration
0006)."""


class UTCDateTime(TypeDecorator[datetime]):
    """Timezone-aware UTC datetimes on PostgreSQL and on SQLite (which stores them naive)."""

    impl = sa.DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: sa.Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetime")
        return value.astimezone(UTC)

    def process_result_value(self, value: datetime | None, dialect: sa.Dialect) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


class Base(DeclarativeBase):
    metadata = sa.MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map: ClassVar[dict[Any, Any]] = {
        datetime: UTCDateTime(),
        dict[str, Any]: sa.JSON(),
        uuid.UUID: sa.Uuid(),
    }


def _id() -> Mapped[uuid.UUID]:
    return mapped_column(primary_key=True, default=uuid.uuid4)


def _org() -> Mapped[uuid.UUID]:
    return mapped_column(sa.ForeignKey("organisations.id", ondelete="CASCADE"), index=True)


def _created() -> Mapped[datetime]:
    return mapped_column(default=utcnow)


class Organisation(Base):
    __tablename__ = "organisations"
    id: Mapped[uuid.UUID] = _id()
    name: Mapped[str] = mapped_column(sa.String(200), unique=True)
    created_at: Mapped[datetime] = _created()


class User(Base):
    __tablename__ = "users"
    id: Mapped[uuid.UUID] = _id()
    organisation_id: Mapped[uuid.UUID] = _org()
    email: Mapped[str] = mapped_column(sa.String(320), unique=True)
    password_hash: Mapped[str] = mapped_column(sa.String(200))
    role: Mapped[str] = mapped_column(sa.String(20))
    is_active: Mapped[bool] = mapped_column(default=True)
    failed_logins: Mapped[int] = mapped_column(default=0)
    locked_until: Mapped[datetime | None] = mapped_column(default=None)
    created_at: Mapped[datetime] = _created()
    __table_args__ = (sa.CheckConstraint("role IN ('admin', 'clinician')", name="role"),)


class ApiClient(Base):
    """An EHR system using OAuth2 client credentials (read-only scopes)."""

    __tablename__ = "api_clients"
    id: Mapped[uuid.UUID] = _id()
    organisation_id: Mapped[uuid.UUID] = _org()
    name: Mapped[str] = mapped_column(sa.String(200))
    client_id: Mapped[str] = mapped_column(sa.String(64), unique=True)
    secret_hash: Mapped[str] = mapped_column(sa.String(200))
    scopes: Mapped[str] = mapped_column(sa.String(500))
    revoked_at: Mapped[datetime | None] = mapped_column(default=None)
    created_at: Mapped[datetime] = _created()


class Patient(Base):
    __tablename__ = "patients"
    id: Mapped[uuid.UUID] = _id()
    organisation_id: Mapped[uuid.UUID] = _org()
    mrn: Mapped[str] = mapped_column(sa.String(64))
    mrn_folded: Mapped[str] = mapped_column(sa.String(FOLD_GROWTH * 64))
    """``mrn.casefold()``, set whenever ``mrn`` is (:func:`fold_identifier`)."""
    display_name: Mapped[str] = mapped_column(sa.String(200))
    stature_m: Mapped[float]
    mass_kg: Mapped[float]
    sex: Mapped[str] = mapped_column(sa.String(10))
    afo_side: Mapped[str] = mapped_column(sa.String(10))
    upper_leg_m: Mapped[float | None] = mapped_column(default=None)
    lower_leg_m: Mapped[float | None] = mapped_column(default=None)
    ankle_height_m: Mapped[float | None] = mapped_column(default=None)
    foot_length_m: Mapped[float | None] = mapped_column(default=None)
    created_at: Mapped[datetime] = _created()
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)
    __table_args__ = (
        # an MRN is typed by people and EHRs match it ignoring case: 'ab123' is 'AB123',
        # 'ÄB-1' is 'äb-1' (repository.patient_with_mrn looks it up the same way)
        sa.UniqueConstraint("organisation_id", "mrn_folded"),
        sa.CheckConstraint("sex IN ('female', 'male')", name="sex"),
        sa.CheckConstraint("afo_side IN ('left', 'right')", name="afo_side"),
    )

    @validates("mrn")
    def _fold_mrn(self, _key: str, mrn: str) -> str:
        self.mrn_folded = fold_identifier(mrn)
        return mrn


class Afo(Base):
    __tablename__ = "afos"
    id: Mapped[uuid.UUID] = _id()
    organisation_id: Mapped[uuid.UUID] = _org()
    patient_id: Mapped[uuid.UUID] = mapped_column(
        sa.ForeignKey("patients.id", ondelete="CASCADE"), index=True
    )
    label: Mapped[str] = mapped_column(sa.String(200))
    stiffness_nm_per_deg: Mapped[float]
    source: Mapped[str | None] = mapped_column(sa.String(200), default=None)
    created_at: Mapped[datetime] = _created()


class Device(Base):
    __tablename__ = "devices"
    id: Mapped[uuid.UUID] = _id()
    organisation_id: Mapped[uuid.UUID] = _org()
    patient_id: Mapped[uuid.UUID] = mapped_column(
        sa.ForeignKey("patients.id", ondelete="CASCADE"), index=True
    )
    afo_id: Mapped[uuid.UUID] = mapped_column(sa.ForeignKey("afos.id", ondelete="CASCADE"))
    serial: Mapped[str] = mapped_column(sa.String(100))
    serial_folded: Mapped[str] = mapped_column(sa.String(FOLD_GROWTH * 100))
    """``serial.casefold()``, set whenever ``serial`` is (:func:`fold_identifier`)."""
    token_hash: Mapped[str] = mapped_column(sa.String(64), unique=True)
    revoked_at: Mapped[datetime | None] = mapped_column(default=None)
    last_seen_at: Mapped[datetime | None] = mapped_column(default=None)
    created_at: Mapped[datetime] = _created()
    __table_args__ = (
        # a serial is printed on a label and typed by people: 'ab-12' is 'AB-12'
        # (repository.device_with_serial looks it up the same way)
        sa.UniqueConstraint("organisation_id", "serial_folded"),
    )

    @validates("serial")
    def _fold_serial(self, _key: str, serial: str) -> str:
        self.serial_folded = fold_identifier(serial)
        return serial


class GaitSession(Base):
    """One uploaded walking session; the raw bytes live in storage under ``storage_key``."""

    __tablename__ = "sessions"
    id: Mapped[uuid.UUID] = _id()
    organisation_id: Mapped[uuid.UUID] = _org()
    patient_id: Mapped[uuid.UUID] = mapped_column(
        sa.ForeignKey("patients.id", ondelete="CASCADE"), index=True
    )
    device_id: Mapped[uuid.UUID] = mapped_column(sa.ForeignKey("devices.id", ondelete="CASCADE"))
    afo_id: Mapped[uuid.UUID] = mapped_column(sa.ForeignKey("afos.id", ondelete="CASCADE"))
    sha256: Mapped[str] = mapped_column(sa.String(64))
    size_bytes: Mapped[int]
    content_type: Mapped[str] = mapped_column(sa.String(100))
    source_name: Mapped[str] = mapped_column(sa.String(300))
    storage_key: Mapped[str] = mapped_column(sa.String(500))
    idempotency_key: Mapped[str | None] = mapped_column(sa.String(200), default=None)
    meta: Mapped[dict[str, Any]] = mapped_column(default=dict)
    recorded_at: Mapped[datetime | None] = mapped_column(default=None)
    uploaded_at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
    __table_args__ = (
        sa.UniqueConstraint("patient_id", "sha256"),
        sa.UniqueConstraint("device_id", "idempotency_key"),
    )


class Analysis(Base):
    """A unit of background work (a session analysis, a what-if sweep or a simulation job).
    This row, not the broker, is the source of truth for status and progress."""

    __tablename__ = "analyses"
    id: Mapped[uuid.UUID] = _id()
    organisation_id: Mapped[uuid.UUID] = _org()
    patient_id: Mapped[uuid.UUID | None] = mapped_column(
        sa.ForeignKey("patients.id", ondelete="CASCADE"), index=True, default=None
    )  # None for a simulation job (a model run for inputs typed in, no patient's data)
    session_id: Mapped[uuid.UUID | None] = mapped_column(
        sa.ForeignKey("sessions.id", ondelete="CASCADE"), index=True, default=None
    )
    kind: Mapped[str] = mapped_column(sa.String(20))
    status: Mapped[str] = mapped_column(sa.String(20), default="queued", index=True)
    progress: Mapped[float] = mapped_column(default=0.0)
    stage: Mapped[str | None] = mapped_column(sa.String(200), default=None)
    error: Mapped[str | None] = mapped_column(sa.Text, default=None)
    model_version: Mapped[str] = mapped_column(sa.String(50))
    parameters: Mapped[dict[str, Any]] = mapped_column(default=dict)
    n_tasks: Mapped[int | None] = mapped_column(default=None)
    result: Mapped[dict[str, Any] | None] = mapped_column(default=None)
    attempts: Mapped[int] = mapped_column(default=0)
    created_at: Mapped[datetime] = _created()
    dispatched_at: Mapped[datetime | None] = mapped_column(default=None)
    started_at: Mapped[datetime | None] = mapped_column(default=None)
    finished_at: Mapped[datetime | None] = mapped_column(default=None)
    lease_expires_at: Mapped[datetime | None] = mapped_column(default=None)
    timings: Mapped[dict[str, Any]] = mapped_column(default=dict)
    __table_args__ = (
        sa.CheckConstraint("status IN ('queued', 'running', 'succeeded', 'failed')", name="status"),
        sa.CheckConstraint("kind IN ('session', 'whatif', 'simulate')", name="kind"),
        sa.CheckConstraint("kind = 'simulate' OR patient_id IS NOT NULL", name="patient"),
        sa.CheckConstraint("progress >= 0 AND progress <= 100", name="progress"),
    )


class CycleResult(Base):
    __tablename__ = "cycle_results"
    id: Mapped[uuid.UUID] = _id()
    organisation_id: Mapped[uuid.UUID] = _org()
    analysis_id: Mapped[uuid.UUID] = mapped_column(
        sa.ForeignKey("analyses.id", ondelete="CASCADE"), index=True
    )
    index: Mapped[int]
    result: Mapped[dict[str, Any]]
    trajectory: Mapped[dict[str, Any] | None] = mapped_column(default=None)
    created_at: Mapped[datetime] = _created()
    __table_args__ = (sa.UniqueConstraint("analysis_id", "index"),)


class SessionSummary(Base):
    __tablename__ = "session_summaries"
    id: Mapped[uuid.UUID] = _id()
    organisation_id: Mapped[uuid.UUID] = _org()
    analysis_id: Mapped[uuid.UUID] = mapped_column(
        sa.ForeignKey("analyses.id", ondelete="CASCADE"), unique=True
    )
    session_id: Mapped[uuid.UUID] = mapped_column(
        sa.ForeignKey("sessions.id", ondelete="CASCADE"), index=True
    )
    summary: Mapped[dict[str, Any]]
    created_at: Mapped[datetime] = _created()


class WhatifPrediction(Base):
    __tablename__ = "whatif_predictions"
    id: Mapped[uuid.UUID] = _id()
    organisation_id: Mapped[uuid.UUID] = _org()
    analysis_id: Mapped[uuid.UUID] = mapped_column(
        sa.ForeignKey("analyses.id", ondelete="CASCADE"), index=True
    )
    index: Mapped[int]
    k_afo_nm_per_deg: Mapped[float]
    result: Mapped[dict[str, Any]]
    created_at: Mapped[datetime] = _created()
    __table_args__ = (sa.UniqueConstraint("analysis_id", "index"),)


class AuditEvent(Base):
    """Who read or wrote which patient data, when and from where."""

    __tablename__ = "audit_events"
    id: Mapped[uuid.UUID] = _id()
    at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
    organisation_id: Mapped[uuid.UUID | None] = mapped_column(default=None, index=True)
    actor_kind: Mapped[str] = mapped_column(sa.String(20))
    actor_id: Mapped[str | None] = mapped_column(sa.String(64), default=None)
    action: Mapped[str] = mapped_column(sa.String(20))
    resource_type: Mapped[str] = mapped_column(sa.String(50))
    resource_id: Mapped[str | None] = mapped_column(sa.String(64), default=None)
    patient_id: Mapped[uuid.UUID | None] = mapped_column(default=None, index=True)
    client_ip: Mapped[str | None] = mapped_column(sa.String(64), default=None)
    route: Mapped[str | None] = mapped_column(sa.String(200), default=None)
