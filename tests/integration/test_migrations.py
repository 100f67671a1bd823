"""Migrations upgrade from empty, match the models, and downgrade to base on PostgreSQL."""

from __future__ import annotations

import secrets
import uuid
from datetime import UTC, datetime

import pytest
import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext

from app.db.migrate import downgrade, upgrade
from app.db.models import Base, Organisation, Patient
from app.errors import InputError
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


def _patient(org: uuid.UUID, mrn: str, minute: int) -> dict[str, object]:
    at = datetime(2026, 1, 1, 12, minute, tzinfo=UTC)
    return {"id": uuid.uuid4(), "organisation_id": org, "mrn": mrn, "display_name": "P",
            "stature_m": 1.7, "mass_kg": 70.0, "sex": "female", "afo_side": "left",
            "created_at": at, "updated_at": at}  # fmt: skip


def _mrn_rules(engine: sa.Engine) -> tuple[str, list[str], list[str]]:
    """The schema's revision, the patients' unique constraints and unique indexes."""
    with engine.connect() as conn:
        version = conn.scalar(sa.text("SELECT version_num FROM alembic_version"))
    inspector = sa.inspect(engine)
    constraints = [c["name"] for c in inspector.get_unique_constraints("patients")]
    indexes = [
        i["name"]
        for i in inspector.get_indexes("patients")
        if i["unique"] and "duplicates_constraint" not in i  # not a constraint's own index
    ]
    return str(version), sorted(str(c) for c in constraints), sorted(str(i) for i in indexes)


def test_0003_refuses_case_duplicate_mrns_naming_them_then_makes_mrns_unique_ignoring_case(
    services: None,
) -> None:
    """Patients stored under MRNs that differ only by case are not merged: the upgrade stops
    before changing anything and names each group (organisation, patients, MRNs). Once they
    are told apart it makes the MRN unique ignoring case; the downgrade restores the
    exact-match constraint."""
    name = f"afogait_mig_{secrets.token_hex(4)}"
    url = create_database(name)
    engine = sa.create_engine(url, poolclass=sa.pool.NullPool)
    patients = Patient.__table__
    try:
        upgrade(url, "0002")
        one, two = uuid.uuid4(), uuid.uuid4()
        mrns = [(one, "ab123"), (one, "AB123"), (one, "xy-9"), (one, "XY-9"), (one, "cd456"),
                (two, "AB123")]  # fmt: skip
        rows = [_patient(org, mrn, minute) for minute, (org, mrn) in enumerate(mrns)]
        with engine.begin() as conn:
            conn.execute(
                sa.insert(Organisation.__table__),
                [{"id": one, "name": "One", "created_at": rows[0]["created_at"]},
                 {"id": two, "name": "Two", "created_at": rows[0]["created_at"]}],
            )  # fmt: skip
            conn.execute(sa.insert(patients), rows)
        before = _mrn_rules(engine)
        assert before == ("0002", ["uq_patients_organisation_id_mrn"], [])

        with pytest.raises(InputError) as refused:
            upgrade(url)
        ab, ab_upper, xy, xy_upper = (str(r["id"]) for r in rows[:4])
        assert [str(p) for p in refused.value.problems] == [
            "migration 0003 (MRNs unique ignoring case) stopped before changing anything: 2 "
            "MRN(s) are held by more than one patient of an organisation under spellings that "
            "differ only by case; give all but one patient of each a distinct MRN (or merge "
            "the records), then upgrade again",
            f"table patients, column 'mrn': organisation {one}: patient {ab} has 'ab123', "
            f"patient {ab_upper} has 'AB123' (the same MRN ignoring case)",
            f"table patients, column 'mrn': organisation {one}: patient {xy} has 'xy-9', "
            f"patient {xy_upper} has 'XY-9' (the same MRN ignoring case)",
        ]
        assert _mrn_rules(engine) == before  # nothing changed, nothing merged
        with engine.connect() as conn:
            assert conn.scalar(sa.select(sa.func.count()).select_from(patients)) == 6

        with engine.begin() as conn:  # someone tells them apart
            for row, mrn in ((rows[1], "AB123-2"), (rows[3], "XY-9b")):
                conn.execute(sa.update(patients).where(patients.c.id == row["id"]).values(mrn=mrn))
        upgrade(url)
        assert _mrn_rules(engine) == ("0003", [], ["uq_patients_organisation_id_lower_mrn"])
        lower_index = "uq_patients_organisation_id_lower_mrn"
        with pytest.raises(sa.exc.IntegrityError, match=lower_index), engine.begin() as conn:
            conn.execute(sa.insert(patients), [_patient(one, "CD456", 7)])
        with engine.begin() as conn:  # another organisation's MRN is its own
            conn.execute(sa.insert(patients), [_patient(two, "cd456", 8)])

        downgrade(url, "0002")
        assert _mrn_rules(engine) == before
        with engine.begin() as conn:  # exact match only again
            conn.execute(sa.insert(patients), [_patient(one, "CD456", 9)])
        exact = "uq_patients_organisation_id_mrn"
        with pytest.raises(sa.exc.IntegrityError, match=exact), engine.begin() as conn:
            conn.execute(sa.insert(patients), [_patient(one, "cd456", 10)])
        with engine.connect() as conn:
            assert conn.scalar(sa.select(sa.func.count()).select_from(patients)) == 8
    finally:
        engine.dispose()
        drop_database(name)
