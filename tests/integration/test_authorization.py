"""The authorization matrix: every route of /openapi.json against every kind of caller.

Callers: anonymous; the owner organisation's clinician, admin, EHR client and device; another
organisation's clinician, EHR client and device. Rules: no caller outside the owner
organisation reads or changes the owner's data (they get 404 for its ids, empty lists
otherwise, and no response of theirs contains any of its ids); devices reach only the upload
route; EHR clients only read; anonymous callers reach only the public routes.
"""

from __future__ import annotations

import itertools
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db.models import Afo, Analysis, Device, GaitSession, Patient, SessionSummary
from tests.service_helpers import PATIENT, Clinic, imu_csv, make_clinic

PUBLIC = "public"
USER = "user"  # clinicians and admins of the owner organisation
READ = "read"  # users, and EHR clients with api.read
FHIR = "fhir"  # users, and EHR clients with fhir.read
ME = "me"  # users and EHR clients, about themselves
DEVICE = "device"  # devices only, about their own patient
UNSCOPED_USER = "unscoped-user"  # any user; no patient data involved

_counter = itertools.count()


@dataclass
class Ids:
    patient: str
    afo: str
    device: str
    spare_device: str
    session: str
    analysis: str
    whatif: str
    simulation: str
    summary: str  # a session summary: its Observations and Provenance are read by id


Build = Callable[[Ids], tuple[str, dict[str, Any]]]


def _n() -> int:
    return next(_counter)


