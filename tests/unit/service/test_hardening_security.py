"""Access hardening: rate limits and login backoff, security headers, strict CORS, an audit
entry for every read and write of patient data, and no secret or token in any log line."""

from __future__ import annotations

import logging
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from pydantic import ValidationError
from sqlalchemy.orm import Session

from app.db.engine import sessionmaker_for
from app.db.migrate import upgrade
from app.db.models import (
    Analysis,
    AuditEvent,
    CycleResult,
    GaitSession,
    SessionSummary,
    WhatifPrediction,
)
from app.main import create_app
from app.settings import Settings
from tests.service_helpers import PASSWORD, PATIENT, Clinic, imu_csv, make_clinic


def make_settings(tmp_path: Path, **overrides: Any) -> Settings:
    s = Settings(data_dir=tmp_path / "var", environment="test", reaper_interval_s=0, **overrides)
    s.ensure_dirs()
    upgrade(s.effective_database_url)
    return s


@pytest.fixture
def limited(tmp_path: Path) -> Iterator[tuple[TestClient, Session]]:
    """Hourly windows: no count can expire while a test runs, however slow the machine."""
    s = make_settings(
        tmp_path,
        login_rate_limit="4/hour",
        login_ip_rate_limit="12/hour",
        upload_rate_limit="2/hour",
    )
    with (
        TestClient(create_app(s, frontend_dir=None)) as c,
        sessionmaker_for(s.effective_database_url)() as db,
    ):
        yield c, db


def token_request(client: TestClient, email: str, password: str = PASSWORD) -> Any:
    return client.post("/api/v1/auth/token", data={"username": email, "password": password})


def assert_429(r: Any) -> None:
    assert r.status_code == 429, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    assert "too many requests" in r.json()["detail"]
    assert 1 <= int(r.headers["Retry-After"]) <= 3600


# ---------------------------------------------------------------------------- rate limits
def test_login_is_rate_limited_per_account_even_with_the_right_password(
    limited: tuple[TestClient, Session],
) -> None:
    client, db = limited
    make_clinic(client, db, "Clinic A")  # logs the clinician in once
    for _ in range(3):
        assert token_request(client, "clin@clinic-a.org").status_code == 200
    r = token_request(client, "clin@clinic-a.org")
    assert_429(r)
    assert "4 per 1 hour" in r.json()["detail"]
    # another account from the same address still has its own budget
    assert token_request(client, "admin@clinic-a.org").status_code == 200


def test_login_is_rate_limited_per_address_across_accounts(
    limited: tuple[TestClient, Session],
) -> None:
    client, db = limited
    make_clinic(client, db, "Clinic A")  # 3 token requests
    answers = [token_request(client, f"nobody{i}@x.org", "wrong").status_code for i in range(9)]
    assert answers == [401] * 9
    assert_429(token_request(client, "clin@clinic-a.org"))


def test_uploads_are_rate_limited_per_device_and_the_refused_one_is_not_stored(
    limited: tuple[TestClient, Session],
) -> None:
    client, db = limited
    clinic = make_clinic(client, db, "Clinic A")
    headers = {**clinic.device, "Content-Type": "text/csv"}
    for phase in (0.0, 1.0):
        body = imu_csv(phase=phase)
        assert (
            client.post("/api/v1/device/sessions", content=body, headers=headers).status_code == 202
        )
    r = client.post("/api/v1/device/sessions", content=imu_csv(phase=2.0), headers=headers)
    assert_429(r)
    db.expire_all()
    assert db.scalar(sa.select(sa.func.count()).select_from(GaitSession)) == 2


def test_repeated_failed_logins_back_off_even_for_the_right_password(
    client: TestClient, db: Session
) -> None:
    make_clinic(client, db, "Clinic A")
    for _ in range(5):
        assert token_request(client, "clin@clinic-a.org", "wrong").status_code == 401
    r = token_request(client, "clin@clinic-a.org")
    assert r.status_code == 429
    assert "too many failed logins" in r.json()["detail"]
    assert 1 <= int(r.headers["Retry-After"]) <= 61


# ---------------------------------------------------------------------------- headers, CORS
EXPECTED_HEADERS = {
    "X-Content-Type-Options": "nosniff",
    "X-Frame-Options": "DENY",
    "Referrer-Policy": "no-referrer",
    "Cross-Origin-Opener-Policy": "same-origin",
    "Cross-Origin-Resource-Policy": "same-origin",
}


