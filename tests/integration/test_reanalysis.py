"""On PostgreSQL, Redis and a real Celery worker: a session analysed for a body that was then
corrected is analysed again for the corrected record, and every read moves to the new
analysis (results, session detail, trends, FHIR, the what-if's fit) while the old one stays."""

from __future__ import annotations

import uuid

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from fhir.resources.R4B.bundle import Bundle
from sqlalchemy.orm import Session

from app.api.service import fitted_parameters
from app.cli import main
from app.db.models import Analysis, Patient, SessionSummary
from app.security.principal import Principal
from tests.integration.conftest import WorkerProcess
from tests.integration.test_pipeline import differences, normal, wait_for
from tests.service_helpers import PATIENT, make_clinic

RECORDED = {"stature_m": 1.72, "mass_kg": 68.0, "sex": "female"}
CORRECTED_MASS_KG = 74.0
K_AFO = 1.2
NAME = "walk.csv"


@pytest.fixture(scope="module")
def walk(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """Four cycles of ``afogait synth`` for the recorded body: cycles the inverse mode fits."""
    out = tmp_path_factory.mktemp("synth")
    code = main(["synth", "--stature", str(RECORDED["stature_m"]), "--mass",
                 str(RECORDED["mass_kg"]), "--sex", str(RECORDED["sex"]), "--k-afo", str(K_AFO),
                 "--afo-side", "left", "--cycles", "4", "--seed", "3", "-o", str(out / NAME),
                 "--truth", str(out / "truth.json"), "--quiet"])
    assert code == 0
    return (out / NAME).read_bytes()


def test_a_session_is_analysed_again_for_the_corrected_record_and_reads_follow(
    it_client: TestClient, worker: WorkerProcess, it_db: Session, walk: bytes
) -> None:
    from app.analysis.session import analyze_session

    clinic = make_clinic(it_client, it_db, f"Reanalysis {uuid.uuid4().hex[:6]}",
                         stiffness=K_AFO, patient={**PATIENT, **RECORDED, "afo_side": "left"})
    h = clinic.clinician
    raw = walk
    up = it_client.post("/api/v1/device/sessions", content=raw, headers={
        **clinic.device, "Content-Type": "text/csv",
        "Content-Disposition": f'attachment; filename="{NAME}"'})
    assert up.status_code == 202, up.text
    session_id, first_id = up.json()["session_id"], up.json()["analysis_id"]
    first, _ = wait_for(it_client, h, first_id, worker)
    assert first["status"] == "succeeded", first
    before = it_client.get(f"/api/v1/sessions/{session_id}/results", headers=h).json()
    assert before["summary"]["n_feasible"] > 0, before["summary"]

    # the mass was entered wrong: corrected, the session's results are of the old body
    r = it_client.patch(f"/api/v1/patients/{clinic.patient_id}",
                        json={"mass_kg": CORRECTED_MASS_KG}, headers=h)
    assert r.status_code == 200, r.text
    detail = it_client.get(f"/api/v1/sessions/{session_id}", headers=h).json()
    assert detail["analysed_for_another_body"] == f"mass_kg 68.0 then, {CORRECTED_MASS_KG} now"
    r = it_client.post(f"/api/v1/patients/{clinic.patient_id}/whatif",
                       json={"session_id": session_id}, headers=h)
    assert r.status_code == 422, r.text  # its fit is not this body's

    r = it_client.post(f"/api/v1/sessions/{session_id}/analyses", headers=h)
    assert r.status_code == 202, r.text
    assert r.json()["reason"] == f"mass_kg 68.0 then, {CORRECTED_MASS_KG} now"
    second_id = r.json()["analysis_id"]
    second, _ = wait_for(it_client, h, second_id, worker)
    assert second["status"] == "succeeded", second

    # the results are the CLI's for the corrected body, read from the new analysis
    expected = analyze_session(raw, source_name=NAME, content_type="text/csv",
                               subject={**RECORDED, "mass_kg": CORRECTED_MASS_KG},
                               k_afo_nm_per_deg=K_AFO, afo_side="left", workers=1)
    after = it_client.get(f"/api/v1/sessions/{session_id}/results", headers=clinic.ehr).json()
    assert differences(normal(after), normal(expected)) == []
    assert normal(after["cycles"]) != normal(before["cycles"])  # the body changed the fit
    detail = it_client.get(f"/api/v1/sessions/{session_id}", headers=h).json()
    assert detail["latest_analysis"]["id"] == second_id
    assert detail["analysed_for_another_body"] is None
    assert normal(detail["summary"]) == normal(expected["summary"])
    second_summary_id = it_db.scalar(sa.select(SessionSummary.id).where(
        SessionSummary.analysis_id == uuid.UUID(second_id)))
    # both analyses are stored; a second request now has nothing to change
    stored = it_db.scalars(sa.select(Analysis.id).where(
        Analysis.session_id == uuid.UUID(session_id))).all()
    assert {str(a) for a in stored} == {first_id, second_id}
    again = it_client.post(f"/api/v1/sessions/{session_id}/analyses", headers=h)
    assert again.status_code == 409, again.text

    # trends and FHIR show the session once, with the new means
    trends = it_client.get(f"/api/v1/patients/{clinic.patient_id}/trends", headers=h).json()
    assert [(t["session_id"], t["analysis_id"]) for t in trends["sessions"]] == [
        (session_id, second_id)]
    gait = expected["summary"]["gait"]
    assert trends["sessions"][0]["walking_speed_m_s"] == gait["walking_speed_m_s"]["mean"]
    bundle = Bundle.model_validate(it_client.get(
        "/fhir/r4/Observation", params={"patient": clinic.patient_id}, headers=clinic.ehr).json())
    speeds = [e.resource for e in bundle.entry or [] if e.search.mode == "match"
              and e.resource.code.coding[0].code == "walking-speed"]
    assert [float(o.valueQuantity.value) for o in speeds] == [  # FHIR's rounding
        pytest.approx(gait["walking_speed_m_s"]["mean"], abs=5e-4)]
    assert speeds[0].id.startswith(str(second_summary_id))  # the new analysis's summary
    # and a what-if takes the session's new fit
    patient = it_db.get(Patient, uuid.UUID(clinic.patient_id))
    assert patient is not None
    reader = Principal(kind="system", id=patient.id, organisation_id=patient.organisation_id)
    params, source, _ = fitted_parameters(db=it_db, principal=reader, patient=patient,
                                          session_id=uuid.UUID(session_id))
    assert params is not None and source.endswith(f"of session {session_id}")