ROUTES: dict[tuple[str, str], tuple[str, Build]] = {
    ("GET", "/healthz"): (PUBLIC, lambda i: ("/healthz", {})),
    ("GET", "/readyz"): (PUBLIC, lambda i: ("/readyz", {})),
    ("POST", "/api/v1/auth/token"): (
        PUBLIC,
        lambda i: ("/api/v1/auth/token", {"data": {"username": "x@y.z", "password": "p"}}),
    ),
    ("GET", "/api/v1/me"): (ME, lambda i: ("/api/v1/me", {})),
    ("POST", "/api/v1/patients"): (
        UNSCOPED_USER,
        lambda i: ("/api/v1/patients", {"json": {**PATIENT, "mrn": f"NEW-{_n()}"}}),
    ),
    ("GET", "/api/v1/patients"): (READ, lambda i: ("/api/v1/patients", {})),
    ("GET", "/api/v1/patients/{patient_id}"): (
        READ,
        lambda i: (f"/api/v1/patients/{i.patient}", {}),
    ),
    ("PATCH", "/api/v1/patients/{patient_id}"): (
        USER,
        lambda i: (f"/api/v1/patients/{i.patient}", {"json": {"mass_kg": 69.0}}),
    ),
    ("POST", "/api/v1/patients/{patient_id}/afos"): (
        USER,
        lambda i: (
            f"/api/v1/patients/{i.patient}/afos",
            {"json": {"label": f"afo {_n()}", "stiffness_nm_per_deg": 2.0}},
        ),
    ),
    ("GET", "/api/v1/patients/{patient_id}/afos"): (
        READ,
        lambda i: (f"/api/v1/patients/{i.patient}/afos", {}),
    ),
    ("POST", "/api/v1/patients/{patient_id}/devices"): (
        USER,
        lambda i: (
            f"/api/v1/patients/{i.patient}/devices",
            {"json": {"serial": f"SER-{_n()}", "afo_id": i.afo}},
        ),
    ),
    ("GET", "/api/v1/patients/{patient_id}/devices"): (
        READ,
        lambda i: (f"/api/v1/patients/{i.patient}/devices", {}),
    ),
    ("GET", "/api/v1/patients/{patient_id}/sessions"): (
        READ,
        lambda i: (f"/api/v1/patients/{i.patient}/sessions", {}),
    ),
    ("GET", "/api/v1/patients/{patient_id}/trends"): (
        READ,
        lambda i: (f"/api/v1/patients/{i.patient}/trends", {}),
    ),
    ("POST", "/api/v1/patients/{patient_id}/whatif"): (
        USER,
        lambda i: (
            f"/api/v1/patients/{i.patient}/whatif",
            {"json": {"stiffnesses_nm_per_deg": [1.0]}},
        ),
    ),
    ("POST", "/api/v1/device/sessions"): (
        DEVICE,
        lambda i: (
            "/api/v1/device/sessions",
            {"content": imu_csv(phase=0.01 * _n()), "headers": {"Content-Type": "text/csv"}},
        ),
    ),
    ("POST", "/api/v1/devices/{device_id}/sessions"): (
        USER,
        lambda i: (
            f"/api/v1/devices/{i.device}/sessions",
            {"content": imu_csv(phase=0.01 * _n()), "headers": {"Content-Type": "text/csv"}},
        ),
    ),
    ("POST", "/api/v1/devices/{device_id}/revoke"): (
        USER,
        lambda i: (f"/api/v1/devices/{i.spare_device}/revoke", {}),
    ),
    ("GET", "/api/v1/analyses/{analysis_id}"): (
        READ,
        lambda i: (f"/api/v1/analyses/{i.analysis}", {}),
    ),
    ("GET", "/api/v1/sessions/{session_id}"): (
        READ,
        lambda i: (f"/api/v1/sessions/{i.session}", {}),
    ),
    ("POST", "/api/v1/sessions/{session_id}/analyses"): (
        USER,
        # the uploaded session's analysis stays queued (no worker here): authorised callers
        # get the 409 of an analysis in flight, never a new one
        lambda i: (f"/api/v1/sessions/{i.session}/analyses", {}),
    ),
    ("GET", "/api/v1/sessions/{session_id}/results"): (
        READ,
        lambda i: (f"/api/v1/sessions/{i.session}/results", {}),
    ),
    ("GET", "/api/v1/sessions/{session_id}/cycles/{index}/trajectory"): (
        READ,
        lambda i: (f"/api/v1/sessions/{i.session}/cycles/0/trajectory", {}),
    ),
    ("GET", "/api/v1/whatif/{analysis_id}"): (READ, lambda i: (f"/api/v1/whatif/{i.whatif}", {})),
    ("POST", "/api/v1/simulate"): (
        UNSCOPED_USER,
        lambda i: (
            "/api/v1/simulate",
            # an incomplete body: authorised callers reach validation (422) without queueing a
            # job; the jobs are tested in test_whatif_and_simulate.py
            {"json": {"stature_m": 1.7, "mass_kg": 70.0}},
        ),
    ),
    ("GET", "/api/v1/simulations/{job_id}"): (
        USER,
        lambda i: (f"/api/v1/simulations/{i.simulation}", {}),
    ),
    ("GET", "/fhir/r4/Patient/{patient_id}"): (
        FHIR,
        lambda i: (f"/fhir/r4/Patient/{i.patient}", {}),
    ),
    ("GET", "/fhir/r4/Device/{device_id}"): (FHIR, lambda i: (f"/fhir/r4/Device/{i.device}", {})),
    ("GET", "/fhir/r4/Observation/{observation_id}"): (
        FHIR,
        lambda i: (f"/fhir/r4/Observation/{i.summary}-walking-speed", {}),
    ),
    ("GET", "/fhir/r4/Provenance/{provenance_id}"): (
        FHIR,
        lambda i: (f"/fhir/r4/Provenance/{i.summary}-provenance", {}),
    ),
    ("GET", "/fhir/r4/metadata"): (PUBLIC, lambda i: ("/fhir/r4/metadata", {})),
    ("GET", "/fhir/r4/Patient"): (
        FHIR,
        # the MRN in the URL: the Bundle's self link repeats the search the caller sent
        lambda i: (f"/fhir/r4/Patient?identifier={PATIENT['mrn']}", {}),
    ),
    ("GET", "/fhir/r4/Observation"): (
        FHIR,
        # the patient id in the URL: the Bundle's self link repeats the search the caller sent
        lambda i: (f"/fhir/r4/Observation?patient={i.patient}", {}),
    ),
}

# routes whose answer is about the caller's own organisation rather than an id in the path:
# another organisation gets a 2xx, with none of the owner's data in it
UNSCOPED = {
    ("GET", "/api/v1/me"),
    ("POST", "/api/v1/patients"),
    ("GET", "/api/v1/patients"),
    ("POST", "/api/v1/device/sessions"),
    ("POST", "/api/v1/simulate"),
    ("GET", "/fhir/r4/Observation"),
    ("GET", "/fhir/r4/Patient"),  # another organisation: an empty Bundle
}

CALLERS = (
    "anonymous",
    "owner-clinician",
    "owner-admin",
    "owner-ehr",
    "owner-device",
    "other-clinician",
    "other-ehr",
    "other-device",
)


def expected(caller: str, rule: str, route: tuple[str, str]) -> str:
    """'allowed', 'hidden' (404), 'forbidden' (403) or 'unauthenticated' (401)."""
    if rule == PUBLIC:
        return "allowed"
    if caller == "anonymous":
        return "unauthenticated"
    kind = caller.split("-", 1)[1]
    owner = caller.startswith("owner")
    permitted = {
        USER: {"clinician", "admin"},
        UNSCOPED_USER: {"clinician", "admin"},
        READ: {"clinician", "admin", "ehr"},
        FHIR: {"clinician", "admin", "ehr"},
        ME: {"clinician", "admin", "ehr"},
        DEVICE: {"device"},
    }[rule]
    if kind not in permitted:
        return "forbidden"
    if owner or route in UNSCOPED:
        return "allowed"
    return "hidden"


