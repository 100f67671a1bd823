"""devices: a serial is unique in its organisation ignoring case ('ab-12' is 'AB-12')

A device serial is printed on the IMU's label and typed by people, who do not keep its case.
The exact-match unique constraint on (organisation_id, serial) becomes a unique index on
(organisation_id, lower(serial)), as migration 0003 did for MRNs. Devices already registered
under serials that differ only by case are not merged (each has its own token and sessions):
the upgrade stops before changing anything and names them.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-24 22:30:00
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator, Sequence
from typing import Any

import sqlalchemy as sa
from alembic import op

from app.errors import InputError, Problem

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

INDEX = "uq_devices_organisation_id_lower_serial"
CONSTRAINT = "uq_devices_organisation_id_serial"
SHOWN = 20
"""How many groups of case-duplicates the refusal names (the rest are counted)."""


def case_duplicates(conn: sa.Connection) -> dict[tuple[str, str], list[sa.Row[tuple[str, ...]]]]:
    """Per (organisation, case-folded serial) held by more than one device: each device's id,
    patient id and serial, oldest first. Grouped by the database's own ``lower()``, as the
    unique index compares (PostgreSQL folds 'İ1' to 'i1', Python's ``str.lower`` to 'i̇1')."""
    rows = conn.execute(
        sa.text(
            "SELECT d.organisation_id, d.id, d.patient_id, d.serial, f.folded FROM devices d"
            " JOIN (SELECT organisation_id, lower(serial) AS folded FROM devices"
            " GROUP BY organisation_id, lower(serial) HAVING count(*) > 1"
            ") f ON f.organisation_id = d.organisation_id AND f.folded = lower(d.serial)"
            " ORDER BY d.organisation_id, f.folded, d.created_at, d.id"
        ).columns(  # ids as UUIDs: SQLite stores them as hex
            organisation_id=sa.Uuid,
            id=sa.Uuid,
            patient_id=sa.Uuid,
            serial=sa.String,
            folded=sa.String,
        )
    ).all()
    groups: dict[tuple[str, str], list[sa.Row[tuple[str, ...]]]] = {}
    for row in rows:
        groups.setdefault((str(row.organisation_id), row.folded), []).append(row)
    return groups


def upgrade() -> None:
    groups = case_duplicates(op.get_bind())
    if groups:
        named = list(groups.items())[:SHOWN]
        problems = [
            Problem(
                f"organisation {org}: "
                + ", ".join(
                    f"device {d.id} (patient {d.patient_id}) has {d.serial!r}" for d in devices
                )
                + " (the same serial ignoring case)",
                source="table devices",
                column="serial",
            )
            for (org, _), devices in named
        ]
        if len(groups) > SHOWN:
            more = len(groups) - SHOWN
            problems.append(Problem(f"and {more} more such serial{'s' if more > 1 else ''}"))
        raise InputError(
            f"migration 0004 (device serials unique ignoring case) stopped before changing "
            f"anything: {len(groups)} serial(s) are held by more than one device of an "
            f"organisation under spellings that differ only by case; give all but one device "
            f"of each a distinct serial (or delete the devices registered twice), then upgrade "
            f"again",
            problems=problems,
        )
    with _devices_batch() as batch:
        batch.drop_constraint(CONSTRAINT, type_="unique")
    op.create_index(INDEX, "devices", ["organisation_id", sa.text("lower(serial)")], unique=True)


@contextlib.contextmanager
def _devices_batch() -> Iterator[Any]:
    """``op.batch_alter_table("devices")`` without SQLAlchemy's warning about patients.

    SQLite's batch mode rebuilds devices from its reflection, which reflects the patients
    table its foreign key names too; patients' expression index (0003) cannot be reflected
    and SQLAlchemy warns. The rebuild of devices does not touch patients. (A later
    ``batch_alter_table("patients")`` on SQLite would drop that index: recreate it there.)"""
    with warnings.catch_warnings():
        warnings.filterwarnings(
            "ignore", "Skipped unsupported reflection of expression-based index"
        )
        with op.batch_alter_table("devices") as batch:
            yield batch


def downgrade() -> None:
    op.drop_index(INDEX, table_name="devices")
    with _devices_batch() as batch:
        batch.create_unique_constraint(CONSTRAINT, ["organisation_id", "serial"])
