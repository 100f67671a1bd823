"""A device serial is unique in its organisation ignoring case, on PostgreSQL: 'imu-7' beside
'IMU-7' is a 409 naming the device that holds it, also when the two are registered at the same
moment (the losing insert's IntegrityError was a 500), and the database's own unique
constraint refuses it to any writer that skips the API."""

from __future__ import annotations

import uuid
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import httpx
import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db import repository as repo
from app.db.models import Device
from tests.integration.interleave import both_miss_before_either_writes
from tests.service_helpers import PATIENT, Clinic, make_clinic


@pytest.fixture
def clinic(it_client: TestClient, it_db: Session) -> Clinic:
    tag = uuid.uuid4().hex[:6]
    return make_clinic(it_client, it_db, f"Serial {tag}", patient={**PATIENT, "mrn": f"S-{tag}"})


def _register(client: TestClient, clinic: Clinic, serial: str) -> httpx.Response:
    return client.post(
        f"/api/v1/patients/{clinic.patient_id}/devices",
        json={"serial": serial, "afo_id": clinic.afo_id},
        headers=clinic.clinician,
    )


def _conflict(r: httpx.Response) -> dict[str, Any]:
    assert r.status_code == 409, r.text
    assert r.headers["content-type"] == "application/problem+json"
    problem: dict[str, Any] = r.json()
    assert problem["errors"] == [{"message": "already in use", "field": "serial"}]
    return problem


def _serials(db: Session, clinic: Clinic, folded: str) -> list[str]:
    """The organisation's stored serials equal to ``folded`` ignoring case."""
    db.rollback()
    organisation = db.scalar(
        sa.select(Device.organisation_id).where(Device.id == uuid.UUID(clinic.device_id))
    )
    return sorted(
        db.scalars(
            sa.select(Device.serial).where(
                Device.organisation_id == organisation, Device.serial_folded == folded
            )
        ).all()
    )


def test_a_serial_differing_only_by_case_is_refused_naming_the_device_that_holds_it(
    it_client: TestClient, it_db: Session, clinic: Clinic
) -> None:
    tag = uuid.uuid4().hex[:6]
    first = _register(it_client, clinic, f"IMU-{tag}")
    assert first.status_code == 201, first.text
    held = first.json()["id"]

    lower = _conflict(_register(it_client, clinic, f"imu-{tag}"))
    assert lower["detail"] == (
        f"a device with serial 'IMU-{tag}' exists already (device {held}); serials are "
        f"compared ignoring case, 'imu-{tag}' was sent"
    )
    same = _conflict(_register(it_client, clinic, f"IMU-{tag}"))
    assert same["detail"] == f"a device with serial 'IMU-{tag}' exists already (device {held})"
    assert _serials(it_db, clinic, f"imu-{tag}") == [f"IMU-{tag}"]

    # another organisation's serials are its own
    other = make_clinic(it_client, it_db, f"Other {tag}", patient={**PATIENT, "mrn": f"T-{tag}"})
    assert _register(it_client, other, f"imu-{tag}").status_code == 201


def test_the_database_refuses_a_case_duplicate_serial_from_any_writer(
    it_db: Session, clinic: Clinic
) -> None:
    stored = it_db.get(Device, uuid.UUID(clinic.device_id))
    assert stored is not None
    it_db.add(Device(organisation_id=stored.organisation_id, patient_id=stored.patient_id,
                     afo_id=stored.afo_id, serial=stored.serial.upper(),
                     token_hash=uuid.uuid4().hex))  # fmt: skip
    with pytest.raises(sa.exc.IntegrityError, match="uq_devices_organisation_id_serial_folded"):
        it_db.flush()
    it_db.rollback()


def test_two_case_variants_registered_at_once_make_one_device_and_a_409(
    it_client: TestClient,
    it_db: Session,
    clinic: Clinic,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Both requests look the serial up (and find nothing) before either inserts; the unique
    index refuses the second insert, which is then answered like a stored duplicate (it was a
    500)."""
    tag = uuid.uuid4().hex[:6]
    both_miss_before_either_writes(monkeypatch, repo, "device_with_serial")
    with ThreadPoolExecutor(max_workers=2) as pool:
        answers = list(
            pool.map(lambda s: _register(it_client, clinic, s), [f"ab-{tag}", f"AB-{tag}"])
        )

    assert sorted(r.status_code for r in answers) == [201, 409], [r.text for r in answers]
    created = next(r for r in answers if r.status_code == 201).json()
    refused = _conflict(next(r for r in answers if r.status_code == 409))
    sent = "AB" if created["serial"] == f"ab-{tag}" else "ab"
    assert refused["detail"] == (
        f"a device with serial {created['serial']!r} exists already (device {created['id']}); "
        f"serials are compared ignoring case, '{sent}-{tag}' was sent"
    )
    assert _serials(it_db, clinic, f"ab-{tag}") == [created["serial"]]
