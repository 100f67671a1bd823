"""Hostile request bodies and query strings: each is refused with a problem body that names the
field (never a 500, never a silent coercion), and nothing is written."""

from __future__ import annotations

import json

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db.models import Afo, Analysis, Patient
from tests.service_helpers import PATIENT, imu_csv, make_clinic
from tests.unit.service.test_api import assert_problem

SIMULATE = {"stature_m": 1.78, "mass_kg": 68.4, "sex": "male", "k_afo_nm_per_deg": 0.0}


def _count(db: Session, model: type) -> int:
    db.expire_all()
    return db.scalar(sa.select(sa.func.count()).select_from(model)) or 0


@pytest.mark.parametrize(
    ("field", "value"),
    [("stature_m", True), ("stature_m", False), ("mass_kg", "1e1"), ("mass_kg", "68"),
     ("upper_leg_m", True), ("foot_length_m", "0.25")],
)
def test_booleans_and_numeric_strings_are_not_clinical_numbers(
    client: TestClient, db: Session, field: str, value: object
) -> None:
    clinic = make_clinic(client, db, "Clinic S")
    before = _count(db, Patient)
    body = {**PATIENT, "mrn": "MRN-S", field: value}
    assert_problem(client.post("/api/v1/patients", json=body, headers=clinic.clinician), 422,
                   field)
    assert _count(db, Patient) == before
    r = client.patch(f"/api/v1/patients/{clinic.patient_id}", json={field: value},
                     headers=clinic.clinician)
    assert_problem(r, 422, field)


def test_json_integers_stay_accepted_as_numbers(client: TestClient, db: Session) -> None:
    clinic = make_clinic(client, db, "Clinic I")
    r = client.post("/api/v1/patients", json={**PATIENT, "mrn": "MRN-I", "mass_kg": 68},
                    headers=clinic.clinician)
    assert r.status_code == 201 and r.json()["mass_kg"] == 68.0
    r = client.post(f"/api/v1/patients/{clinic.patient_id}/afos",
                    json={"label": "rigid", "stiffness_nm_per_deg": 3}, headers=clinic.clinician)
    assert r.status_code == 201 and r.json()["stiffness_nm_per_deg"] == 3.0


@pytest.mark.parametrize("value", [True, "1.2"])
def test_afo_stiffness_must_be_a_number(client: TestClient, db: Session, value: object) -> None:
    clinic = make_clinic(client, db, "Clinic K")
    before = _count(db, Afo)
    r = client.post(f"/api/v1/patients/{clinic.patient_id}/afos",
                    json={"label": "x", "stiffness_nm_per_deg": value}, headers=clinic.clinician)
    assert_problem(r, 422, "stiffness_nm_per_deg")
    assert _count(db, Afo) == before


@pytest.mark.parametrize(
    ("body", "field"),
    [({"params": {"k_112": True}}, "params.k_112"),
     ({"params": {"k_112": "130"}}, "params.k_112"),
     ({"k_afo_nm_per_deg": True}, "k_afo_nm_per_deg"),
     ({"output_dt_s": "0.01"}, "output_dt_s"),
     ({"initial_state": {"theta_deg": [0, 0, 0, 0, 0, True], "thetadot_deg_s": [0] * 6}},
      "initial_state.theta_deg.5")],
)
def test_simulate_refuses_booleans_and_strings(
    client: TestClient, db: Session, body: dict, field: str
) -> None:
    clinic = make_clinic(client, db, "Clinic P")
    r = client.post("/api/v1/simulate", json={**SIMULATE, **body}, headers=clinic.clinician)
    assert_problem(r, 422, field)
    assert _count(db, Analysis) == 0


@pytest.mark.parametrize(
    ("body", "field"),
    [({"stiffnesses_nm_per_deg": [False, True]}, "stiffnesses_nm_per_deg.0"),
     ({"stiffnesses_nm_per_deg": ["3.4"]}, "stiffnesses_nm_per_deg.0"),
     ({"objective": "blend", "weights": {"walking_speed": True}}, "weights.walking_speed")],
)
def test_whatif_refuses_booleans_and_strings(
    client: TestClient, db: Session, body: dict, field: str
) -> None:
    clinic = make_clinic(client, db, "Clinic Q")
    r = client.post(f"/api/v1/patients/{clinic.patient_id}/whatif", json=body,
                    headers=clinic.clinician)
    assert_problem(r, 422, field)
    assert _count(db, Analysis) == 0