# routes whose request in the matrix is deliberately not a success: authorised callers must
# get past authentication and authorization (no 401/403/404), nothing more
REACHES_VALIDATION = {("POST", "/api/v1/auth/token"), ("POST", "/api/v1/simulate")}


def check(status: int, outcome: str, route: tuple[str, str]) -> bool:
    if outcome == "allowed" and route in REACHES_VALIDATION:
        return (
            status not in (403, 404)
            and status < 500
            and (status != 401 or route == ("POST", "/api/v1/auth/token"))
        )
    if outcome == "allowed":
        # 409: authorised, but the analysis is not finished (no worker in this test)
        return 200 <= status < 300 or status == 409
    return status == {"hidden": 404, "forbidden": 403, "unauthenticated": 401}[outcome]


@pytest.fixture(scope="module")
def world(it_client: TestClient, it_settings: Any) -> tuple[Clinic, Clinic, Ids]:
    from app.db.engine import sessionmaker_for

    tag = uuid.uuid4().hex[:6]
    with sessionmaker_for(it_settings.effective_database_url)() as db:
        owner = make_clinic(it_client, db, f"Owner {tag}")
        other = make_clinic(it_client, db, f"Other {tag}", patient={**PATIENT, "mrn": "OTHER-1"})
    c = it_client
    spare = c.post(
        f"/api/v1/patients/{owner.patient_id}/devices",
        json={"serial": f"SPARE-{tag}", "afo_id": owner.afo_id},
        headers=owner.clinician,
    ).json()["id"]
    upload = c.post(
        "/api/v1/device/sessions",
        content=imu_csv(),
        headers={**owner.device, "Content-Type": "text/csv"},
    ).json()
    whatif = c.post(
        f"/api/v1/patients/{owner.patient_id}/whatif",
        json={"stiffnesses_nm_per_deg": [0.5, 1.5]},
        headers=owner.clinician,
    ).json()
    simulation = c.post(
        "/api/v1/simulate",
        json={"stature_m": 1.7, "mass_kg": 70.0, "sex": "female"},
        headers=owner.clinician,
    ).json()
    with sessionmaker_for(it_settings.effective_database_url)() as db:
        summary_id = _succeeded_summary(db, owner.patient_id)
    ids = Ids(
        patient=owner.patient_id,
        afo=owner.afo_id,
        device=owner.device_id,
        spare_device=spare,
        session=upload["session_id"],
        analysis=upload["analysis_id"],
        whatif=whatif["analysis_id"],
        simulation=simulation["id"],
        summary=summary_id,
    )
    return owner, other, ids


def _succeeded_summary(db: Session, patient_id: str) -> str:
    """A session of the patient with a succeeded analysis and its summary, as the upload and
    a worker store them (no worker runs here; a session of its own, so the uploaded one's
    analysis stays queued): what the FHIR Observation and Provenance reads serve."""
    patient = db.get(Patient, uuid.UUID(patient_id))
    assert patient is not None
    device = db.scalars(sa.select(Device).where(Device.patient_id == patient.id)).first()
    assert device is not None
    session = GaitSession(
        organisation_id=patient.organisation_id, patient_id=patient.id, device_id=device.id,
        afo_id=device.afo_id, sha256=uuid.uuid4().hex * 2, size_bytes=10,
        content_type="text/csv", source_name="walk.csv", storage_key=f"k-{uuid.uuid4()}",
        meta={},
    )  # fmt: skip
    db.add(session)
    db.flush()
    analysis = Analysis(organisation_id=patient.organisation_id, patient_id=patient.id,
                        session_id=session.id, kind="session", status="succeeded",
                        progress=100.0, model_version="ppclmp-test")  # fmt: skip
    db.add(analysis)
    db.flush()
    summary = SessionSummary(
        organisation_id=patient.organisation_id, analysis_id=analysis.id, session_id=session.id,
        summary={"gait": {"walking_speed_m_s": {"mean": 0.9, "sd": 0.05, "n": 4}},
                 "n_cycles": 4, "n_feasible": 4},
    )  # fmt: skip
    db.add(summary)
    db.commit()
    return str(summary.id)


