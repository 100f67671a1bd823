"""A patient's body as the API takes it and as the model runs it agree: optional measured
segment lengths are completed from the Table 2-1 ratios, a value the model cannot run is a 422
naming its field when it is entered (never a 201 and a 500 later), and the API's stature and
mass ranges are the model's."""

from __future__ import annotations

import uuid

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.analysis.session import subject_anthropometry
from app.db.models import Analysis, Patient
from app.errors import InputError
from app.model.anthropometry import anthropometry_from_stature
from tests.service_helpers import PATIENT, make_clinic
from tests.unit.service.test_api import assert_problem

SEGMENTS = {"upper_leg_m": 0.40, "lower_leg_m": 0.41, "ankle_height_m": 0.07}


def _count(db: Session, model: type) -> int:
    db.expire_all()
    return db.scalar(sa.select(sa.func.count()).select_from(model)) or 0


def test_partial_segment_lengths_are_completed_from_the_ratios() -> None:
    subject = {"stature_m": 1.72, "mass_kg": 68.0, "sex": "female", **SEGMENTS}
    body = subject_anthropometry(subject)
    ratios = anthropometry_from_stature(1.72, 68.0, "female")
    assert (body.upper_leg_m, body.lower_leg_m, body.ankle_height_m) == (0.40, 0.41, 0.07)
    assert (body.heel_length_m, body.midfoot_m, body.forefoot_m) == (
        ratios.heel_length_m, ratios.midfoot_m, ratios.forefoot_m)
    assert body.source == "measured+ratios"
    assert subject_anthropometry({**subject, "upper_leg_m": None}).upper_leg_m == (
        ratios.upper_leg_m)


def test_a_measured_foot_length_is_split_in_the_table_2_1_proportions() -> None:
    ratios = anthropometry_from_stature(1.72, 68.0, "male")
    body = subject_anthropometry(
        {"stature_m": 1.72, "mass_kg": 68.0, "sex": "male", "foot_length_m": 0.26}
    )
    assert body.foot_length_m == pytest.approx(0.26)
    scale = 0.26 / ratios.foot_length_m
    assert body.heel_length_m == pytest.approx(ratios.heel_length_m * scale)
    assert body.midfoot_m == pytest.approx(ratios.midfoot_m * scale)
    assert body.upper_leg_m == ratios.upper_leg_m


@pytest.mark.parametrize(
    ("extra", "field"),
    [({"upper_leg_m": 1.4}, "upper_leg_m"), ({"foot_length_m": 0.01}, "foot_length_m"),
     ({"upper_leg_m": "long"}, "upper_leg_m"), ({"mass_kg": 300.0}, "mass_kg")],
)
def test_a_body_the_model_cannot_run_is_an_input_error_naming_the_field(
    extra: dict, field: str
) -> None:
    with pytest.raises(InputError) as info:
        subject_anthropometry({"stature_m": 1.72, "mass_kg": 68.0, "sex": "male", **extra})
    assert info.value.problems[0].field == field


