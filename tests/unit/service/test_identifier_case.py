"""MRNs and device serials are unique in an organisation ignoring case for every letter, not
only ASCII ones, on the embedded SQLite database as on PostgreSQL
(tests/integration/test_mrn_case.py, test_device_serial_case.py): SQLite's built-in lower()
folds ASCII only, and afogait's connections replace it (app.db.engine)."""

from __future__ import annotations

from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from tests.service_helpers import PATIENT, make_clinic


def test_mrns_differing_only_by_the_case_of_a_non_ascii_letter_are_the_same(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Clinic U")
    answers = [
        (mrn, client.post("/api/v1/patients", json={**PATIENT, "mrn": mrn},
                          headers=clinic.clinician))
        for mrn in ["ÄB-1", "äb-1", "AB-1", "ab-1", "ÉLODIE-7", "élodie-7"]
    ]
    assert [(mrn, r.status_code) for mrn, r in answers] == [
        ("ÄB-1", 201), ("äb-1", 409), ("AB-1", 201), ("ab-1", 409),
        ("ÉLODIE-7", 201), ("élodie-7", 409)]
    assert answers[1][1].json()["detail"].startswith("a patient with MRN 'ÄB-1' exists already")


def test_serials_differing_only_by_the_case_of_a_non_ascii_letter_are_the_same(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Clinic V")
    path = f"/api/v1/patients/{clinic.patient_id}/devices"
    first = client.post(path, json={"serial": "ÅS-9", "afo_id": clinic.afo_id},
                        headers=clinic.clinician)
    again = client.post(path, json={"serial": "ås-9", "afo_id": clinic.afo_id},
                        headers=clinic.clinician)
    assert (first.status_code, again.status_code) == (201, 409), again.text
    assert again.json()["detail"].startswith("a device with serial 'ÅS-9' exists already")
