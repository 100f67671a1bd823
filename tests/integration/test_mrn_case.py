"""An MRN is unique in its organisation ignoring case, on PostgreSQL: 'AB123' beside 'ab123'
is a 409 naming the patient that holds it, also when the two are created at the same moment,
and the database's own unique constraint refuses it to any writer that skips the API."""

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
from app.db.models import Patient
from tests.integration.interleave import both_miss_before_either_writes
from tests.service_helpers import PATIENT, Clinic, make_clinic

URL = "/api/v1/patients"


@pytest.fixture
def clinic(it_client: TestClient, it_db: Session) -> Clinic:
    tag = uuid.uuid4().hex[:6]
    return make_clinic(it_client, it_db, f"Mrn {tag}", patient={**PATIENT, "mrn": f"M-{tag}"})


def _create(client: TestClient, clinic: Clinic, mrn: str) -> httpx.Response:
    return client.post(URL, json={**PATIENT, "mrn": mrn}, headers=clinic.clinician)


def _conflict(r: httpx.Response) -> dict[str, Any]:
    assert r.status_code == 409, r.text
    assert r.headers["content-type"] == "application/problem+json"
    problem: dict[str, Any] = r.json()
    assert problem["errors"] == [{"message": "already in use", "field": "mrn"}]
    return problem


def _holders(db: Session, clinic: Clinic, folded: str) -> list[str]:
    db.rollback()
    organisation = db.scalar(
        sa.select(Patient.organisation_id).where(Patient.id == uuid.UUID(clinic.patient_id))
    )
    return sorted(
        db.scalars(
            sa.select(Patient.mrn).where(
                Patient.organisation_id == organisation, Patient.mrn_folded == folded
            )
        ).all()
    )


def test_an_mrn_differing_only_by_case_is_refused_naming_the_patient_that_holds_it(
    it_client: TestClient, it_db: Session, clinic: Clinic
) -> None:
    tag = uuid.uuid4().hex[:6]
    first = _create(it_client, clinic, f"ab{tag}")
    assert first.status_code == 201, first.text
    held = first.json()["id"]

    upper = _conflict(_create(it_client, clinic, f"AB{tag}"))
    assert upper["detail"] == (
        f"a patient with MRN 'ab{tag}' exists already (patient {held}); MRNs are compared "
        f"ignoring case, 'AB{tag}' was sent"
    )
    same = _conflict(_create(it_client, clinic, f"ab{tag}"))
    assert same["detail"] == f"a patient with MRN 'ab{tag}' exists already (patient {held})"
    assert _holders(it_db, clinic, f"ab{tag}") == [f"ab{tag}"]

    # another organisation's MRNs are its own
    other = make_clinic(
        it_client, it_db, f"Other {tag}", patient={**PATIENT, "mrn": f"O-{tag}"}
    )
    assert _create(it_client, other, f"AB{tag}").status_code == 201

    # the list's search finds it whatever the case typed
    found = it_client.get(URL, params={"q": f"Ab{tag}"}, headers=clinic.clinician)
    assert found.status_code == 200, found.text
    assert [p["id"] for p in found.json()["items"]] == [held]


def test_the_database_refuses_a_case_duplicate_mrn_from_any_writer(
    it_db: Session, clinic: Clinic
) -> None:
    stored = it_db.get(Patient, uuid.UUID(clinic.patient_id))
    assert stored is not None
    copy = {c: getattr(stored, c) for c in ("organisation_id", "display_name", "stature_m",
                                             "mass_kg", "sex", "afo_side")}  # fmt: skip
    it_db.add(Patient(**copy, mrn=stored.mrn.lower()))
    with pytest.raises(sa.exc.IntegrityError, match="uq_patients_organisation_id_mrn_folded"):
        it_db.flush()
    it_db.rollback()


def test_two_case_variants_created_at_once_make_one_patient_and_a_409(
    it_client: TestClient,
    it_db: Session,
    clinic: Clinic,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Both requests look the MRN up (and find nothing) before either inserts; the unique
    index refuses the second insert, which is then answered like a stored duplicate (it was a
    500)."""
    tag = uuid.uuid4().hex[:6]
    both_miss_before_either_writes(monkeypatch, repo, "patient_with_mrn")
    with ThreadPoolExecutor(max_workers=2) as pool:
        answers = list(
            pool.map(lambda mrn: _create(it_client, clinic, mrn), [f"cd{tag}", f"CD{tag}"])
        )

    assert sorted(r.status_code for r in answers) == [201, 409], [r.text for r in answers]
    created = next(r for r in answers if r.status_code == 201).json()
    refused = _conflict(next(r for r in answers if r.status_code == 409))
    sent = "CD" if created["mrn"] == f"cd{tag}" else "cd"
    assert refused["detail"] == (
        f"a patient with MRN {created['mrn']!r} exists already (patient {created['id']}); "
        f"MRNs are compared ignoring case, '{sent}{tag}' was sent"
    )
    assert _holders(it_db, clinic, f"cd{tag}") == [created["mrn"]]