def test_security_headers_on_success_error_api_and_fhir(client: TestClient, db: Session) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    answers = [
        client.get("/healthz"),
        client.get("/api/v1/patients", headers=clinic.clinician),
        client.get("/api/v1/patients"),  # 401
        client.get(f"/api/v1/patients/{uuid.uuid4()}", headers=clinic.clinician),  # 404
        client.get(f"/fhir/r4/Patient/{clinic.patient_id}", headers=clinic.ehr),
    ]
    for r in answers:
        for key, value in EXPECTED_HEADERS.items():
            assert r.headers.get(key) == value, (r.request.url, key)
        assert "max-age=" in r.headers["Strict-Transport-Security"]
        assert "frame-ancestors 'none'" in r.headers["Content-Security-Policy"]
        assert "camera=()" in r.headers["Permissions-Policy"]
    assert answers[1].headers["Cache-Control"] == "no-store"


def test_no_cors_by_default(client: TestClient) -> None:
    r = client.options(
        "/api/v1/patients",
        headers={"Origin": "https://evil.example", "Access-Control-Request-Method": "GET"},
    )
    assert "access-control-allow-origin" not in r.headers
    r = client.get("/healthz", headers={"Origin": "https://evil.example"})
    assert "access-control-allow-origin" not in r.headers


def test_cors_allows_only_the_configured_origins_without_credentials(tmp_path: Path) -> None:
    s = make_settings(tmp_path, cors_origins=["https://dashboard.clinic.example"])
    with TestClient(create_app(s, frontend_dir=None)) as client:
        ok = client.options(
            "/api/v1/patients",
            headers={
                "Origin": "https://dashboard.clinic.example",
                "Access-Control-Request-Method": "GET",
                "Access-Control-Request-Headers": "Authorization",
            },
        )
        assert ok.status_code == 200
        assert ok.headers["access-control-allow-origin"] == "https://dashboard.clinic.example"
        assert "access-control-allow-credentials" not in ok.headers
        assert "DELETE" not in ok.headers["access-control-allow-methods"]
        bad = client.options(
            "/api/v1/patients",
            headers={"Origin": "https://evil.example", "Access-Control-Request-Method": "GET"},
        )
        assert bad.status_code == 400
        assert "access-control-allow-origin" not in bad.headers
        simple = client.get("/healthz", headers={"Origin": "https://evil.example"})
        assert "access-control-allow-origin" not in simple.headers


@pytest.mark.parametrize("origins", [["*"], ["dashboard.example"], ["https://a.example", "*"]])
def test_wildcard_or_bare_cors_origins_are_refused(origins: list[str], tmp_path: Path) -> None:
    with pytest.raises(ValidationError, match="exact origins"):
        Settings(data_dir=tmp_path, cors_origins=origins)


# ---------------------------------------------------------------------------- audit
NOT_PATIENT_DATA = {
    ("GET", "/healthz"),
    ("GET", "/readyz"),
    ("POST", "/api/v1/auth/token"),
    ("GET", "/api/v1/me"),
    ("POST", "/api/v1/simulate"),
    ("GET", "/api/v1/simulations/{job_id}"),
    ("GET", "/fhir/r4/metadata"),
}


def seed_results(db: Session, clinic: Clinic, session_id: str) -> str:
    """Mark the session's analysis succeeded with one cycle and a summary, and add a succeeded
    what-if (what a worker would have stored); returns the what-if analysis id."""
    analysis = db.scalar(sa.select(Analysis).where(Analysis.session_id == uuid.UUID(session_id)))
    assert analysis is not None
    analysis.status, analysis.progress = "succeeded", 100.0
    org = analysis.organisation_id
    db.add(
        CycleResult(
            organisation_id=org,
            analysis_id=analysis.id,
            index=0,
            result={"index": 0},
            trajectory={"trajectory": {"t_s": [0.0]}, "anthropometry": {}},
        )
    )
    gait = {"walking_speed_m_s": {"mean": 1.1, "sd": 0.1, "n": 1}}
    db.add(
        SessionSummary(
            organisation_id=org,
            analysis_id=analysis.id,
            session_id=analysis.session_id,
            summary={"gait": gait, "n_cycles": 1, "n_feasible": 1},
        )
    )
    whatif = Analysis(
        organisation_id=org,
        patient_id=uuid.UUID(clinic.patient_id),
        kind="whatif",
        status="succeeded",
        model_version="test",
        parameters={},
        result={"recommendation": None},
    )
    db.add(whatif)
    db.flush()
    db.add(
        WhatifPrediction(
            organisation_id=org, analysis_id=whatif.id, index=0, k_afo_nm_per_deg=1.0, result={}
        )
    )
    db.commit()
    return str(whatif.id)