def test_a_patient_with_some_segment_lengths_gets_a_whatif(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    r = client.post("/api/v1/patients", json={**PATIENT, "mrn": "SEG", **SEGMENTS},
                    headers=clinic.clinician)
    assert r.status_code == 201, r.text
    pid = r.json()["id"]
    for body in ({}, {"lumped_parameters_basis": "population_defaults",
                      "stiffnesses_nm_per_deg": [1, 2]}):
        r = client.post(f"/api/v1/patients/{pid}/whatif", json=body, headers=clinic.clinician)
        assert r.status_code == 202, r.text
    r = client.patch(f"/api/v1/patients/{pid}", json={"foot_length_m": 0.25},
                     headers=clinic.clinician)
    assert r.status_code == 200, r.text
    r = client.post(f"/api/v1/patients/{pid}/whatif", json={}, headers=clinic.clinician)
    assert r.status_code == 202, r.text


@pytest.mark.parametrize(
    ("extra", "field", "words"),
    [({"upper_leg_m": 1.4}, "upper_leg_m", "allowed range"),
     ({"foot_length_m": 0.01}, "foot_length_m", "allowed range"),
     ({"ankle_height_m": 0.3}, "ankle_height_m", "x stature_m 1.72 m")],
)
def test_a_segment_length_the_model_cannot_run_is_refused_at_create_and_patch(
    client: TestClient, db: Session, extra: dict, field: str, words: str
) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    before = _count(db, Patient)
    r = client.post("/api/v1/patients", json={**PATIENT, "mrn": "BAD", **extra},
                    headers=clinic.clinician)
    assert words in assert_problem(r, 422, field)["detail"]
    assert _count(db, Patient) == before
    r = client.patch(f"/api/v1/patients/{clinic.patient_id}", json=extra,
                     headers=clinic.clinician)
    assert words in assert_problem(r, 422, field)["detail"]
    db.expire_all()
    stored = db.get(Patient, uuid.UUID(clinic.patient_id))
    assert stored is not None and getattr(stored, field) is None


def test_a_stature_patch_that_makes_a_stored_segment_implausible_names_that_segment(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    h = clinic.clinician
    r = client.patch(f"/api/v1/patients/{clinic.patient_id}", json={"upper_leg_m": 0.45},
                     headers=h)
    assert r.status_code == 200, r.text
    r = client.patch(f"/api/v1/patients/{clinic.patient_id}", json={"stature_m": 1.2}, headers=h)
    problem = assert_problem(r, 422, "upper_leg_m")
    assert "the stored value" in problem["detail"]
    assert client.get(f"/api/v1/patients/{clinic.patient_id}", headers=h).json()[
        "stature_m"] == PATIENT["stature_m"]
    # together with a new (or no) segment length it goes through
    r = client.patch(f"/api/v1/patients/{clinic.patient_id}",
                     json={"stature_m": 1.2, "upper_leg_m": None}, headers=h)
    assert r.status_code == 200, r.text


def test_a_stored_patient_the_model_cannot_run_gets_a_422_whatif_not_a_500(
    client: TestClient, db: Session
) -> None:
    # a row stored before the API checked bodies against the model
    clinic = make_clinic(client, db, "Clinic A")
    db.execute(sa.update(Patient).values(upper_leg_m=1.4))
    db.commit()
    before = _count(db, Analysis)
    r = client.post(f"/api/v1/patients/{clinic.patient_id}/whatif", json={},
                    headers=clinic.clinician)
    assert_problem(r, 422, "upper_leg_m")
    assert _count(db, Analysis) == before


def test_the_api_stature_and_mass_ranges_are_the_models() -> None:
    from app.model.anthropometry import BODY_MASS_RANGE_KG, STATURE_RANGE_M
    from app.schemas.domain import PatientCreate, SimulateRequest

    for model in (PatientCreate, SimulateRequest):
        props = model.model_json_schema()["properties"]
        assert (props["stature_m"]["minimum"], props["stature_m"]["maximum"]) == STATURE_RANGE_M
        assert (props["mass_kg"]["minimum"], props["mass_kg"]["maximum"]) == BODY_MASS_RANGE_KG


@pytest.mark.parametrize(
    ("field", "value"),
    [("stature_m", 0.6), ("stature_m", 0.99), ("stature_m", 2.5), ("mass_kg", 2.5),
     ("mass_kg", 19.9), ("mass_kg", 300.0)],
)
def test_a_body_outside_the_models_range_is_refused_at_the_request(
    client: TestClient, db: Session, field: str, value: float
) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    h = clinic.clinician
    patients, analyses = _count(db, Patient), _count(db, Analysis)
    assert_problem(client.post("/api/v1/patients", json={**PATIENT, "mrn": "X", field: value},
                               headers=h), 422, field)
    assert_problem(client.patch(f"/api/v1/patients/{clinic.patient_id}", json={field: value},
                                headers=h), 422, field)
    body = {"stature_m": 1.78, "mass_kg": 68.4, "sex": "male", field: value}
    assert_problem(client.post("/api/v1/simulate", json=body, headers=h), 422, field)
    assert (_count(db, Patient), _count(db, Analysis)) == (patients, analyses)


def test_the_models_range_limits_themselves_are_accepted(client: TestClient, db: Session) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    for i, (stature, mass) in enumerate([(1.0, 20.0), (2.3, 250.0)]):
        body = {**PATIENT, "mrn": f"EDGE-{i}", "stature_m": stature, "mass_kg": mass}
        r = client.post("/api/v1/patients", json=body, headers=clinic.clinician)
        assert r.status_code == 201, r.text


def test_the_mrn_cannot_be_changed_and_the_refusal_says_why(client: TestClient,
                                                            db: Session) -> None:
    """A review read "Extra inputs are not permitted" for ``PATCH {mrn}``; the MRN identifies
    the patient, and the problem says so on the field, with nothing changed."""
    clinic = make_clinic(client, db, "Clinic MRN")
    url = f"/api/v1/patients/{clinic.patient_id}"
    before = client.get(url, headers=clinic.clinician).json()
    body = assert_problem(client.patch(url, json={"mrn": "OTHER-1", "stature_m": 1.7},
                                       headers=clinic.clinician), 422, "mrn")
    assert "cannot be changed: the MRN identifies the patient" in body["detail"]
    assert client.get(url, headers=clinic.clinician).json() == before
