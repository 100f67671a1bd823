"""patients: an MRN is unique in its organisation ignoring case ('ab123' is 'AB123')

The exact-match unique constraint on (organisation_id, mrn) becomes a unique index on
(organisation_id, lower(mrn)). Patients already stored under MRNs that differ only by case are
not merged (they may be two people, or one person with two records holding sessions each: a
clinician has to decide): the upgrade stops before changing anything and names them.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-24 21:50:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

from app.errors import InputError, Problem

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

INDEX = "uq_patients_organisation_id_lower_mrn"
CONSTRAINT = "uq_patients_organisation_id_mrn"
SHOWN = 20
"""How many groups of case-duplicates the refusal names (the rest are counted)."""


def case_duplicates(conn: sa.Connection) -> list[tuple[str, list[tuple[str, str]]]]:
    """Per organisation and case-folded MRN held by more than one patient: the organisation
    id and the (patient id, MRN) of each, oldest first. Grouped by the database's own
    ``lower()``, as the unique index compares (PostgreSQL folds 'İ1' to 'i1', Python's
    ``str.lower`` to 'i̇1')."""
    rows = conn.execute(
        sa.text(
            "SELECT p.organisation_id, p.id, p.mrn, d.folded FROM patients p JOIN ("
            " SELECT organisation_id, lower(mrn) AS folded FROM patients"
            " GROUP BY organisation_id, lower(mrn) HAVING count(*) > 1"
            ") d ON d.organisation_id = p.organisation_id AND d.folded = lower(p.mrn)"
            " ORDER BY p.organisation_id, d.folded, p.created_at, p.id"
        ).columns(organisation_id=sa.Uuid, id=sa.Uuid, mrn=sa.String, folded=sa.String)
    ).all()  # ids typed as UUIDs: SQLite stores them as hex
    groups: dict[tuple[str, str], list[tuple[str, str]]] = {}
    for organisation_id, patient_id, mrn, folded in rows:
        groups.setdefault((str(organisation_id), folded), []).append((str(patient_id), mrn))
    return [(org, members) for (org, _), members in groups.items()]


def refusal(groups: list[tuple[str, list[tuple[str, str]]]]) -> InputError:
    """The error that stops the upgrade: one problem per group (table patients, column mrn),
    the first :data:`SHOWN` groups named, the rest counted."""
    problems = [
        Problem(
            f"organisation {org}: "
            + ", ".join(f"patient {patient_id} has {mrn!r}" for patient_id, mrn in members)
            + " (the same MRN ignoring case)",
            source="table patients",
            column="mrn",
        )
        for org, members in groups[:SHOWN]
    ]
    if len(groups) > SHOWN:
        more = len(groups) - SHOWN
        problems.append(Problem(f"and {more} more such MRN{'s' if more > 1 else ''}"))
    return InputError(
        f"migration 0003 (MRNs unique ignoring case) stopped before changing anything: "
        f"{len(groups)} MRN(s) are held by more than one patient of an organisation under "
        f"spellings that differ only by case; give all but one patient of each a distinct "
        f"MRN (or merge the records), then upgrade again",
        problems=problems,
    )


def upgrade() -> None:
    groups = case_duplicates(op.get_bind())
    if groups:
        raise refusal(groups)
    with op.batch_alter_table("patients") as batch:
        batch.drop_constraint(CONSTRAINT, type_="unique")
    op.create_index(INDEX, "patients", ["organisation_id", sa.text("lower(mrn)")], unique=True)


def downgrade() -> None:
    op.drop_index(INDEX, table_name="patients")
    with op.batch_alter_table("patients") as batch:
        batch.create_unique_constraint(CONSTRAINT, ["organisation_id", "mrn"])
