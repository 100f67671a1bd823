"""Migrations upgrade from empty, match the models, and downgrade to base on PostgreSQL; the
refusals of 0003-0005 name the first groups of duplicates and count the rest, on SQLite too."""

from __future__ import annotations

import secrets
import uuid
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext

from app.db.migrate import downgrade, upgrade
from app.db.models import Afo, Base, Device, Organisation, Patient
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


def _unique_rules(engine: sa.Engine, table: str) -> tuple[str, list[str], list[str]]:
    """The schema's revision, the table's unique constraints and unique indexes."""
    with engine.connect() as conn:
        version = conn.scalar(sa.text("SELECT version_num FROM alembic_version"))
    inspector = sa.inspect(engine)
    constraints = [c["name"] for c in inspector.get_unique_constraints(table)]
    indexes = [
        i["name"]
        for i in inspector.get_indexes(table)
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
        before = _unique_rules(engine, "patients")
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
        assert _unique_rules(engine, "patients") == before  # nothing changed, nothing merged
        with engine.connect() as conn:
            assert conn.scalar(sa.select(sa.func.count()).select_from(patients)) == 6

        with engine.begin() as conn:  # someone tells them apart
            for row, mrn in ((rows[1], "AB123-2"), (rows[3], "XY-9b")):
                conn.execute(sa.update(patients).where(patients.c.id == row["id"]).values(mrn=mrn))
        upgrade(url, "0003")
        lower_index = "uq_patients_organisation_id_lower_mrn"
        assert _unique_rules(engine, "patients") == ("0003", [], [lower_index])
        with pytest.raises(sa.exc.IntegrityError, match=lower_index), engine.begin() as conn:
            conn.execute(sa.insert(patients), [_patient(one, "CD456", 7)])
        with engine.begin() as conn:  # another organisation's MRN is its own
            conn.execute(sa.insert(patients), [_patient(two, "cd456", 8)])

        downgrade(url, "0002")
        assert _unique_rules(engine, "patients") == before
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


def _device(owner: tuple[object, object, object], serial: str, minute: int) -> dict[str, object]:
    """A device row of ``owner`` (organisation, patient, AFO ids)."""
    org, patient, afo = owner
    return {"id": uuid.uuid4(), "organisation_id": org, "patient_id": patient, "afo_id": afo,
            "serial": serial, "token_hash": secrets.token_hex(32),
            "created_at": datetime(2026, 1, 1, 13, minute, tzinfo=UTC)}  # fmt: skip


def test_0004_refuses_case_duplicate_serials_naming_them_then_makes_serials_unique_ignoring_case(
    services: None,
) -> None:
    """Devices registered under serials that differ only by case are not merged: the upgrade
    stops before changing anything and names each group (organisation, devices with their
    patients, serials). Once they are told apart it makes the serial unique ignoring case; the
    downgrade restores the exact-match constraint."""
    name = f"afogait_mig_{secrets.token_hex(4)}"
    url = create_database(name)
    engine = sa.create_engine(url, poolclass=sa.pool.NullPool)
    devices = Device.__table__
    try:
        upgrade(url, "0003")
        one, two = uuid.uuid4(), uuid.uuid4()
        patients = [_patient(one, "P-1", 0), _patient(two, "P-2", 1)]
        afos = [{"id": uuid.uuid4(), "organisation_id": p["organisation_id"],
                 "patient_id": p["id"], "label": "leaf", "stiffness_nm_per_deg": 1.2,
                 "created_at": p["created_at"]} for p in patients]  # fmt: skip
        mine = (one, patients[0]["id"], afos[0]["id"])
        theirs = (two, patients[1]["id"], afos[1]["id"])
        serials = [(mine, "imu-7"), (mine, "IMU-7"), (mine, "Imu-7"), (mine, "ax9"),
                   (mine, "IMU-8"), (theirs, "IMU-7")]  # fmt: skip
        rows = [_device(owner, serial, minute) for minute, (owner, serial) in enumerate(serials)]
        with engine.begin() as conn:
            conn.execute(
                sa.insert(Organisation.__table__),
                [{"id": one, "name": "One", "created_at": patients[0]["created_at"]},
                 {"id": two, "name": "Two", "created_at": patients[0]["created_at"]}],
            )  # fmt: skip
            conn.execute(sa.insert(Patient.__table__), patients)
            conn.execute(sa.insert(Afo.__table__), afos)
            conn.execute(sa.insert(devices), rows)
        before = _unique_rules(engine, "devices")
        assert before == ("0003", ["uq_devices_organisation_id_serial",
                                   "uq_devices_token_hash"], [])  # fmt: skip

        with pytest.raises(InputError) as refused:
            upgrade(url)
        p = patients[0]["id"]
        a, b, c = (str(r["id"]) for r in rows[:3])
        assert [str(problem) for problem in refused.value.problems] == [
            "migration 0004 (device serials unique ignoring case) stopped before changing "
            "anything: 1 serial(s) are held by more than one device of an organisation under "
            "spellings that differ only by case; give all but one device of each a distinct "
            "serial (or delete the devices registered twice), then upgrade again",
            f"table devices, column 'serial': organisation {one}: device {a} (patient {p}) has "
            f"'imu-7', device {b} (patient {p}) has 'IMU-7', device {c} (patient {p}) has "
            f"'Imu-7' (the same serial ignoring case)",
        ]
        assert _unique_rules(engine, "devices") == before  # nothing changed, nothing merged
        with engine.connect() as conn:
            assert conn.scalar(sa.select(sa.func.count()).select_from(devices)) == 6

        with engine.begin() as conn:  # someone tells them apart
            for row, serial in ((rows[1], "IMU-7b"), (rows[2], "IMU-7c")):
                conn.execute(
                    sa.update(devices).where(devices.c.id == row["id"]).values(serial=serial)
                )
        upgrade(url, "0004")
        lower_index = "uq_devices_organisation_id_lower_serial"
        assert _unique_rules(engine, "devices") == (
            "0004", ["uq_devices_token_hash"], [lower_index])  # fmt: skip
        with pytest.raises(sa.exc.IntegrityError, match=lower_index), engine.begin() as conn:
            conn.execute(sa.insert(devices), [_device(mine, "AX9", 10)])
        with engine.begin() as conn:  # another organisation's serial is its own
            conn.execute(sa.insert(devices), [_device(theirs, "ax9", 11)])

        downgrade(url, "0003")
        assert _unique_rules(engine, "devices") == before
        with engine.begin() as conn:  # exact match only again
            conn.execute(sa.insert(devices), [_device(mine, "AX9", 12)])
        exact = "uq_devices_organisation_id_serial"
        with pytest.raises(sa.exc.IntegrityError, match=exact), engine.begin() as conn:
            conn.execute(sa.insert(devices), [_device(mine, "ax9", 13)])
        with engine.connect() as conn:
            assert conn.scalar(sa.select(sa.func.count()).select_from(devices)) == 8
    finally:
        engine.dispose()
        drop_database(name)


def _columns(engine: sa.Engine, table: str) -> dict[str, bool]:
    """The table's columns and whether each is nullable."""
    return {str(c["name"]): bool(c["nullable"]) for c in sa.inspect(engine).get_columns(table)}


def test_0005_refuses_identifiers_equal_after_case_folding_then_stores_them_folded(
    services: None,
) -> None:
    """MRNs and serials that lower() tells apart but casefold makes equal ('straße' beside
    'STRASSE') are not merged: the upgrade stops before changing anything and names each
    group. Once they are told apart it fills mrn_folded / serial_folded from every row and
    makes them unique per organisation in place of the lower() indexes; the downgrade
    restores those indexes and drops the columns."""
    name = f"afogait_mig_{secrets.token_hex(4)}"
    url = create_database(name)
    engine = sa.create_engine(url, poolclass=sa.pool.NullPool)
    patients, devices = Patient.__table__, Device.__table__
    try:
        upgrade(url, "0004")
        one, two = uuid.uuid4(), uuid.uuid4()
        mrns = [(one, "straße"), (one, "STRASSE"), (one, "ÄB-1"), (two, "Strasse")]
        prows = [_patient(org, mrn, minute) for minute, (org, mrn) in enumerate(mrns)]
        afos = [{"id": uuid.uuid4(), "organisation_id": p["organisation_id"],
                 "patient_id": p["id"], "label": "leaf", "stiffness_nm_per_deg": 1.2,
                 "created_at": p["created_at"]} for p in (prows[0], prows[3])]  # fmt: skip
        mine = (one, prows[0]["id"], afos[0]["id"])
        theirs = (two, prows[3]["id"], afos[1]["id"])
        serials = [(mine, "MASSE-1"), (mine, "maße-1"), (mine, "ΣΊΣ-2"), (theirs, "masse-1")]
        drows = [_device(owner, serial, minute) for minute, (owner, serial) in enumerate(serials)]
        with engine.begin() as conn:
            conn.execute(
                sa.insert(Organisation.__table__),
                [{"id": one, "name": "One", "created_at": prows[0]["created_at"]},
                 {"id": two, "name": "Two", "created_at": prows[0]["created_at"]}],
            )  # fmt: skip
            conn.execute(sa.insert(patients), prows)
            conn.execute(sa.insert(Afo.__table__), afos)
            conn.execute(sa.insert(devices), drows)
        before = {
            t: (_unique_rules(engine, t), _columns(engine, t)) for t in ("patients", "devices")
        }
        assert before["patients"][0] == ("0004", [], ["uq_patients_organisation_id_lower_mrn"])

        with pytest.raises(InputError) as refused:
            upgrade(url)
        s, s_upper = (str(r["id"]) for r in prows[:2])
        a, b = (str(r["id"]) for r in drows[:2])
        p = prows[0]["id"]
        assert [str(problem) for problem in refused.value.problems] == [
            "migration 0005 (MRNs and serials compared after Unicode case folding) stopped "
            "before changing anything: 1 MRN(s) and 1 serial(s) are held by more than one "
            "patient or device of an organisation under spellings that case folding makes "
            "equal; give all but one of each a distinct identifier (or merge the records), "
            "then upgrade again",
            f"table patients, column 'mrn': organisation {one}: patient {s} has 'straße', "
            f"patient {s_upper} has 'STRASSE' (the same MRN after case folding)",
            f"table devices, column 'serial': organisation {one}: device {a} (patient {p}) has "
            f"'MASSE-1', device {b} (patient {p}) has 'maße-1' (the same serial after case "
            f"folding)",
        ]
        assert {
            t: (_unique_rules(engine, t), _columns(engine, t)) for t in ("patients", "devices")
        } == before  # nothing changed, nothing merged

        with engine.begin() as conn:  # someone tells them apart
            conn.execute(
                sa.update(patients).where(patients.c.id == prows[1]["id"]).values(mrn="STRASSE-2")
            )
            conn.execute(
                sa.update(devices).where(devices.c.id == drows[1]["id"]).values(serial="maße-1b")
            )
        upgrade(url, "0005")
        assert _unique_rules(engine, "patients") == (
            "0005", ["uq_patients_organisation_id_mrn_folded"], [])  # fmt: skip
        assert _unique_rules(engine, "devices") == ("0005", [
            "uq_devices_organisation_id_serial_folded", "uq_devices_token_hash"], [])  # fmt: skip
        assert _columns(engine, "patients")["mrn_folded"] is False
        assert _columns(engine, "devices")["serial_folded"] is False
        with engine.connect() as conn:
            assert sorted(conn.execute(sa.select(patients.c.mrn, patients.c.mrn_folded))) == [
                ("STRASSE-2", "strasse-2"), ("Strasse", "strasse"), ("straße", "strasse"),
                ("ÄB-1", "äb-1")]  # fmt: skip
            assert sorted(conn.execute(sa.select(devices.c.serial, devices.c.serial_folded))) == [
                ("MASSE-1", "masse-1"), ("masse-1", "masse-1"), ("maße-1b", "masse-1b"),
                ("ΣΊΣ-2", "σίσ-2")]  # fmt: skip
        folded_mrn = "uq_patients_organisation_id_mrn_folded"
        with pytest.raises(sa.exc.IntegrityError, match=folded_mrn), engine.begin() as conn:
            conn.execute(sa.insert(patients), [{**_patient(one, "äB-1", 7), "mrn_folded": "äb-1"}])
        folded_serial = "uq_devices_organisation_id_serial_folded"
        with pytest.raises(sa.exc.IntegrityError, match=folded_serial), engine.begin() as conn:
            conn.execute(
                sa.insert(devices), [{**_device(mine, "σίσ-2", 8), "serial_folded": "σίσ-2"}]
            )

        downgrade(url, "0004")
        assert {t: _unique_rules(engine, t) for t in ("patients", "devices")} == {
            t: rules for t, (rules, _) in before.items()}  # fmt: skip
        assert {t: _columns(engine, t) for t in ("patients", "devices")} == {
            t: columns for t, (_, columns) in before.items()}  # fmt: skip
        lower_mrn = "uq_patients_organisation_id_lower_mrn"
        with pytest.raises(sa.exc.IntegrityError, match=lower_mrn), engine.begin() as conn:
            conn.execute(sa.insert(patients), [_patient(one, "äB-1", 9)])
        with engine.connect() as conn:
            assert conn.scalar(sa.select(sa.func.count()).select_from(patients)) == 4
            assert conn.scalar(sa.select(sa.func.count()).select_from(devices)) == 4
    finally:
        engine.dispose()
        drop_database(name)


# ------------------------------------------------ the refusals' cap, on SQLite and PostgreSQL
SHOWN = 20  # the groups each refusal names (SHOWN in migrations 0003-0005); the rest counted


@pytest.fixture(params=["sqlite", "postgresql"])
def empty_database(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """The URL of an empty database: an SQLite file (the embedded default), or a PostgreSQL
    database of its own."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'migrations.sqlite3'}"
        return
    request.getfixturevalue("services")
    name = f"afogait_mig_{secrets.token_hex(4)}"
    url = create_database(name)
    try:
        yield url
    finally:
        drop_database(name)


def _at(second: int) -> datetime:
    return datetime(2026, 1, 1, 12, tzinfo=UTC) + timedelta(seconds=second)


def _clinic(conn: sa.Connection, mrn: str = "P-1") -> tuple[uuid.UUID, uuid.UUID, uuid.UUID]:
    """An organisation with one patient (``mrn``) and an AFO: their ids, as _device takes."""
    org = uuid.uuid4()
    patient = {**_patient(org, mrn, 0), "created_at": _at(0)}
    afo = {"id": uuid.uuid4(), "organisation_id": org, "patient_id": patient["id"],
           "label": "leaf", "stiffness_nm_per_deg": 1.2, "created_at": _at(0)}  # fmt: skip
    conn.execute(
        sa.insert(Organisation.__table__), [{"id": org, "name": "One", "created_at": _at(0)}]
    )
    conn.execute(sa.insert(Patient.__table__), [patient])
    conn.execute(sa.insert(Afo.__table__), [afo])
    return org, patient["id"], afo["id"]


def _refusal(url: str) -> list[str]:
    with pytest.raises(InputError) as refused:
        upgrade(url)
    return [str(problem) for problem in refused.value.problems]


def test_0003_names_the_first_20_groups_of_case_duplicate_mrns_and_counts_the_rest(
    empty_database: str,
) -> None:
    url = empty_database
    upgrade(url, "0002")
    engine = sa.create_engine(url, poolclass=sa.pool.NullPool)
    try:
        with engine.begin() as conn:
            org, _, _ = _clinic(conn)
            pairs = [[{**_patient(org, mrn, 0), "created_at": _at(2 * i + k)}
                      for k, mrn in enumerate((f"mrn-{i:02d}", f"MRN-{i:02d}"))]
                     for i in range(SHOWN + 1)]  # fmt: skip
            conn.execute(sa.insert(Patient.__table__), [row for pair in pairs for row in pair])
        assert _refusal(url) == [
            "migration 0003 (MRNs unique ignoring case) stopped before changing anything: 21 "
            "MRN(s) are held by more than one patient of an organisation under spellings that "
            "differ only by case; give all but one patient of each a distinct MRN (or merge "
            "the records), then upgrade again",
            *(f"table patients, column 'mrn': organisation {org}: patient {low['id']} has "
              f"{low['mrn']!r}, patient {up['id']} has {up['mrn']!r} (the same MRN ignoring "
              f"case)" for low, up in pairs[:SHOWN]),
            "and 1 more such MRN",
        ]  # fmt: skip
        with engine.connect() as conn:
            assert conn.scalar(sa.text("SELECT version_num FROM alembic_version")) == "0002"
    finally:
        engine.dispose()


def test_0004_names_the_first_20_groups_of_case_duplicate_serials_and_counts_the_rest(
    empty_database: str,
) -> None:
    url = empty_database
    upgrade(url, "0003")
    engine = sa.create_engine(url, poolclass=sa.pool.NullPool)
    try:
        with engine.begin() as conn:
            owner = _clinic(conn)
            pairs = [[{**_device(owner, serial, 0), "created_at": _at(2 * i + k)}
                      for k, serial in enumerate((f"imu-{i:02d}", f"IMU-{i:02d}"))]
                     for i in range(SHOWN + 3)]  # fmt: skip
            conn.execute(sa.insert(Device.__table__), [row for pair in pairs for row in pair])
        org, patient, _ = owner
        assert _refusal(url) == [
            "migration 0004 (device serials unique ignoring case) stopped before changing "
            "anything: 23 serial(s) are held by more than one device of an organisation under "
            "spellings that differ only by case; give all but one device of each a distinct "
            "serial (or delete the devices registered twice), then upgrade again",
            *(f"table devices, column 'serial': organisation {org}: device {low['id']} "
              f"(patient {patient}) has {low['serial']!r}, device {up['id']} (patient "
              f"{patient}) has {up['serial']!r} (the same serial ignoring case)"
              for low, up in pairs[:SHOWN]),
            "and 3 more such serials",
        ]  # fmt: skip
        with engine.connect() as conn:
            assert conn.scalar(sa.text("SELECT version_num FROM alembic_version")) == "0003"
    finally:
        engine.dispose()


def test_0005_names_the_first_20_groups_of_each_table_and_counts_the_rest(
    empty_database: str,
) -> None:
    url = empty_database
    upgrade(url, "0004")
    engine = sa.create_engine(url, poolclass=sa.pool.NullPool)
    try:
        with engine.begin() as conn:
            owner = _clinic(conn)
            org, patient, _ = owner
            mrns = [[{**_patient(org, mrn, 0), "created_at": _at(2 * i + k + 1)}
                     for k, mrn in enumerate((f"straße-{i:02d}", f"STRASSE-{i:02d}"))]
                    for i in range(SHOWN + 2)]  # fmt: skip
            serials = [[{**_device(owner, serial, 0), "created_at": _at(2 * i + k + 1)}
                        for k, serial in enumerate((f"maße-{i:02d}", f"MASSE-{i:02d}"))]
                       for i in range(SHOWN + 1)]  # fmt: skip
            conn.execute(sa.insert(Patient.__table__), [row for pair in mrns for row in pair])
            conn.execute(sa.insert(Device.__table__), [row for pair in serials for row in pair])
        assert _refusal(url) == [
            "migration 0005 (MRNs and serials compared after Unicode case folding) stopped "
            "before changing anything: 22 MRN(s) and 21 serial(s) are held by more than one "
            "patient or device of an organisation under spellings that case folding makes "
            "equal; give all but one of each a distinct identifier (or merge the records), "
            "then upgrade again",
            *(f"table patients, column 'mrn': organisation {org}: patient {a['id']} has "
              f"{a['mrn']!r}, patient {b['id']} has {b['mrn']!r} (the same MRN after case "
              f"folding)" for a, b in mrns[:SHOWN]),
            "and 2 more such MRNs",
            *(f"table devices, column 'serial': organisation {org}: device {a['id']} (patient "
              f"{patient}) has {a['serial']!r}, device {b['id']} (patient {patient}) has "
              f"{b['serial']!r} (the same serial after case folding)"
              for a, b in serials[:SHOWN]),
            "and 1 more such serial",
        ]  # fmt: skip
        with engine.connect() as conn:
            assert conn.scalar(sa.text("SELECT version_num FROM alembic_version")) == "0004"
    finally:
        engine.dispose()


def _lengths(engine: sa.Engine) -> tuple[int | None, int | None]:
    """The lengths of mrn_folded and serial_folded."""
    inspector = sa.inspect(engine)
    found = [
        getattr(c["type"], "length", None)
        for table, column in (("patients", "mrn_folded"), ("devices", "serial_folded"))
        for c in inspector.get_columns(table)
        if c["name"] == column
    ]
    return found[0], found[1]


def test_0006_folded_identifiers_hold_three_times_their_length_and_the_downgrade_refuses_longer(
    services: None,
) -> None:
    """A 64-character MRN of 'ß' folds to 128 characters and a 100-character serial of 'ΰ'
    to 300: the upgrade from 0004 stores them folded in full (0005's fill stopped on them
    when the folded columns were as long as the identifiers). The downgrade to 0005 stops
    before changing anything and names them; once they are shortened it narrows the columns
    to 64 and 100 again, and the upgrade widens them back."""
    name = f"afogait_mig_{secrets.token_hex(4)}"
    url = create_database(name)
    engine = sa.create_engine(url, poolclass=sa.pool.NullPool)
    patients, devices = Patient.__table__, Device.__table__
    long_mrn, long_serial = "ß" * 64, "\u03b0" * 100  # ΰ: three code points folded
    try:
        upgrade(url, "0004")
        with engine.begin() as conn:
            org, patient, afo = _clinic(conn)
            prow = {**_patient(org, long_mrn, 1), "created_at": _at(1)}
            conn.execute(
                sa.insert(patients), [prow, {**_patient(org, "SS-1", 2), "created_at": _at(2)}]
            )
            drow = _device((org, patient, afo), long_serial, 3)
            conn.execute(sa.insert(devices), [drow, _device((org, patient, afo), "IMU-1", 4)])
        upgrade(url)
        assert _lengths(engine) == (192, 300)
        with engine.connect() as conn:
            assert (
                conn.execute(
                    sa.select(patients.c.mrn_folded).where(patients.c.id == prow["id"])
                ).scalar_one()
                == "ss" * 64
            )
            assert (
                conn.execute(
                    sa.select(devices.c.serial_folded).where(devices.c.id == drow["id"])
                ).scalar_one()
                == "\u03c5\u0308\u0301" * 100
            )

        with pytest.raises(InputError) as refused:
            downgrade(url, "0005")
        assert [str(problem) for problem in refused.value.problems] == [
            "downgrade of migration 0006 (case-folded MRNs and serials up to three times as "
            "long) stopped before changing anything: 1 MRN(s) and 1 serial(s) are longer "
            "after case folding than the 64 and 100 characters the folded columns held before "
            "it; give them identifiers that fold no longer (or stay at 0006), then downgrade "
            "again",
            f"table patients, column 'mrn': organisation {org}: patient {prow['id']} has "
            f"{long_mrn!r}, 128 characters after case folding (more than 64)",
            f"table devices, column 'serial': organisation {org}: device {drow['id']} (patient "
            f"{patient}) has {long_serial!r}, 300 characters after case folding (more than 100)",
        ]
        assert _lengths(engine) == (192, 300)  # nothing changed
        with engine.connect() as conn:
            assert conn.scalar(sa.text("SELECT version_num FROM alembic_version")) == "0006"

        with engine.begin() as conn:  # someone shortens them
            short = {"mrn": "ß" * 32, "mrn_folded": "ss" * 32}
            conn.execute(sa.update(patients).where(patients.c.id == prow["id"]).values(short))
            short = {"serial": "\u03b0" * 33, "serial_folded": "\u03c5\u0308\u0301" * 33}
            conn.execute(sa.update(devices).where(devices.c.id == drow["id"]).values(short))
        downgrade(url, "0005")
        assert _lengths(engine) == (64, 100)
        with pytest.raises(sa.exc.DataError), engine.begin() as conn:
            conn.execute(
                sa.insert(patients), [{**_patient(org, "ß" * 33, 5), "mrn_folded": "ss" * 33}]
            )
        upgrade(url)
        assert _lengths(engine) == (192, 300)
        with engine.begin() as conn:
            conn.execute(
                sa.insert(patients), [{**_patient(org, long_mrn, 6), "mrn_folded": "ss" * 64}]
            )
        with engine.connect() as conn:
            assert conn.scalar(sa.select(sa.func.count()).select_from(patients)) == 4
            assert conn.scalar(sa.select(sa.func.count()).select_from(devices)) == 2
    finally:
        engine.dispose()
        drop_database(name)


def test_0003_and_0004_group_case_duplicates_by_the_databases_own_lower(services: None) -> None:
    """PostgreSQL's lower() folds 'İ1' (U+0130) to 'i1', so its unique index would hold 'İ1'
    and 'i1' to be one MRN (or serial); Python's str.lower gives 'i̇1' (with a combining dot).
    The refusals group the rows by the key the database computed: one group naming both, not
    two groups of one."""
    name = f"afogait_mig_{secrets.token_hex(4)}"
    url = create_database(name)
    engine = sa.create_engine(url, poolclass=sa.pool.NullPool)
    try:
        with engine.connect() as conn:
            assert conn.scalar(sa.text("SELECT lower('İ1')")) == "i1"  # the premise
        assert "İ1".lower() != "i1"
        upgrade(url, "0002")
        with engine.begin() as conn:
            owner = _clinic(conn)
            org, patient, _ = owner
            rows = [{**_patient(org, mrn, 0), "created_at": _at(k + 1)}
                    for k, mrn in enumerate(("İ1", "i1"))]  # fmt: skip
            conn.execute(sa.insert(Patient.__table__), rows)
        dotted, plain = (r["id"] for r in rows)
        assert _refusal(url) == [
            "migration 0003 (MRNs unique ignoring case) stopped before changing anything: 1 "
            "MRN(s) are held by more than one patient of an organisation under spellings that "
            "differ only by case; give all but one patient of each a distinct MRN (or merge "
            "the records), then upgrade again",
            f"table patients, column 'mrn': organisation {org}: patient {dotted} has 'İ1', "
            f"patient {plain} has 'i1' (the same MRN ignoring case)",
        ]
        with engine.begin() as conn:
            conn.execute(sa.delete(Patient.__table__).where(Patient.__table__.c.id == plain))
        upgrade(url, "0003")
        with engine.begin() as conn:
            devices = [{**_device(owner, serial, 0), "created_at": _at(k + 1)}
                       for k, serial in enumerate(("İ1", "i1"))]  # fmt: skip
            conn.execute(sa.insert(Device.__table__), devices)
        dotted, plain = (d["id"] for d in devices)
        assert _refusal(url) == [
            "migration 0004 (device serials unique ignoring case) stopped before changing "
            "anything: 1 serial(s) are held by more than one device of an organisation under "
            "spellings that differ only by case; give all but one device of each a distinct "
            "serial (or delete the devices registered twice), then upgrade again",
            f"table devices, column 'serial': organisation {org}: device {dotted} (patient "
            f"{patient}) has 'İ1', device {plain} (patient {patient}) has 'i1' (the same "
            f"serial ignoring case)",
        ]
    finally:
        engine.dispose()
        drop_database(name)


def test_0006_downgrades_on_sqlite_keeping_long_folded_identifiers(tmp_path: Path) -> None:
    """SQLite does not enforce a VARCHAR's length, so a folded MRN longer than the narrower
    column loses nothing there: the downgrade to 0005 runs (it refused on PostgreSQL's
    grounds before) and keeps the row whole, and the upgrade comes back."""
    url = f"sqlite:///{tmp_path / 'afogait.sqlite3'}"
    long_mrn = "ß" * 64
    upgrade(url)
    engine = sa.create_engine(url, poolclass=sa.pool.NullPool)
    try:
        org = uuid.uuid4()
        row = {**_patient(org, long_mrn, 1), "mrn_folded": long_mrn.casefold()}
        with engine.begin() as conn:
            conn.execute(sa.insert(Organisation.__table__),
                         [{"id": org, "name": "One", "created_at": _at(0)}])
            conn.execute(sa.insert(Patient.__table__), [row])
        downgrade(url, "0005")
        with engine.connect() as conn:
            assert conn.scalar(sa.text("SELECT version_num FROM alembic_version")) == "0005"
            assert conn.scalar(sa.text("SELECT mrn_folded FROM patients")) == "ss" * 64
        upgrade(url)
        assert _lengths(engine) == (192, 300)
    finally:
        engine.dispose()