def headers_of(caller: str, owner: Clinic, other: Clinic) -> dict[str, str]:
    if caller == "anonymous":
        return {}
    clinic = owner if caller.startswith("owner") else other
    return {
        "clinician": clinic.clinician,
        "admin": clinic.admin,
        "ehr": clinic.ehr,
        "device": clinic.device,
    }[caller.split("-", 1)[1]]


def test_every_route_is_in_the_matrix(it_client: TestClient) -> None:
    paths = it_client.get("/openapi.json").json()["paths"]
    routes = {(m.upper(), p) for p, ops in paths.items() for m in ops}
    assert routes == set(ROUTES), (
        f"not in the matrix: {sorted(routes - set(ROUTES))}; gone: {sorted(set(ROUTES) - routes)}"
    )


@pytest.mark.parametrize("route", sorted(ROUTES), ids=lambda r: f"{r[0]} {r[1]}")
def test_route_against_every_caller(
    it_client: TestClient, world: tuple[Clinic, Clinic, Ids], route: tuple[str, str]
) -> None:
    owner, other, ids = world
    rule, build = ROUTES[route]
    secrets_of_owner = {
        ids.patient,
        ids.afo,
        ids.device,
        ids.spare_device,
        ids.session,
        ids.analysis,
        ids.whatif,
        ids.simulation,
        PATIENT["mrn"],
    }
    failures = []
    for caller in CALLERS:
        url, kwargs = build(ids)
        kwargs = dict(kwargs)
        kwargs["headers"] = {**kwargs.get("headers", {}), **headers_of(caller, owner, other)}
        r = it_client.request(route[0], url, **kwargs)
        outcome = expected(caller, rule, route)
        if not check(r.status_code, outcome, route):
            failures.append(f"{caller}: expected {outcome}, got {r.status_code} {r.text[:200]}")
        if r.status_code >= 500:
            failures.append(f"{caller}: server error {r.status_code}")
        if not caller.startswith("owner") and rule != PUBLIC:
            # (a problem body names the requested path: ids the caller sent are not a leak)
            leaked = [s for s in secrets_of_owner if s in r.text and s not in url]
            if leaked and route != ("POST", "/api/v1/patients"):
                failures.append(f"{caller}: response contains the owner's {leaked}")
    assert not failures, "\n".join(failures)


def test_nothing_of_the_owner_was_changed_by_others(
    world: tuple[Clinic, Clinic, Ids], it_db: Session
) -> None:
    """Runs after the matrix (file order): only the owner's clinician and admin changed rows."""
    _owner, other, ids = world
    pid = uuid.UUID(ids.patient)
    afos = it_db.scalars(sa.select(Afo).where(Afo.patient_id == pid)).all()
    devices = it_db.scalars(sa.select(Device).where(Device.patient_id == pid)).all()
    assert len(afos) == 1 + 2  # the first AFO, then one each by owner-clinician, owner-admin
    assert len(devices) == 2 + 2  # the device and the spare, then one each
    other_patients = it_db.scalars(
        sa.select(Patient).where(Patient.organisation_id != it_db.get(Patient, pid).organisation_id)
    ).all()
    assert all(p.mrn != PATIENT["mrn"] or str(p.id) == other.patient_id for p in other_patients)


def test_ehr_clients_do_not_see_simulation_jobs(
    it_client: TestClient, world: tuple[Clinic, Clinic, Ids], it_db: Session
) -> None:
    """A simulation job is a clinician's work item, not a patient result: through the generic
    analysis resource the owner's EHR client gets the 404 of an unknown id (no audit entry,
    as for any 404), while it still reads the organisation's session and what-if analyses."""
    from app.db.models import AuditEvent

    owner, _other, ids = world

    def audit_rows() -> int:
        it_db.expire_all()
        return it_db.scalar(
            sa.select(sa.func.count())
            .select_from(AuditEvent)
            .where(AuditEvent.resource_id == ids.simulation)
        ) or 0

    before = audit_rows()
    hidden = it_client.get(f"/api/v1/analyses/{ids.simulation}", headers=owner.ehr)
    unknown = it_client.get(f"/api/v1/analyses/{uuid.uuid4()}", headers=owner.ehr)
    assert hidden.status_code == unknown.status_code == 404
    assert hidden.json()["detail"] == unknown.json()["detail"]
    assert audit_rows() == before
    assert it_client.get(f"/api/v1/analyses/{ids.simulation}", headers=owner.clinician).json()[
        "kind"
    ] == "simulate"
    assert audit_rows() == before + 1
    for aid in (ids.analysis, ids.whatif):
        assert it_client.get(f"/api/v1/analyses/{aid}", headers=owner.ehr).status_code == 200