def test_every_read_and_write_of_patient_data_is_audited(client: TestClient, db: Session) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    up = client.post(
        "/api/v1/device/sessions",
        content=imu_csv(),
        headers={**clinic.device, "Content-Type": "text/csv"},
    )
    assert up.status_code == 202, up.text
    session_id, analysis_id = up.json()["session_id"], up.json()["analysis_id"]
    whatif_id = seed_results(db, clinic, session_id)
    summary_id = db.scalar(sa.select(SessionSummary.id).where(
        SessionSummary.session_id == uuid.UUID(session_id)))  # fmt: skip
    pid, did, c = clinic.patient_id, clinic.device_id, clinic.clinician
    files = {"file": ("w.csv", imu_csv(phase=3.0), "text/csv")}
    calls: list[tuple[str, str, dict[str, Any], dict[str, str], tuple[str, str, str]]] = [
        # method, route, request kwargs, headers, (actor kind, action, resource type)
        ("GET", "/api/v1/patients", {}, c, ("user", "read", "PatientList")),
        (
            "POST",
            "/api/v1/patients",
            {"json": {**PATIENT_B}},
            c,
            ("user", "create", "Patient"),
        ),
        ("GET", "/api/v1/patients/{patient_id}", {}, clinic.ehr, ("client", "read", "Patient")),
        (
            "PATCH",
            "/api/v1/patients/{patient_id}",
            {"json": {"mass_kg": 70.0}},
            c,
            ("user", "update", "Patient"),
        ),
        ("GET", "/api/v1/patients/{patient_id}/afos", {}, c, ("user", "read", "AfoList")),
        (
            "POST",
            "/api/v1/patients/{patient_id}/afos",
            {"json": {"label": "carbon", "stiffness_nm_per_deg": 2.0}},
            c,
            ("user", "create", "Afo"),
        ),
        ("GET", "/api/v1/patients/{patient_id}/devices", {}, c, ("user", "read", "DeviceList")),
        (
            "POST",
            "/api/v1/patients/{patient_id}/devices",
            {"json": {"serial": "IMU-2", "afo_id": clinic.afo_id}},
            c,
            ("user", "create", "Device"),
        ),
        ("GET", "/api/v1/patients/{patient_id}/sessions", {}, c, ("user", "read", "SessionList")),
        ("GET", "/api/v1/patients/{patient_id}/trends", {}, c, ("user", "read", "Trends")),
        (
            "POST",
            "/api/v1/patients/{patient_id}/whatif",
            {"json": {"stiffnesses_nm_per_deg": [1.0, 2.0]}},
            c,
            ("user", "create", "WhatIf"),
        ),
        (
            "POST",
            "/api/v1/device/sessions",
            {"content": imu_csv(phase=1.0), "headers": {"Content-Type": "text/csv"}},
            clinic.device,
            ("device", "create", "Session"),
        ),
        (
            "POST",
            "/api/v1/devices/{device_id}/sessions",
            {"files": files},
            c,
            ("user", "create", "Session"),
        ),
        ("GET", "/api/v1/analyses/{analysis_id}", {}, c, ("user", "read", "Analysis")),
        ("GET", "/api/v1/sessions/{session_id}", {}, c, ("user", "read", "Session")),
        (
            "GET",
            "/api/v1/sessions/{session_id}/results",
            {},
            clinic.ehr,
            ("client", "read", "SessionResults"),
        ),
        (
            "GET",
            "/api/v1/sessions/{session_id}/cycles/{index}/trajectory",
            {},
            c,
            ("user", "read", "CycleTrajectory"),
        ),
        ("GET", "/api/v1/whatif/{analysis_id}", {}, c, ("user", "read", "WhatIf")),
        (
            "GET",
            "/fhir/r4/Patient/{patient_id}",
            {},
            clinic.ehr,
            ("client", "read", "fhir:Patient"),
        ),
        ("GET", "/fhir/r4/Device/{device_id}", {}, clinic.ehr, ("client", "read", "fhir:Device")),
        (
            "GET",
            "/fhir/r4/Patient",
            {"params": {"identifier": PATIENT["mrn"]}},
            clinic.ehr,
            ("client", "read", "fhir:Patient"),
        ),
        ("GET", "/fhir/r4/Observation", {}, clinic.ehr, ("client", "read", "fhir:Observation")),
        (
            "GET",
            "/fhir/r4/Observation/{observation_id}",
            {},
            clinic.ehr,
            ("client", "read", "fhir:Observation"),
        ),
        (
            "GET",
            "/fhir/r4/Provenance/{provenance_id}",
            {},
            clinic.ehr,
            ("client", "read", "fhir:Provenance"),
        ),
        (  # the record was PATCHed above: the session's analysis is of another body
            "POST",
            "/api/v1/sessions/{session_id}/analyses",
            {},
            c,
            ("user", "create", "SessionReanalysis"),
        ),
        (
            "POST",
            "/api/v1/devices/{device_id}/revoke",
            {},
            c,
            ("user", "update", "Device"),
        ),
    ]
    values = {
        "patient_id": pid,
        "device_id": did,
        "session_id": session_id,
        "analysis_id": analysis_id,
        "index": "0",
        "observation_id": f"{summary_id}-walking-speed",
        "provenance_id": f"{summary_id}-provenance",
    }
    routes = {(m, p) for m, p, *_ in calls}
    openapi = client.get("/openapi.json").json()["paths"]
    every = {(m.upper(), p) for p, ops in openapi.items() for m in ops}
    assert every - NOT_PATIENT_DATA == routes, "a patient-data route is missing from this test"

    for method, route, kwargs, headers, (kind, action, resource) in calls:
        url = route.format(**values)
        if route == "/api/v1/whatif/{analysis_id}":
            url = route.format(analysis_id=whatif_id)
        if route == "/fhir/r4/Observation":
            kwargs = {"params": {"patient": pid}}
        extra = kwargs.pop("headers", {}) if "headers" in kwargs else {}
        known = set(db.scalars(sa.select(AuditEvent.id)).all())
        r = client.request(method, url, headers={**headers, **extra}, **kwargs)
        assert r.status_code < 300, (route, r.status_code, r.text)
        db.expire_all()
        new = [e for e in db.scalars(sa.select(AuditEvent)).all() if e.id not in known]
        mine = [e for e in new if e.route == f"{method} {route}"]
        assert len(mine) == 1, (route, [(e.route, e.action) for e in new])
        event = mine[0]
        assert (event.actor_kind, event.action, event.resource_type) == (kind, action, resource)
        assert event.actor_id and event.at is not None and event.client_ip
        assert str(event.organisation_id) == str(
            db.scalar(
                sa.select(Analysis.organisation_id).where(Analysis.id == uuid.UUID(analysis_id))
            )
        )
        if route != "/api/v1/patients":
            assert event.patient_id is not None, route


