"""The FHIR facade's HTTP behaviour against FHIR R4 (http.html, search.html,
operationoutcome.html): errors are OperationOutcomes, the Observation search's parameters
(date, _count, _format, code, unknown ones and ``Prefer: handling=strict``) and the Bundle's
links. Results are seeded as a worker would store them."""

from __future__ import annotations

import uuid
from datetime import UTC, datetime, timedelta
from typing import Any

import pytest
from fastapi.testclient import TestClient
from fhir.resources.R4B.bundle import Bundle
from fhir.resources.R4B.operationoutcome import OperationOutcome
from sqlalchemy.orm import Session

from app.api.problems import ApiError
from app.db.models import Analysis, GaitSession, Patient, SessionSummary
from tests.service_helpers import Clinic, make_clinic

GAIT = {
    "walking_speed_m_s": {"mean": 0.9, "sd": 0.05, "n": 4},
    "step_length_left_m": {"mean": 0.5, "sd": 0.02, "n": 4},
}
"""Two metrics per session: two Observations each."""


def seed_session(db: Session, clinic: Clinic, at: datetime) -> GaitSession:
    """A session recorded at ``at`` with a succeeded analysis and its summary."""
    patient = db.get(Patient, uuid.UUID(clinic.patient_id))
    assert patient is not None
    session = GaitSession(
        organisation_id=patient.organisation_id,
        patient_id=patient.id,
        device_id=uuid.UUID(clinic.device_id),
        afo_id=uuid.UUID(clinic.afo_id),
        sha256=uuid.uuid4().hex * 2,
        size_bytes=10,
        content_type="text/csv",
        source_name="walk.csv",
        storage_key=f"k-{uuid.uuid4()}",
        meta={},
        recorded_at=at,
    )
    db.add(session)
    db.flush()
    analysis = Analysis(
        organisation_id=patient.organisation_id,
        patient_id=patient.id,
        session_id=session.id,
        kind="session",
        status="succeeded",
        progress=100.0,
        model_version="ppclmp-test",
        finished_at=at + timedelta(minutes=5),
    )
    db.add(analysis)
    db.flush()
    db.add(
        SessionSummary(
            organisation_id=patient.organisation_id,
            analysis_id=analysis.id,
            session_id=session.id,
            summary={"gait": GAIT, "n_cycles": 4, "n_feasible": 4},
        )
    )
    db.commit()
    return session


AT = [
    datetime(2026, 2, 27, 23, 30, tzinfo=UTC),
    datetime(2026, 3, 1, 0, 0, tzinfo=UTC),
    datetime(2026, 3, 15, 12, 0, 30, tzinfo=UTC),
    datetime(2026, 3, 31, 23, 59, 59, tzinfo=UTC),
    datetime(2026, 4, 1, 0, 0, tzinfo=UTC),
]


@pytest.fixture
def clinic(client: TestClient, db: Session) -> Clinic:
    clinic = make_clinic(client, db, "Clinic F")
    for at in AT:
        seed_session(db, clinic, at)
    return clinic


def search(client: TestClient, clinic: Clinic, headers: dict[str, str] | None = None,
           **params: Any) -> Any:
    return client.get(
        "/fhir/r4/Observation",
        params={"patient": clinic.patient_id, **params},
        headers={**clinic.ehr, **(headers or {})},
    )


def matches(r: Any) -> list[dict[str, Any]]:
    assert r.status_code == 200, r.text
    Bundle.model_validate(r.json())
    return [e["resource"] for e in r.json()["entry"] if e["search"]["mode"] == "match"]


def effective(r: Any) -> list[str]:
    return sorted({o["effectiveDateTime"][:19] for o in matches(r)})


def link(r: Any, relation: str) -> str | None:
    return next((x["url"] for x in r.json().get("link", []) if x["relation"] == relation), None)


def assert_outcome(
    r: Any, status: int, code: str, *, expression: str | None = None, says: str = ""
) -> dict[str, Any]:
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == "application/fhir+json"
    body = r.json()
    OperationOutcome.model_validate(body)
    issue = body["issue"][0]
    assert issue["severity"] == "error" and issue["code"] == code, body
    assert says in issue["diagnostics"], body
    if expression is not None:
        assert issue["expression"] == [expression], body
    assert "Traceback" not in r.text and "File \"" not in r.text
    return issue


