"""What the dashboard relies on from the API: the AFO stiffness bound is the model's, the
default what-if sweep contains the current AFO, a what-if says whether it ran on the patient's
fit or on population defaults, and trend points say when a session has no recording date."""

from __future__ import annotations

import uuid
from datetime import UTC, datetime

from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.analysis.whatif import DEFAULT_K_AFO_VALUES
from app.db.models import Analysis, GaitSession
from app.model.cycle import K_AFO_RANGE_NM_PER_DEG
from app.schemas.domain import K_AFO_MAX_NM_PER_DEG
from tests.service_helpers import make_clinic
from tests.unit.service.test_api import assert_problem
from tests.unit.service.test_whatif_parameters import _analysed_session


def test_the_api_stiffness_bound_is_the_models() -> None:
    assert K_AFO_RANGE_NM_PER_DEG[1] == K_AFO_MAX_NM_PER_DEG


def test_an_afo_or_a_simulation_above_the_models_range_is_a_422(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Clinic Bound")
    h = clinic.clinician
    url = f"/api/v1/patients/{clinic.patient_id}/afos"
    assert_problem(client.post(url, json={"label": "too stiff", "stiffness_nm_per_deg": 30},
                               headers=h), 422, "stiffness_nm_per_deg")
    r = client.post(url, json={"label": "stiffest", "stiffness_nm_per_deg": 20}, headers=h)
    assert r.status_code == 201, r.text
    body = {"stature_m": 1.78, "mass_kg": 68.4, "sex": "male", "k_afo_nm_per_deg": 50}
    assert_problem(client.post("/api/v1/simulate", json=body, headers=h), 422,
                   "k_afo_nm_per_deg")


def test_the_default_sweep_contains_the_sessions_afo_stiffness(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Clinic Sweep", stiffness=1.2)
    session_id = _analysed_session(client, db, clinic)
    url = f"/api/v1/patients/{clinic.patient_id}/whatif"
    r = client.post(url, json={"session_id": session_id}, headers=clinic.clinician)
    assert r.status_code == 202, r.text
    analysis = db.get(Analysis, uuid.UUID(r.json()["analysis_id"]))
    assert analysis is not None
    assert analysis.parameters["k_afo_values"] == sorted([*DEFAULT_K_AFO_VALUES, 1.2])
    assert analysis.n_tasks == len(DEFAULT_K_AFO_VALUES) + 1
    # a list the clinician gave is left as it is
    r = client.post(url, json={"session_id": session_id, "stiffnesses_nm_per_deg": [0, 3]},
                    headers=clinic.clinician)
    given = db.get(Analysis, uuid.UUID(r.json()["analysis_id"]))
    assert given is not None and given.parameters["k_afo_values"] == [0.0, 3.0]


def _finish(db: Session, analysis_id: str) -> None:
    analysis = db.get(Analysis, uuid.UUID(analysis_id))
    assert analysis is not None
    analysis.status, analysis.progress, analysis.result = "succeeded", 100.0, {}
    analysis.finished_at = datetime.now(UTC)
    db.commit()


def test_a_whatif_says_whether_it_used_the_patients_fit_or_population_defaults(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Clinic Basis")
    h = clinic.clinician
    url = f"/api/v1/patients/{clinic.patient_id}/whatif"
    defaults = client.post(url, json={"stiffnesses_nm_per_deg": [1]}, headers=h).json()
    _finish(db, defaults["analysis_id"])
    doc = client.get(f"/api/v1/whatif/{defaults['analysis_id']}", headers=h).json()
    assert doc["lumped_parameters_basis"] == "population_defaults"
    _analysed_session(client, db, clinic)
    fitted = client.post(url, json={"stiffnesses_nm_per_deg": [1]}, headers=h).json()
    _finish(db, fitted["analysis_id"])
    doc = client.get(f"/api/v1/whatif/{fitted['analysis_id']}", headers=h).json()
    assert doc["lumped_parameters_basis"] == "session"


def test_a_trend_point_without_a_recording_date_says_so(client: TestClient, db: Session) -> None:
    clinic = make_clinic(client, db, "Clinic Dates")
    session_id = _analysed_session(client, db, clinic)
    url = f"/api/v1/patients/{clinic.patient_id}/trends"
    session = db.get(GaitSession, uuid.UUID(session_id))
    assert session is not None
    session.recorded_at = None
    db.commit()
    point = client.get(url, headers=clinic.clinician).json()["sessions"][0]
    assert point["recorded_at"] is None
    assert point["date"]  # the upload date, as before
    session.recorded_at = datetime(2026, 3, 1, 9, 0, tzinfo=UTC)
    db.commit()
    point = client.get(url, headers=clinic.clinician).json()["sessions"][0]
    # written as the session routes write their instants (Z), not "+00:00"
    assert point["recorded_at"] == point["date"] == "2026-03-01T09:00:00Z"
    listed = client.get(f"/api/v1/sessions/{session_id}", headers=clinic.clinician).json()
    assert listed["recorded_at"] == "2026-03-01T09:00:00Z"