@pytest.mark.parametrize("raw", ["NaN", "Infinity", "-Infinity", "1e999"])
def test_non_finite_numbers_are_named_as_such(client: TestClient, db: Session, raw: str) -> None:
    clinic = make_clinic(client, db, "Clinic N")
    body = json.dumps({**PATIENT, "mrn": "MRN-N"}).replace('"stature_m": 1.72',
                                                            f'"stature_m": {raw}')
    r = client.post("/api/v1/patients", content=body,
                    headers={**clinic.clinician, "Content-Type": "application/json"})
    problem = assert_problem(r, 422, "stature_m")
    assert "finite number" in problem["detail"], problem
    body = json.dumps({"label": "x", "stiffness_nm_per_deg": 1.0}).replace("1.0", raw)
    r = client.post(f"/api/v1/patients/{clinic.patient_id}/afos", content=body,
                    headers={**clinic.clinician, "Content-Type": "application/json"})
    assert "finite number" in assert_problem(r, 422, "stiffness_nm_per_deg")["detail"]


@pytest.mark.parametrize("offset", ["9223372036854775808", "99999999999999999999", "-1"])
def test_page_offsets_past_any_database_integer_are_a_422(
    client: TestClient, db: Session, offset: str
) -> None:
    clinic = make_clinic(client, db, "Clinic O")
    for url in ("/api/v1/patients", f"/api/v1/patients/{clinic.patient_id}/sessions"):
        r = client.get(url, params={"offset": offset}, headers=clinic.clinician)
        assert_problem(r, 422, "offset")
    r = client.get("/api/v1/patients", params={"offset": 1_000_000_000}, headers=clinic.clinician)
    assert r.status_code == 200 and r.json()["items"] == []


@pytest.mark.parametrize("index", ["99999999999999999999", "9223372036854775808", "-1"])
def test_a_cycle_index_past_any_database_integer_is_a_422(
    client: TestClient, db: Session, index: str
) -> None:
    clinic = make_clinic(client, db, "Clinic T")
    up = client.post("/api/v1/device/sessions", content=imu_csv(),
                     headers={**clinic.device, "Content-Type": "text/csv"})
    assert up.status_code == 202, up.text
    r = client.get(f"/api/v1/sessions/{up.json()['session_id']}/cycles/{index}/trajectory",
                   headers=clinic.clinician)
    assert_problem(r, 422, "index")


@pytest.mark.parametrize("field", ["mrn", "display_name"])
@pytest.mark.parametrize("text", ["Ada\x00Example", "Ada\nExample", "Ada\x1bExample"])
def test_control_characters_in_text_fields_are_refused(
    client: TestClient, db: Session, field: str, text: str
) -> None:
    clinic = make_clinic(client, db, "Clinic C")
    before = _count(db, Patient)
    body = {**PATIENT, "mrn": "MRN-C", field: text}
    problem = assert_problem(
        client.post("/api/v1/patients", json=body, headers=clinic.clinician), 422, field)
    assert "control character" in problem["detail"]
    assert _count(db, Patient) == before
    r = client.post(f"/api/v1/patients/{clinic.patient_id}/afos",
                    json={"label": text, "stiffness_nm_per_deg": 1.0}, headers=clinic.clinician)
    assert_problem(r, 422, "label")


