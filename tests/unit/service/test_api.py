"""Patients, AFOs, devices, tokens and errors on the embedded default (SQLite)."""

from __future__ import annotations

import time
import uuid

import httpx
import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db.models import AuditEvent, User
from app.security.tokens import TokenClaims, issue_token
from app.settings import Settings
from tests.service_helpers import PATIENT, bearer, make_clinic


def assert_problem(r: httpx.Response, status: int, field: str | None = None) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == "application/problem+json"
    body = r.json()
    assert body["status"] == status and body["title"] and body["detail"]
    if field is not None:
        assert field in [e["field"] for e in body["errors"]], body
    return body


def test_patient_create_read_update_and_search(client: TestClient, db: Session) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    h = clinic.clinician
    r = client.post(
        "/api/v1/patients",
        json={**PATIENT, "mrn": "MRN-002", "display_name": "Bob Other"},
        headers=h,
    )
    assert r.status_code == 201
    r = client.get("/api/v1/patients", params={"q": "bob"}, headers=h)
    assert [p["display_name"] for p in r.json()["items"]] == ["Bob Other"]
    r = client.get("/api/v1/patients", params={"limit": 1, "offset": 1}, headers=h)
    assert r.json()["total"] == 2 and len(r.json()["items"]) == 1
    r = client.patch(f"/api/v1/patients/{clinic.patient_id}", json={"mass_kg": 70.5}, headers=h)
    assert r.status_code == 200 and r.json()["mass_kg"] == 70.5
    assert client.get(f"/api/v1/patients/{clinic.patient_id}", headers=h).json()["mass_kg"] == 70.5


def test_bad_patient_bodies_name_the_field(client: TestClient, db: Session) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    h = clinic.clinician
    assert_problem(
        client.post("/api/v1/patients", json={**PATIENT, "mrn": "x", "shoe": 42}, headers=h),
        422,
        "shoe",
    )
    assert_problem(
        client.post("/api/v1/patients", json={**PATIENT, "mrn": "x", "stature_m": 17.2}, headers=h),
        422,
        "stature_m",
    )
    assert_problem(
        client.post(
            "/api/v1/patients", json={**PATIENT, "mrn": "x", "afo_side": "both"}, headers=h
        ),
        422,
        "afo_side",
    )
    assert_problem(client.post("/api/v1/patients", json=PATIENT, headers=h), 409, "mrn")
    assert_problem(
        client.patch(
            f"/api/v1/patients/{clinic.patient_id}", json={"display_name": None}, headers=h
        ),
        422,
    )
    assert_problem(
        client.patch(f"/api/v1/patients/{clinic.patient_id}", json={"mrn": "changed"}, headers=h),
        422,
        "mrn",
    )
    assert_problem(
        client.post(
            "/api/v1/patients",
            content=b"{not json",
            headers={**h, "Content-Type": "application/json"},
        ),
        422,
    )
    assert_problem(client.get("/api/v1/patients/not-a-uuid", headers=h), 422, "patient_id")
    assert_problem(client.get("/api/v1/patients", params={"limit": 0}, headers=h), 422, "limit")


def test_devices_need_an_afo_of_the_same_patient(client: TestClient, db: Session) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    h = clinic.clinician
    other = client.post("/api/v1/patients", json={**PATIENT, "mrn": "MRN-9"}, headers=h).json()
    r = client.post(
        f"/api/v1/patients/{other['id']}/devices",
        json={"serial": "IMU-2", "afo_id": clinic.afo_id},
        headers=h,
    )
    assert_problem(r, 422, "afo_id")
    r = client.post(
        f"/api/v1/patients/{clinic.patient_id}/devices",
        json={"serial": "IMU-clinic-a", "afo_id": clinic.afo_id},
        headers=h,
    )
    assert_problem(r, 409, "serial")
    listed = client.get(f"/api/v1/patients/{clinic.patient_id}/devices", headers=h).json()
    assert [d["id"] for d in listed] == [clinic.device_id]
    assert "token" not in listed[0]


def test_login_failures_lock_the_account(client: TestClient, db: Session) -> None:
    make_clinic(client, db, "Clinic A")
    for _ in range(5):
        r = client.post(
            "/api/v1/auth/token", data={"username": "clin@clinic-a.org", "password": "wrong"}
        )
        assert_problem(r, 401)
    r = client.post(
        "/api/v1/auth/token",
        data={"username": "clin@clinic-a.org", "password": "correct horse battery"},
    )
    assert_problem(r, 429)
    assert int(r.headers["Retry-After"]) > 0
    assert_problem(
        client.post("/api/v1/auth/token", data={"username": "nobody@x.org", "password": "x"}), 401
    )
    assert_problem(
        client.post("/api/v1/auth/token", data={"grant_type": "password"}), 422, "username"
    )
    assert_problem(
        client.post("/api/v1/auth/token", data={"grant_type": "implicit"}), 400, "grant_type"
    )


