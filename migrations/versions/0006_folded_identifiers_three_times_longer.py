"""patients, devices: the case-folded identifiers hold up to three times their identifier

0005 made ``mrn_folded`` / ``serial_folded`` as long as ``mrn`` (64) and ``serial`` (100), but
``str.casefold`` can write one character as up to three ('ß' is 'ss', 'ΐ' U+0390 three code
points): a valid 64-character MRN of 'ß' folds to 128 characters, which PostgreSQL refused
(SQLite ignores lengths), in the API and in 0005's own fill. The folded columns become 192
and 300 characters long; 0005 now creates them so (for a database upgraded from 0004 holding
such an MRN), and this revision widens the columns of databases the first 0005 made. The
downgrade stops before changing anything, naming them, if a row's folded identifier no longer
fits the shorter column (on PostgreSQL; SQLite does not enforce the length, so there the
downgrade runs and keeps such a row whole).

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-25 01:00:00
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import sqlalchemy as sa
from alembic import op

from app.errors import InputError, Problem

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

SHOWN = 20
"""How many rows the downgrade's refusal names per table (the rest are counted)."""

# table: (identifier column, folded column, the identifier's length, the label of a holder)
TABLES = {
    "patients": ("mrn", "mrn_folded", 64, "MRN"),
    "devices": ("serial", "serial_folded", 100, "serial"),
}
GROWTH = 3
"""The most characters casefold writes for one: the folded column's length per character."""


def too_long(conn: sa.Connection, table: str) -> list[sa.Row[Any]]:
    """The rows of ``table`` (id, identifier, folded identifier, and a device's patient id),
    oldest first, whose folded identifier is longer than the identifier's own length (the
    folded column's before this revision). Counted in Python, as the folding was."""
    column, folded, length, _ = TABLES[table]
    extra = ", patient_id" if table == "devices" else ""
    ids = {"patient_id": sa.Uuid} if table == "devices" else {}
    rows = conn.execute(
        sa.text(
            f"SELECT organisation_id, id{extra}, {column} AS value, {folded} AS folded"
            f" FROM {table} ORDER BY organisation_id, created_at, id"
        ).columns(organisation_id=sa.Uuid, id=sa.Uuid, value=sa.String, folded=sa.String,
                  **ids)  # SQLite: hex ids otherwise
    ).all()  # fmt: skip
    return [row for row in rows if len(row.folded) > length]


def _named(rows: list[sa.Row[Any]], table: str) -> list[Problem]:
    """One problem per row (the first :data:`SHOWN`, the rest counted)."""
    column, _, length, label = TABLES[table]

    def holder(row: sa.Row[Any]) -> str:
        if table == "devices":
            return f"device {row.id} (patient {row.patient_id})"
        return f"patient {row.id}"

    problems = [
        Problem(
            f"organisation {row.organisation_id}: {holder(row)} has {row.value!r}, "
            f"{len(row.folded)} characters after case folding (more than {length})",
            source=f"table {table}",
            column=column,
        )
        for row in rows[:SHOWN]
    ]
    if len(rows) > SHOWN:
        more = len(rows) - SHOWN
        problems.append(Problem(f"and {more} more such {label}{'s' if more > 1 else ''}"))
    return problems


def refusal(patients: list[sa.Row[Any]], devices: list[sa.Row[Any]]) -> InputError:
    """The error that stops the downgrade: one problem per row that would not fit."""
    return InputError(
        f"downgrade of migration 0006 (case-folded MRNs and serials up to three times as long) "
        f"stopped before changing anything: {len(patients)} MRN(s) and {len(devices)} "
        f"serial(s) are longer after case folding than the 64 and 100 characters the folded "
        f"columns held before it; give them identifiers that fold no longer (or stay at "
        f"0006), then downgrade again",
        problems=_named(patients, "patients") + _named(devices, "devices"),
    )


def _resize(to: int) -> None:
    """Every folded column ``to`` times its identifier's length."""
    for table, (_column, folded, length, _) in TABLES.items():
        before = length * (GROWTH if to == 1 else 1)
        with op.batch_alter_table(table) as batch:
            batch.alter_column(
                folded,
                existing_type=sa.String(before),
                type_=sa.String(length * to),
                existing_nullable=False,
            )


def upgrade() -> None:
    _resize(GROWTH)


def downgrade() -> None:
    conn = op.get_bind()
    if conn.dialect.name != "sqlite":  # SQLite keeps a VARCHAR's length but does not enforce
        # it, so a longer folded identifier loses nothing there and needs no refusal
        patients, devices = (too_long(conn, table) for table in TABLES)
        if patients or devices:
            raise refusal(patients, devices)
    _resize(1)
