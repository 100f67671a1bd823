"""Migrations upgrade from empty, match the models, and downgrade to base on PostgreSQL."""

from __future__ import annotations

import secrets

import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext

from app.db.migrate import downgrade, upgrade
from app.db.models import Base
from tests.integration.conftest import create_database, drop_database


def _tables(url: str) -> set[str]:
    engine = sa.create_engine(url, poolclass=sa.pool.NullPool)
    try:
        return set(sa.inspect(engine).get_table_names())
    finally:
        engine.dispose()


def test_upgrade_from_empty_matches_models_and_downgrades_to_base(services: None) -> None:
    name = f"afogait_mig_{secrets.token_hex(4)}"
    url = create_database(name)
    try:
        assert _tables(url) == set()
        upgrade(url)
        assert _tables(url) == set(Base.metadata.tables) | {"alembic_version"}
        engine = sa.create_engine(url, poolclass=sa.pool.NullPool)
        with engine.connect() as conn:
            diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
        engine.dispose()
        assert diff == [], f"models and migrations differ: {diff}"
        downgrade(url, "base")
        assert _tables(url) <= {"alembic_version"}
        upgrade(url)  # and up again from base
        assert "patients" in _tables(url)
    finally:
        drop_database(name)
