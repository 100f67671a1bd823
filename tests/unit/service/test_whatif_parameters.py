"""Which lumped parameters a patient's what-if runs on, and the adaptation it uses."""

from __future__ import annotations

import uuid
from datetime import UTC, datetime

import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db.models import Analysis, CycleResult, SessionSummary
from tests.service_helpers import imu_csv, make_clinic
from tests.unit.service.test_api import assert_problem

MEASURED = {"swing_time_s": 0.55, "stance_time_s": 1.35, "double_stance_2_s": 0.34,
            "shank_pitch_deg": [53.1, -28.4, 46.2], "shank_pitch_rate_deg_s": [100.7, 70.8, 229.2],
            "shank_pitch_contralateral_hs_deg": 25.6}
FITTED = {"k_112": 132.1, "k_122": 20.2, "r_132": 1.49, "k_113": 26.3, "k_123": 3.85,
          "k_212": 140.5, "k_222": 19.9, "r_232": 1.43, "k_213": 20.5, "k_223": 7.73}


def _analysed_session(client: TestClient, db: Session, clinic) -> str:
    """Upload a session and store what a worker would: a succeeded analysis with one feasible
    and one infeasible cycle (the infeasible one's parameters must not count) and a summary."""
    up = client.post("/api/v1/device/sessions", content=imu_csv(),
                     headers={**clinic.device, "Content-Type": "text/csv"})
    assert up.status_code == 202, up.text
    analysis = db.scalar(sa.select(Analysis).where(
        Analysis.session_id == uuid.UUID(up.json()["session_id"])))
    assert analysis is not None
    analysis.status, analysis.progress = "succeeded", 100.0
    analysis.finished_at = datetime.now(UTC)
    for index, (feasible, scale) in enumerate(((True, 1.0), (False, 2.0))):
        db.add(CycleResult(
            organisation_id=analysis.organisation_id, analysis_id=analysis.id, index=index,
            result={"index": index, "feasible": feasible,
                    "model_lumped_parameters": {k: v * scale for k, v in FITTED.items()},
                    "measured": {**MEASURED, "swing_time_s": MEASURED["swing_time_s"] * scale}},
            trajectory={}))
    db.add(SessionSummary(
        organisation_id=analysis.organisation_id, analysis_id=analysis.id,
        session_id=analysis.session_id,
        summary={"gait": {}, "n_cycles": 2, "n_feasible": 1}))
    db.commit()
    return up.json()["session_id"]