# ------------------------------------------------------------------------------- errors
def test_every_error_under_fhir_is_an_operation_outcome(
    client: TestClient, db: Session, monkeypatch: pytest.MonkeyPatch
) -> None:
    clinic = make_clinic(client, db, "Clinic F")
    other = make_clinic(client, db, "Clinic G")
    pid = clinic.patient_id
    # 401 keeps WWW-Authenticate
    r = client.get(f"/fhir/r4/Patient/{pid}")
    assert_outcome(r, 401, "login", says="missing or invalid bearer token")
    assert r.headers["WWW-Authenticate"] == "Bearer"
    assert_outcome(
        client.get(f"/fhir/r4/Patient/{pid}", headers={"Authorization": "Bearer nope"}),
        401, "login", says="invalid or expired access token",
    )  # fmt: skip
    # 403: a device may not read FHIR
    assert_outcome(
        client.get(f"/fhir/r4/Patient/{pid}", headers=clinic.device), 403, "forbidden",
        says="fhir.read",
    )  # fmt: skip
    # 404: unknown and other organisations' ids alike; an unknown FHIR route
    for url in (f"/fhir/r4/Patient/{other.patient_id}", f"/fhir/r4/Device/{uuid.uuid4()}"):
        assert_outcome(client.get(url, headers=clinic.ehr), 404, "not-found", says="not found")
    assert_outcome(client.get("/fhir/r4/Encounter", headers=clinic.ehr), 404, "not-found")
    # 405
    assert_outcome(
        client.post("/fhir/r4/Observation", headers=clinic.ehr), 405, "not-supported"
    )
    # 422 (as before): a path id that is not a UUID, a missing patient
    assert_outcome(
        client.get("/fhir/r4/Patient/abc", headers=clinic.ehr), 422, "invalid",
        expression="patient_id",
    )  # fmt: skip
    assert_outcome(
        client.get("/fhir/r4/Observation", headers=clinic.ehr), 422, "invalid",
        expression="patient",
    )  # fmt: skip
    # 400 naming the parameter
    issue = assert_outcome(
        client.get("/fhir/r4/Observation", params={"patient": "nope"}, headers=clinic.ehr),
        400, "invalid", expression="patient", says="patient must be a Patient id",
    )  # fmt: skip
    assert issue["location"] == ["http.patient"]

    # 429 keeps Retry-After; 500 has no stack trace
    def throttled(*_: Any, **__: Any) -> None:
        raise ApiError(429, "too many requests", headers={"Retry-After": "7"})

    monkeypatch.setattr("app.fhir.patient_resource", throttled)
    r = client.get(f"/fhir/r4/Patient/{pid}", headers=clinic.ehr)
    assert_outcome(r, 429, "throttled", says="too many requests")
    assert r.headers["Retry-After"] == "7"

    def broken(*_: Any, **__: Any) -> None:
        raise RuntimeError("secret internals")

    monkeypatch.setattr("app.fhir.patient_resource", broken)
    with TestClient(client.app, raise_server_exceptions=False) as quiet:
        r = quiet.get(f"/fhir/r4/Patient/{pid}", headers=clinic.ehr)
    assert_outcome(r, 500, "exception", says="internal error")
    assert "secret internals" not in r.text


def test_api_errors_stay_problem_details(client: TestClient, db: Session) -> None:
    clinic = make_clinic(client, db, "Clinic F")
    r = client.get(f"/api/v1/patients/{uuid.uuid4()}", headers=clinic.clinician)
    assert r.status_code == 404
    assert r.headers["content-type"] == "application/problem+json"
    assert r.json()["instance"].startswith("/api/v1/patients/")
    r = client.get("/api/v1/patients")
    assert r.headers["content-type"] == "application/problem+json"
    assert r.headers["WWW-Authenticate"] == "Bearer" and r.json()["status"] == 401


def test_fhir_errors_are_documented_as_operation_outcomes(client: TestClient) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    for path in ("/fhir/r4/Patient/{patient_id}", "/fhir/r4/Observation"):
        responses = paths[path]["get"]["responses"]
        for status in ("400", "401", "403", "404", "422"):
            assert list(responses[status]["content"]) == ["application/fhir+json"], (path, status)
