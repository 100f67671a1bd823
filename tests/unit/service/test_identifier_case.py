"""MRNs and device serials are compared after Unicode case folding (``str.casefold``) on the
embedded SQLite database too, whose own ``lower()`` folds ASCII only: 'äb-1' beside a stored
'ÄB-1' is a 409 naming the holder, and so is 'STRASSE' beside 'straße' (casefold folds 'ß' to
'ss', as a person typing an identifier in capitals does)."""

from __future__ import annotations

import uuid
from typing import Any

import httpx
import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db.models import Device, Patient
from tests.service_helpers import PATIENT, Clinic, make_clinic

URL = "/api/v1/patients"


@pytest.fixture
def clinic(client: TestClient, db: Session) -> Clinic:
    return make_clinic(client, db, "Folding Clinic")


def _patient(client: TestClient, clinic: Clinic, mrn: str) -> httpx.Response:
    return client.post(URL, json={**PATIENT, "mrn": mrn}, headers=clinic.clinician)


def _device(client: TestClient, clinic: Clinic, serial: str) -> httpx.Response:
    return client.post(
        f"{URL}/{clinic.patient_id}/devices",
        json={"serial": serial, "afo_id": clinic.afo_id},
        headers=clinic.clinician,
    )


def _conflict(r: httpx.Response, field: str) -> str:
    assert r.status_code == 409, r.text
    assert r.headers["content-type"] == "application/problem+json"
    problem: dict[str, Any] = r.json()
    assert problem["errors"] == [{"message": "already in use", "field": field}]
    return str(problem["detail"])


@pytest.mark.parametrize(
    ("stored", "sent"), [("ÄB-1", "äb-1"), ("straße", "STRASSE"), ("ΣΊΣΥΦΟΣ", "σίσυφος")]
)
def test_an_mrn_equal_after_case_folding_is_refused_naming_the_patient(
    client: TestClient, db: Session, clinic: Clinic, stored: str, sent: str
) -> None:
    first = _patient(client, clinic, stored)
    assert first.status_code == 201, first.text
    held = first.json()["id"]
    assert first.json()["mrn"] == stored  # stored as sent, only compared folded

    assert _conflict(_patient(client, clinic, sent), "mrn") == (
        f"a patient with MRN {stored!r} exists already (patient {held}); MRNs are compared "
        f"ignoring case, {sent!r} was sent"
    )
    db.rollback()
    assert db.execute(
        sa.select(Patient.mrn, Patient.mrn_folded).where(Patient.mrn_folded == sent.casefold())
    ).all() == [(stored, stored.casefold())]


def test_mrns_that_fold_apart_are_two_patients_and_other_organisations_are_their_own(
    client: TestClient, db: Session, clinic: Clinic
) -> None:
    assert _patient(client, clinic, "ÄB-1").status_code == 201
    assert _patient(client, clinic, "AB-1").status_code == 201  # 'ä' is not 'a'
    other = make_clinic(client, db, "Other Clinic", patient={**PATIENT, "mrn": "O-1"})
    assert _patient(client, other, "äb-1").status_code == 201


@pytest.mark.parametrize(("stored", "sent"), [("ÄB-1", "äb-1"), ("STRASSE-7", "straße-7")])
def test_a_serial_equal_after_case_folding_is_refused_naming_the_device(
    client: TestClient, db: Session, clinic: Clinic, stored: str, sent: str
) -> None:
    first = _device(client, clinic, stored)
    assert first.status_code == 201, first.text
    held = first.json()["id"]

    assert _conflict(_device(client, clinic, sent), "serial") == (
        f"a device with serial {stored!r} exists already (device {held}); serials are "
        f"compared ignoring case, {sent!r} was sent"
    )
    other = make_clinic(client, db, "Other Clinic", patient={**PATIENT, "mrn": "O-1"})
    assert _device(client, other, sent).status_code == 201  # another organisation's own
    db.rollback()
    assert sorted(
        db.scalars(sa.select(Device.serial).where(Device.serial_folded == sent.casefold())).all()
    ) == sorted([stored, sent])


def test_the_database_refuses_a_folded_duplicate_from_any_writer(
    db: Session, clinic: Clinic
) -> None:
    """The folded column is set by the model whenever the identifier is, and its unique
    constraint refuses what SQLite's lower() would have let through."""
    stored = db.get(Patient, uuid.UUID(clinic.patient_id))
    assert stored is not None
    copy = {c: getattr(stored, c) for c in ("organisation_id", "display_name", "stature_m",
                                             "mass_kg", "sex", "afo_side")}  # fmt: skip
    db.add(Patient(**copy, mrn="ÄB-9"))
    db.flush()
    db.add(Patient(**copy, mrn="äb-9"))
    with pytest.raises(sa.exc.IntegrityError, match="mrn_folded"):
        db.flush()
    db.rollback()


def test_the_patient_search_finds_an_mrn_by_its_folded_spelling(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Clinic S")
    created = client.post("/api/v1/patients", json={**PATIENT, "mrn": "ÄB-1"},
                          headers=clinic.clinician)
    assert created.status_code == 201, created.text
    for q in ("äb", "ÄB-1", "b-1"):
        found = client.get("/api/v1/patients", params={"q": q}, headers=clinic.clinician)
        assert found.status_code == 200, found.text
        assert [p["mrn"] for p in found.json()["items"]] == ["ÄB-1"], q
    none = client.get("/api/v1/patients", params={"q": "äb_"}, headers=clinic.clinician)
    assert none.json()["items"] == []  # '_' is a character, not LIKE's wildcard
