"""simulation jobs: analyses of kind 'simulate' (no patient)

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-12 22:50:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("analyses") as batch:
        batch.drop_constraint(op.f("ck_analyses_kind"), type_="check")
        batch.alter_column("patient_id", existing_type=sa.Uuid(), nullable=True)
        batch.create_check_constraint(
            op.f("ck_analyses_kind"), "kind IN ('session', 'whatif', 'simulate')"
        )
        batch.create_check_constraint(
            op.f("ck_analyses_patient"), "kind = 'simulate' OR patient_id IS NOT NULL"
        )


def downgrade() -> None:
    op.execute("DELETE FROM analyses WHERE kind = 'simulate'")
    with op.batch_alter_table("analyses") as batch:
        batch.drop_constraint(op.f("ck_analyses_patient"), type_="check")
        batch.drop_constraint(op.f("ck_analyses_kind"), type_="check")
        batch.alter_column("patient_id", existing_type=sa.Uuid(), nullable=False)
        batch.create_check_constraint(op.f("ck_analyses_kind"), "kind IN ('session', 'whatif')")
