"""patients, devices: MRNs and serials compared after Unicode case folding, on every database

0003 and 0004 made them unique ignoring case through indexes on ``lower()``, which SQLite folds
for ASCII only and PostgreSQL for all of Unicode: 'ÄB-1' and 'äb-1' were two patients on the
embedded database and one on PostgreSQL. Each row now stores its identifier folded in Python
(``str.casefold``, the models' ``fold_identifier``: 'ÄB-1' is 'äb-1', 'STRASSE' is 'straße')
in ``mrn_folded`` / ``serial_folded``, and the unique constraint is on that column. Rows
whose identifiers only casefold makes equal (e.g. 'ÄB-1' beside 'äb-1' on SQLite, or 'STRASSE'
beside 'straße') are not merged: the upgrade stops before changing anything and names them.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-24 23:00:00
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import sqlalchemy as sa
from alembic import op

from app.errors import InputError, Problem

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

SHOWN = 20
"""How many groups of duplicates the refusal names per table (the rest are counted)."""

# table: (identifier column, folded column, its length, lower() index, new constraint). The
# folded column holds 3 x the identifier's 64 / 100 characters (casefold writes up to 3 for
# one, 'ß' is 'ss'); as first released it held 1 x, and a 64-character MRN of 'ß' stopped the
# fill on PostgreSQL. 0006 widens the columns of databases upgraded by that release.
TABLES = {
    "patients": ("mrn", "mrn_folded", 3 * 64, "uq_patients_organisation_id_lower_mrn",
                 "uq_patients_organisation_id_mrn_folded"),
    "devices": ("serial", "serial_folded", 3 * 100, "uq_devices_organisation_id_lower_serial",
                "uq_devices_organisation_id_serial_folded"),
}  # fmt: skip


def folded_duplicates(conn: sa.Connection, table: str) -> list[tuple[str, list[sa.Row[Any]]]]:
    """Per organisation and casefolded identifier held by more than one row of ``table``:
    the organisation id and the rows (id, identifier, and a device's patient id), oldest
    first."""
    column = TABLES[table][0]
    extra = ", patient_id" if table == "devices" else ""
    ids = {"patient_id": sa.Uuid} if table == "devices" else {}
    rows = conn.execute(
        sa.text(
            f"SELECT organisation_id, id{extra}, {column} AS value FROM {table}"
            " ORDER BY organisation_id, created_at, id"
        ).columns(organisation_id=sa.Uuid, id=sa.Uuid, value=sa.String, **ids)  # SQLite: hex
    ).all()
    groups: dict[tuple[str, str], list[sa.Row[Any]]] = {}
    for row in rows:
        groups.setdefault((str(row.organisation_id), row.value.casefold()), []).append(row)
    return [(org, members) for (org, _), members in groups.items() if len(members) > 1]


def _named(
    groups: list[tuple[str, list[sa.Row[Any]]]],
    *,
    table: str,
    label: str,
    holder: Callable[[sa.Row[Any]], str],
) -> list[Problem]:
    """One problem per group of ``table`` (the first :data:`SHOWN`, the rest counted), each
    row named by ``holder`` with its identifier."""
    problems = [
        Problem(
            f"organisation {org}: "
            + ", ".join(f"{holder(row)} has {row.value!r}" for row in members)
            + f" (the same {label} after case folding)",
            source=f"table {table}",
            column=TABLES[table][0],
        )
        for org, members in groups[:SHOWN]
    ]
    if len(groups) > SHOWN:
        more = len(groups) - SHOWN
        problems.append(Problem(f"and {more} more such {label}{'s' if more > 1 else ''}"))
    return problems


def refusal(
    patients: list[tuple[str, list[sa.Row[Any]]]], devices: list[tuple[str, list[sa.Row[Any]]]]
) -> InputError:
    """The error that stops the upgrade: one problem per group (the table and column named),
    the first :data:`SHOWN` groups of each table named, the rest counted."""
    return InputError(
        f"migration 0005 (MRNs and serials compared after Unicode case folding) stopped before "
        f"changing anything: {len(patients)} MRN(s) and {len(devices)} serial(s) are held by "
        f"more than one patient or device of an organisation under spellings that case folding "
        f"makes equal; give all but one of each a distinct identifier (or merge the records), "
        f"then upgrade again",
        problems=_named(patients, table="patients", label="MRN",
                        holder=lambda p: f"patient {p.id}")
        + _named(devices, table="devices", label="serial",
                 holder=lambda d: f"device {d.id} (patient {d.patient_id})"),
    )  # fmt: skip


@contextlib.contextmanager
def _batch(table: str) -> Iterator[Any]:
    """``op.batch_alter_table(table)`` without SQLAlchemy's warning about the expression
    indexes on ``lower()`` (0003, 0004), which SQLite's reflection cannot read; the rebuilt
    table loses them, so they are dropped before and recreated after where needed."""
    with warnings.catch_warnings():
        warnings.filterwarnings(
            "ignore", "Skipped unsupported reflection of expression-based index"
        )
        with op.batch_alter_table(table) as batch:
            yield batch


def upgrade() -> None:
    conn = op.get_bind()
    patients, devices = (folded_duplicates(conn, table) for table in TABLES)
    if patients or devices:
        raise refusal(patients, devices)
    for table, (column, folded, length, index, constraint) in TABLES.items():
        op.add_column(table, sa.Column(folded, sa.String(length), nullable=True))
        rows = conn.execute(sa.text(f"SELECT id, {column} AS value FROM {table}")).all()
        if rows:
            conn.execute(
                sa.text(f"UPDATE {table} SET {folded} = :folded WHERE id = :id"),
                [{"id": row.id, "folded": row.value.casefold()} for row in rows],
            )
        op.drop_index(index, table_name=table)
        with _batch(table) as batch:
            batch.alter_column(folded, existing_type=sa.String(length), nullable=False)
            batch.create_unique_constraint(constraint, ["organisation_id", folded])


def downgrade() -> None:
    for table, (column, folded, _length, index, constraint) in reversed(TABLES.items()):
        with _batch(table) as batch:
            batch.drop_constraint(constraint, type_="unique")
            batch.drop_column(folded)
        op.create_index(index, table, ["organisation_id", sa.text(f"lower({column})")], unique=True)