PATIENT_B = {
    "mrn": "MRN-002",
    "display_name": "Bo Example",
    "stature_m": 1.80,
    "mass_kg": 80.0,
    "sex": "male",
    "afo_side": "right",
}


# ---------------------------------------------------------------------------- secrets in logs
def test_no_password_token_or_secret_reaches_the_logs(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.DEBUG)
    settings = make_settings(tmp_path, secret_key="an-explicit-signing-key-" + "k" * 20)
    with (
        TestClient(create_app(settings, frontend_dir=None)) as client,
        sessionmaker_for(settings.effective_database_url)() as db,
    ):
        clinic = make_clinic(client, db, "Clinic A")
        token_request(client, "clin@clinic-a.org", "a wrong password 123")
        for body in (imu_csv(), b"garbage"):
            client.post(
                "/api/v1/device/sessions",
                content=body,
                headers={**clinic.device, "Content-Type": "text/csv"},
            )
        client.get("/api/v1/patients", headers={"Authorization": "Bearer not.a.valid.token.42"})
    logging.getLogger("afogait.test").info("settings in use: %r", settings)
    secrets = [
        PASSWORD,
        "a wrong password 123",
        settings.secret_key,
        clinic.clinician["Authorization"][7:],
        clinic.ehr["Authorization"][7:],
        clinic.device["Authorization"][7:],
        "not.a.valid.token.42",
    ]
    text = "\n".join(
        r.getMessage() + (str(r.exc_info[1]) if r.exc_info else "") for r in caplog.records
    )
    assert "settings in use" in text and "max_upload_bytes" in text  # the capture works
    for secret in secrets:
        assert secret not in text