def test_a_search_for_a_control_character_is_refused_not_matching_everyone(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Clinic Z")
    r = client.get("/api/v1/patients", params={"q": "\x00"}, headers=clinic.clinician)
    assert_problem(r, 422, "q")
    r = client.get("/api/v1/patients", params={"q": "ada"}, headers=clinic.clinician)
    assert r.status_code == 200 and r.json()["total"] == 1


def test_a_value_the_database_refuses_is_a_422_problem(client: TestClient, db: Session) -> None:
    import sqlalchemy.exc
    from fastapi import FastAPI

    from app.api.problems import install

    app = FastAPI()
    install(app, retry_after_s=5)

    @app.get("/boom")
    @app.post("/boom")
    def boom() -> None:
        raise sqlalchemy.exc.DataError("INSERT", {}, ValueError("bad byte"))

    r = TestClient(app).get("/boom", params={"q": "x"})
    problem = assert_problem(r, 422)
    assert problem["type"].endswith("/validation")
    assert "Traceback" not in r.text and "bad byte" not in r.text
    assert problem["errors"][0]["source"] == "query"  # a search's value, not a body's
    r = TestClient(app).post("/boom", json={"note": "x"})
    assert assert_problem(r, 422)["errors"][0]["source"] == "body"


@pytest.mark.parametrize("field", ["stature_m", "mass_kg", "display_name", "sex", "afo_side"])
def test_patching_a_required_field_to_null_names_that_field(
    client: TestClient, db: Session, field: str
) -> None:
    clinic = make_clinic(client, db, "Clinic U")
    r = client.patch(f"/api/v1/patients/{clinic.patient_id}", json={field: None},
                     headers=clinic.clinician)
    problem = assert_problem(r, 422, field)
    assert "cannot be null" in problem["detail"] and "body" not in [
        e["field"] for e in problem["errors"]]
    r = client.patch(f"/api/v1/patients/{clinic.patient_id}", json={"upper_leg_m": None},
                     headers=clinic.clinician)
    assert r.status_code == 200, r.text


@pytest.mark.parametrize(
    ("raw", "message"),
    [(b'{"mrn": ', "malformed JSON at character 8: Expecting value"),
     (b'{"mrn": "a",}', "malformed JSON at character 12: Expecting property name enclosed in "
                        "double quotes"),
     (b"{'mrn': 'a'}", "malformed JSON at character 1: Expecting property name"),
     (b'{"mrn": "a",\n "display_name": }', "malformed JSON at character 30: Expecting value "
                                           "(line 2, column 18)")],
)
def test_a_malformed_json_body_says_where_and_why_on_the_field_body(
    client: TestClient, db: Session, raw: bytes, message: str
) -> None:
    clinic = make_clinic(client, db, "Clinic J")
    before = _count(db, Patient)
    h = {**clinic.clinician, "Content-Type": "application/json"}
    problem = assert_problem(client.post("/api/v1/patients", content=raw, headers=h), 422, "body")
    assert problem["errors"][0]["message"].startswith(message), problem
    assert problem["detail"] == f"body: {problem['errors'][0]['message']}"
    assert _count(db, Patient) == before
    r = client.post("/api/v1/simulate", content=b'{"stature_m": 1.7,', headers=h)
    assert assert_problem(r, 422, "body")["errors"][0]["message"] == (
        "malformed JSON at character 18: Expecting property name enclosed in double quotes")


@pytest.mark.parametrize(
    ("text", "code"),
    [("MRN-001\u200b", "U+200B"), ("\ufeffMRN-001", "U+FEFF"), ("MRN\u200d-001", "U+200D"),
     ("MRN-\u2060001", "U+2060"), ("MRN-001\u202e", "U+202E"), ("MRN\u00a0001", "U+00A0"),
     ("MRN\u2028001", "U+2028")],
)
def test_invisible_characters_in_identifiers_are_refused_not_a_second_record(
    client: TestClient, db: Session, text: str, code: str
) -> None:
    from app.db.models import Device

    clinic = make_clinic(client, db, "Clinic Z")  # MRN-001, device IMU-clinic-z
    h = clinic.clinician
    patients, devices = _count(db, Patient), _count(db, Device)
    problem = assert_problem(
        client.post("/api/v1/patients", json={**PATIENT, "mrn": text}, headers=h), 422, "mrn")
    assert code in problem["detail"] and "invisible character" in problem["detail"]
    serial = text.replace("MRN-001", "IMU-clinic-z").replace("MRN", "IMU-clinic-z")
    r = client.post(f"/api/v1/patients/{clinic.patient_id}/devices",
                    json={"serial": serial, "afo_id": clinic.afo_id}, headers=h)
    assert code in assert_problem(r, 422, "serial")["detail"]
    assert (_count(db, Patient), _count(db, Device)) == (patients, devices)
    # names keep them (a zero-width non-joiner or joiner is part of some scripts' spelling)
    r = client.post("/api/v1/patients",
                    json={**PATIENT, "mrn": "MRN-ZW", "display_name": "Mehr\u200cdad"}, headers=h)
    assert r.status_code == 201, r.text


@pytest.mark.parametrize(
    "content_type", [None, "text/plain", "application/x-www-form-urlencoded", "text/csv"]
)
def test_a_json_route_sent_another_content_type_is_a_415(
    client: TestClient, db: Session, content_type: str | None
) -> None:
    clinic = make_clinic(client, db, "Clinic T")
    h = dict(clinic.clinician)
    if content_type is not None:
        h["Content-Type"] = content_type
    before = _count(db, Patient)
    raw = json.dumps({**PATIENT, "mrn": "MRN-T"}).encode()
    problem = assert_problem(client.post("/api/v1/patients", content=raw, headers=h), 415,
                             "Content-Type")
    assert f"Content-Type {content_type or '(none)'!r} is not accepted" in problem["detail"]
    assert "application/json" in problem["detail"]
    assert _count(db, Patient) == before
    r = client.patch(f"/api/v1/patients/{clinic.patient_id}", content=b'{"mass_kg": 70}',
                     headers=h)
    assert_problem(r, 415, "Content-Type")
    # no body at all is still a missing body (422), and JSON with parameters is JSON
    assert_problem(client.post("/api/v1/patients", content=b"", headers=h), 422, "body")
    r = client.post("/api/v1/patients", content=raw,
                    headers={**clinic.clinician, "Content-Type": "application/json; charset=utf-8"})
    assert r.status_code == 201, r.text