def test_expired_tampered_and_foreign_tokens_are_refused(
    client: TestClient, db: Session, settings: Settings
) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    user = db.scalar(sa.select(User).where(User.email == "clin@clinic-a.org"))
    assert user is not None
    claims = TokenClaims(
        kind="user",
        subject_id=user.id,
        organisation_id=user.organisation_id,
        role="clinician",
        scopes=frozenset(),
    )
    expired = issue_token(
        claims=claims, secret=settings.signing_key, ttl_s=60, now=time.time() - 3600
    )
    forged = issue_token(claims=claims, secret="another key" * 4, ttl_s=60)
    for token in (expired, forged, clinic.clinician["Authorization"][7:] + "x"):
        assert_problem(client.get("/api/v1/patients", headers=bearer(token)), 401)
    assert_problem(client.get("/api/v1/patients", headers={"Authorization": "Basic eDp5"}), 401)


def test_ehr_client_scopes(client: TestClient, db: Session) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    from app.api.service import create_client

    fhir_only, secret = create_client(
        db=db, organisation="Clinic A", name="FHIR only", scopes=frozenset({"fhir.read"})
    )
    db.commit()
    r = client.post(
        "/api/v1/auth/token",
        data={
            "grant_type": "client_credentials",
            "client_id": fhir_only.client_id,
            "client_secret": secret,
        },
    )
    assert r.json()["scope"] == "fhir.read"
    h = bearer(r.json()["access_token"])
    assert client.get(f"/fhir/r4/Patient/{clinic.patient_id}", headers=h).status_code == 200
    assert_problem(client.get(f"/api/v1/patients/{clinic.patient_id}", headers=h), 403)
    r = client.post(
        "/api/v1/auth/token",
        data={
            "grant_type": "client_credentials",
            "client_id": fhir_only.client_id,
            "client_secret": secret,
            "scope": "api.read",
        },
    )
    assert_problem(r, 400)
    r = client.post(
        "/api/v1/auth/token",
        data={
            "grant_type": "client_credentials",
            "client_id": fhir_only.client_id,
            "client_secret": "wrong",
        },
    )
    assert_problem(r, 401)
    me = client.get("/api/v1/me", headers=clinic.ehr).json()
    assert me["kind"] == "client" and me["scopes"] == ["api.read", "fhir.read"]


def test_reads_and_writes_of_patient_data_are_audited(client: TestClient, db: Session) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    client.get(f"/api/v1/patients/{clinic.patient_id}", headers=clinic.ehr)
    events = db.scalars(sa.select(AuditEvent).order_by(AuditEvent.at)).all()
    kinds = [(e.actor_kind, e.action, e.resource_type) for e in events]
    assert ("user", "create", "Patient") in kinds
    assert ("user", "create", "Device") in kinds
    last = events[-1]
    assert (last.actor_kind, last.action, last.resource_type) == ("client", "read", "Patient")
    assert str(last.patient_id) == clinic.patient_id
    assert last.client_ip and last.route == "GET /api/v1/patients/{patient_id}"


def test_health_docs_and_unknown_routes(client: TestClient) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}
    ready = client.get("/readyz")
    assert ready.status_code == 200 and ready.json()["checks"] == {"database": "ok", "broker": "ok"}
    assert "/api/v1/device/sessions" in client.get("/openapi.json").json()["paths"]
    assert client.get("/docs").status_code == 200
    assert_problem(client.get("/api/v1/nothing"), 404)
    r = client.get("/healthz")
    assert r.headers["X-Content-Type-Options"] == "nosniff"


def test_whatif_requests_are_validated_and_queued(
    client: TestClient, db: Session, settings: Settings
) -> None:
    from app.db.models import Analysis
    from tests.unit.service.conftest import broker_messages

    clinic = make_clinic(client, db, "Clinic A")
    url = f"/api/v1/patients/{clinic.patient_id}/whatif"
    h = clinic.clinician
    assert_problem(
        client.post(url, json={"stiffnesses_nm_per_deg": [60.0]}, headers=h),
        422,
        "stiffnesses_nm_per_deg",
    )
    assert_problem(client.post(url, json={"objective": "beauty"}, headers=h), 422, "objective")
    assert_problem(client.post(url, json={"weights": {"joy": 1.0}}, headers=h), 422, "weights")
    assert_problem(
        client.post(url, json={"session_id": clinic.device_id}, headers=h), 422, "session_id"
    )
    assert broker_messages(settings) == []
    r = client.post(url, json={"stiffnesses_nm_per_deg": [2.0, 0.5, 2.0]}, headers=h)
    assert r.status_code == 202
    analysis = db.get(Analysis, uuid.UUID(r.json()["analysis_id"]))
    assert analysis is not None and analysis.kind == "whatif"
    assert analysis.parameters["k_afo_values"] == [0.5, 2.0]  # sorted, unique
    assert analysis.parameters["lumped_parameters"] is None  # no analysed session yet
    assert len(broker_messages(settings)) == 1
    assert_problem(client.get(f"/api/v1/whatif/{analysis.id}", headers=h), 409)