def test_a_whatif_on_fitted_parameters_adapts_them_minimally_unless_told_not_to(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Clinic W")
    url = f"/api/v1/patients/{clinic.patient_id}/whatif"
    h = clinic.clinician
    # before any analysed session: the model defaults, held fixed
    r = client.post(url, json={"stiffnesses_nm_per_deg": [3.4]}, headers=h)
    assert r.status_code == 202, r.text
    first = db.get(Analysis, uuid.UUID(r.json()["analysis_id"]))
    assert first is not None and first.parameters["adaptation"] == "none"
    assert first.parameters["lumped_parameters"] is None

    session_id = _analysed_session(client, db, clinic)
    r = client.post(url, json={"stiffnesses_nm_per_deg": [3.4]}, headers=h)
    assert r.status_code == 202, r.text
    fitted = db.get(Analysis, uuid.UUID(r.json()["analysis_id"]))
    assert fitted is not None
    assert fitted.parameters["lumped_parameters"] == FITTED  # the feasible cycle's only
    assert fitted.parameters["lumped_parameters_source"] == (
        f"mean of 1 feasible cycles of session {session_id}")
    assert fitted.parameters["adaptation"] == "minimal"
    # and the session's baseline, for the worker to calibrate the patient's gait to it
    baseline = fitted.parameters["session_baseline"]
    session_analysis = db.scalar(sa.select(Analysis).where(
        Analysis.session_id == uuid.UUID(session_id), Analysis.kind == "session"))
    assert baseline["session_id"] == session_id
    assert baseline["k_afo_nm_per_deg"] == session_analysis.parameters["k_afo_nm_per_deg"]
    assert baseline["targets"]["swing_time_s"] == 0.55  # the feasible cycle's only
    assert baseline["targets"]["shank_pitch_toe_off_deg"] == (53.1 + 46.2) / 2

    r = client.post(url, json={"stiffnesses_nm_per_deg": [3.4], "adaptation": "none"},
                    headers=h)
    assert r.status_code == 202, r.text
    fixed = db.get(Analysis, uuid.UUID(r.json()["analysis_id"]))
    assert fixed is not None and fixed.parameters["adaptation"] == "none"
    assert fixed.parameters["session_baseline"] is None  # held fixed: no calibration
    assert_problem(client.post(url, json={"adaptation": "maximal"}, headers=h), 422,
                   "adaptation")


def test_a_chosen_session_without_fitted_parameters_is_refused_not_replaced_by_defaults(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Clinic V")
    url = f"/api/v1/patients/{clinic.patient_id}/whatif"
    h = clinic.clinician
    n_whatifs = lambda: len(db.scalars(  # noqa: E731
        sa.select(Analysis).where(Analysis.kind == "whatif")).all())
    up = client.post("/api/v1/device/sessions", content=imu_csv(phase=1.0),
                     headers={**clinic.device, "Content-Type": "text/csv"})
    assert up.status_code == 202, up.text
    queued_id = up.json()["session_id"]
    # queued (no worker here): not finished yet
    r = client.post(url, json={"session_id": queued_id}, headers=h)
    body = assert_problem(r, 409, "session_id")
    assert "queued" in body["detail"] and r.headers["Retry-After"]
    analysis = db.scalar(sa.select(Analysis).where(
        Analysis.session_id == uuid.UUID(queued_id)))
    assert analysis is not None
    analysis.status = "running"
    db.commit()
    assert_problem(client.post(url, json={"session_id": queued_id}, headers=h), 409, "session_id")
    analysis.status, analysis.error = "failed", "found 0 walking cycle(s)"
    db.commit()
    body = assert_problem(client.post(url, json={"session_id": queued_id}, headers=h), 422,
                          "session_id")
    assert "failed analysis" in body["detail"]
    # succeeded with no feasible cycle
    analysis.status = "succeeded"
    db.add(CycleResult(organisation_id=analysis.organisation_id, analysis_id=analysis.id,
                       index=0, result={"index": 0, "feasible": False}, trajectory={}))
    db.commit()
    body = assert_problem(client.post(url, json={"session_id": queued_id}, headers=h), 422,
                          "session_id")
    assert "no feasible cycles" in body["detail"]
    assert "population_defaults" in body["detail"]  # and says how to ask for the defaults
    db.expire_all()
    assert n_whatifs() == 0
    # the same session with the defaults asked for explicitly (the dashboard does so for a
    # session without feasible cycles): the model's defaults, and its AFO's stiffness swept
    r = client.post(url, json={"session_id": queued_id,
                               "lumped_parameters_basis": "population_defaults"}, headers=h)
    assert r.status_code == 202, r.text
    defaults = db.get(Analysis, uuid.UUID(r.json()["analysis_id"]))
    assert defaults is not None and defaults.parameters["lumped_parameters"] is None
    from app.analysis.session import subject_anthropometry
    from app.model.parameters import default_lumped_parameters

    # the scaled defaults it will run on, resolved and recorded when it was queued
    assert defaults.parameters["lumped_parameters_defaults"] == default_lumped_parameters(
        subject_anthropometry(defaults.parameters["subject"])).to_dict()
    assert defaults.parameters["session_id"] == queued_id
    assert defaults.parameters["lumped_parameters_source"] == (
        "model defaults scaled to the patient's mass and leg length (population defaults "
        "requested)")
    assert 1.2 in defaults.parameters["k_afo_values"]  # make_clinic's AFO
    assert client.get(f"/api/v1/whatif/{defaults.id}", headers=h).status_code == 409  # queued
    db.delete(defaults)
    db.commit()
    assert n_whatifs() == 0
    # a session with fitted parameters: accepted, and the choice is recorded
    session_id = _analysed_session(client, db, clinic)
    r = client.post(url, json={"session_id": session_id}, headers=h)
    assert r.status_code == 202, r.text
    whatif = db.get(Analysis, uuid.UUID(r.json()["analysis_id"]))
    assert whatif is not None and whatif.parameters["session_id"] == session_id
    assert whatif.parameters["lumped_parameters"] == FITTED
    # without a choice: the latest analysed session, still recorded as null
    r = client.post(url, json={}, headers=h)
    assert r.status_code == 202, r.text
    whatif = db.get(Analysis, uuid.UUID(r.json()["analysis_id"]))
    assert whatif is not None and whatif.parameters["session_id"] is None


def test_a_fit_of_another_body_or_afo_side_is_not_applied_to_the_patient_as_recorded_now(
    client: TestClient, db: Session
) -> None:
    """A review found a what-if after ``PATCH {stature_m: 1.60, afo_side: right}`` running the
    1.60 m right-AFO body on parameters fitted to the session analysed at 1.78 m with a left
    AFO. A session chosen explicitly is refused (422, saying what differs); without a choice
    such sessions are skipped and the source says so."""
    clinic = make_clinic(client, db, "Clinic P")
    url = f"/api/v1/patients/{clinic.patient_id}/whatif"
    h = clinic.clinician
    session_id = _analysed_session(client, db, clinic)
    before = client.get(f"/api/v1/patients/{clinic.patient_id}", headers=h).json()
    r = client.patch(f"/api/v1/patients/{clinic.patient_id}",
                     json={"stature_m": 1.60, "afo_side": "right"}, headers=h)
    assert r.status_code == 200, r.text
    n_whatifs = lambda: len(db.scalars(  # noqa: E731
        sa.select(Analysis).where(Analysis.kind == "whatif")).all())
    body = assert_problem(client.post(url, json={"session_id": session_id}, headers=h), 422,
                          "session_id")
    assert (f"session {session_id} was analysed for another body or AFO side than the "
            f"patient's record now gives (stature_m {before['stature_m']} then, 1.6 now; "
            f"afo_side {before['afo_side']} then, right now)") in body["detail"]
    assert "population_defaults" in body["detail"]
    assert n_whatifs() == 0
    r = client.post(url, json={"stiffnesses_nm_per_deg": [3.4]}, headers=h)
    assert r.status_code == 202, r.text
    implicit = db.get(Analysis, uuid.UUID(r.json()["analysis_id"]))
    assert implicit is not None and implicit.parameters["lumped_parameters"] is None
    assert implicit.parameters["lumped_parameters_source"] == (
        "model defaults scaled to the patient's mass and leg length (no analysed session with "
        "feasible cycles; 1 analysed session skipped: analysed for another body or AFO side "
        "than the patient's record now gives)")
    # and the 202 says so at once, not only the finished analysis
    assert r.json()["lumped_parameters_source"] == implicit.parameters["lumped_parameters_source"]
    assert implicit.parameters["subject"]["stature_m"] == 1.60
    # the record put back as it was: the session's fit applies again
    r = client.patch(f"/api/v1/patients/{clinic.patient_id}",
                     json={"stature_m": before["stature_m"], "afo_side": before["afo_side"]},
                     headers=h)
    assert r.status_code == 200, r.text
    r = client.post(url, json={"session_id": session_id, "stiffnesses_nm_per_deg": [3.4]},
                    headers=h)
    assert r.status_code == 202, r.text
    again = db.get(Analysis, uuid.UUID(r.json()["analysis_id"]))
    assert again is not None and again.parameters["lumped_parameters"] == FITTED
