"""Analysing a stored session again, for the patient's record as it is now
(``POST /api/v1/sessions/{id}/analyses``): after a corrected body, a changed AFO side, a newer
model or a failed analysis; refused while one runs and when nothing would change."""

from __future__ import annotations

import uuid
from datetime import UTC, datetime

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.analysis.session import NO_GAIT_CYCLE, failed_on_its_file
from app.db.models import Analysis, AuditEvent, SessionSummary
from app.provenance import model_version
from app.settings import Settings
from tests.service_helpers import imu_csv, make_clinic
from tests.unit.service.conftest import broker_messages
from tests.unit.service.test_api import assert_problem
from tests.unit.service.test_whatif_parameters import _analysed_session


def _session_analyses(db: Session, session_id: str) -> list[Analysis]:
    db.expire_all()
    return list(db.scalars(
        sa.select(Analysis).where(Analysis.session_id == uuid.UUID(session_id),
                                  Analysis.kind == "session")
        .order_by(Analysis.created_at)).all())


def test_a_session_analysed_for_a_corrected_body_is_analysed_again_for_the_record(
    client: TestClient, db: Session, settings: Settings
) -> None:
    clinic = make_clinic(client, db, "Clinic R")
    h = clinic.clinician
    session_id = _analysed_session(client, db, clinic)
    url = f"/api/v1/sessions/{session_id}/analyses"
    r = client.get(f"/api/v1/sessions/{session_id}", headers=h)
    assert r.status_code == 200 and r.json()["analysed_for_another_body"] is None
    assert r.json()["reanalysis_reason"] is None  # analysed for the record as it is
    before = client.get(f"/api/v1/patients/{clinic.patient_id}", headers=h).json()

    r = client.patch(f"/api/v1/patients/{clinic.patient_id}", json={"stature_m": 1.60},
                     headers=h)
    assert r.status_code == 200, r.text
    # the session page says its results are of the body as it was
    detail = client.get(f"/api/v1/sessions/{session_id}", headers=h).json()
    assert detail["analysed_for_another_body"] == f"stature_m {before['stature_m']} then, 1.6 now"
    assert detail["reanalysis_reason"] == f"stature_m {before['stature_m']} then, 1.6 now"

    n_messages = len(broker_messages(settings))
    r = client.post(url, headers=h)
    assert r.status_code == 202, r.text
    body = r.json()
    assert body["status"] == "queued" and body["session_id"] == session_id
    assert body["reason"] == f"stature_m {before['stature_m']} then, 1.6 now"
    assert r.headers["location"] == f"/api/v1/analyses/{body['analysis_id']}"
    first, new = _session_analyses(db, session_id)
    assert str(new.id) == body["analysis_id"]
    # for the record as it is now; the earlier analysis and its results are kept
    assert new.parameters["subject"]["stature_m"] == 1.60
    assert new.parameters["k_afo_nm_per_deg"] == first.parameters["k_afo_nm_per_deg"]
    assert new.parameters["afo_id"] == first.parameters["afo_id"] == clinic.afo_id
    assert first.status == "succeeded"
    assert new.model_version == model_version()
    # sent to the workers, and audited as the clinician's
    assert len(broker_messages(settings)) == n_messages + 1
    audited = db.scalar(sa.select(AuditEvent).where(
        AuditEvent.resource_type == "SessionReanalysis", AuditEvent.action == "create"))
    assert audited is not None and audited.resource_id == str(new.id)
    assert str(audited.patient_id) == clinic.patient_id
    # the session shows the new analysis as its latest
    detail = client.get(f"/api/v1/sessions/{session_id}", headers=h).json()
    assert detail["latest_analysis"]["id"] == body["analysis_id"]
    # ... and, until it has succeeded, still that its results are of the earlier body
    assert detail["analysed_for_another_body"] == f"stature_m {before['stature_m']} then, 1.6 now"

    # a second request while it is queued: one analysis at a time
    assert detail["reanalysis_reason"] is None  # one is queued: not offered again
    busy = assert_problem(client.post(url, headers=h), 409)
    assert "the session's analysis is queued" in busy["detail"]
    assert f"/api/v1/analyses/{new.id}" in busy["detail"]
    assert len(_session_analyses(db, session_id)) == 2


def test_nothing_to_change_is_refused_and_a_failed_or_older_model_analysis_is_run_again(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Clinic S")
    h = clinic.clinician
    session_id = _analysed_session(client, db, clinic)
    url = f"/api/v1/sessions/{session_id}/analyses"
    (latest,) = _session_analyses(db, session_id)
    latest.model_version = model_version()
    db.commit()
    same = assert_problem(client.post(url, headers=h), 409)
    assert f"analysis {latest.id} already analysed the session" in same["detail"]
    assert "deterministic" in same["detail"]

    latest.model_version = "ppclmp-0.0.1+older"
    db.commit()
    r = client.post(url, headers=h)
    assert r.status_code == 202, r.text
    assert r.json()["reason"] == f"model ppclmp-0.0.1+older then, {model_version()} now"

    # that one fails: it may be run again (the failure may have been the machine's)
    newest = _session_analyses(db, session_id)[-1]
    newest.status, newest.error = "failed", "worker lost"
    newest.finished_at = datetime.now(UTC)
    db.commit()
    r = client.post(url, headers=h)
    assert r.status_code == 202, r.text
    assert r.json()["reason"] == "its latest analysis failed"
    assert len(_session_analyses(db, session_id)) == 3

    # ... but not one that failed on the file: for the same record and model it fails again
    newest = _session_analyses(db, session_id)[-1]
    newest.status, newest.error = "failed", NO_GAIT_CYCLE
    newest.finished_at = datetime.now(UTC)
    db.commit()
    again = assert_problem(client.post(url, headers=h), 409)
    assert f"analysis {newest.id} failed on the session's file ({NO_GAIT_CYCLE})" in (
        again["detail"])
    detail = client.get(f"/api/v1/sessions/{session_id}", headers=h).json()
    assert detail["reanalysis_reason"] is None  # the dashboard offers no retry
    assert len(_session_analyses(db, session_id)) == 3


@pytest.mark.parametrize("error, on_the_file", [
    ("the session cannot be analysed: gap of 0.110 s", True),
    (NO_GAIT_CYCLE, True),
    ("cycle 3 cannot be analysed: field 'k_112' is negative", True),
    ("cycle 3 exceeded the time limit", False),
    ("worker lost", False),
    (None, False),
])
def test_which_failures_are_the_files(error: str | None, on_the_file: bool) -> None:
    assert failed_on_its_file(error) is on_the_file


def test_reads_keep_the_earlier_results_while_a_reanalysis_is_pending_or_failed(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Clinic W2")
    h = clinic.clinician
    session_id = _analysed_session(client, db, clinic)
    (done,) = _session_analyses(db, session_id)
    summary = {"gait": {"walking_speed_m_s": {"mean": 1.1, "sd": 0.1, "n": 1}}, "n_cycles": 2,
               "n_feasible": 1}
    row = db.scalar(sa.select(SessionSummary).where(SessionSummary.analysis_id == done.id))
    assert row is not None
    row.summary = summary
    db.commit()
    r = client.patch(f"/api/v1/patients/{clinic.patient_id}", json={"mass_kg": 71.0},
                     headers=h)
    assert r.status_code == 200, r.text
    r = client.post(f"/api/v1/sessions/{session_id}/analyses", headers=h)
    assert r.status_code == 202, r.text
    pending = r.json()["analysis_id"]

    def reads() -> tuple[dict, dict, dict]:
        listed = client.get("/api/v1/patients", headers=h).json()["items"]
        latest = next(p for p in listed if p["id"] == clinic.patient_id)["latest_session"]
        detail = client.get(f"/api/v1/sessions/{session_id}", headers=h).json()
        (item,) = client.get(f"/api/v1/patients/{clinic.patient_id}/sessions",
                             headers=h).json()["items"]
        return latest, detail, item

    for status in ("queued", "failed"):
        row = db.get(Analysis, uuid.UUID(pending))
        assert row is not None
        row.status = status
        db.commit()
        latest, detail, item = reads()
        # the state is the latest analysis's; the figures are still the earlier analysis's
        assert (latest["analysis_id"], latest["analysis_status"]) == (pending, status)
        assert latest["walking_speed_m_s"] == 1.1
        assert detail["latest_analysis"]["id"] == pending
        assert detail["summary"] == summary
        assert item["latest_analysis"]["id"] == pending
        assert item["latest_analysis"]["status"] == status
        # its figures are still the earlier body's, and the list says so
        assert item["analysed_for_another_body"] == detail["analysed_for_another_body"]
        assert item["analysed_for_another_body"].startswith("mass_kg ")
    assert client.get(f"/api/v1/sessions/{session_id}/results", headers=h).status_code == 200
    assert str(done.id) != pending


def test_a_session_recorded_on_the_other_side_than_the_afo_now_is_refused(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Clinic T")
    h = clinic.clinician
    side = client.get(f"/api/v1/patients/{clinic.patient_id}", headers=h).json()["afo_side"]
    raw = f"# side: {side}\n".encode() + imu_csv()
    up = client.post("/api/v1/device/sessions", content=raw,
                     headers={**clinic.device, "Content-Type": "text/csv"})
    assert up.status_code == 202, up.text
    session_id = up.json()["session_id"]
    (analysis,) = _session_analyses(db, session_id)
    analysis.status, analysis.finished_at = "failed", datetime.now(UTC)
    db.commit()
    other = "right" if side == "left" else "left"
    r = client.patch(f"/api/v1/patients/{clinic.patient_id}", json={"afo_side": other},
                     headers=h)
    assert r.status_code == 200, r.text
    body = assert_problem(client.post(f"/api/v1/sessions/{session_id}/analyses", headers=h),
                          422, "afo_side")
    assert (f"the session was recorded on the {side} side (its metadata 'side'), but the "
            f"patient's AFO is now on the {other} side") in body["detail"]
    assert len(_session_analyses(db, session_id)) == 1  # nothing written


def test_only_the_organisations_clinicians_may_reanalyse(client: TestClient, db: Session) -> None:
    clinic = make_clinic(client, db, "Clinic U")
    other = make_clinic(client, db, "Clinic V")
    session_id = _analysed_session(client, db, clinic)
    url = f"/api/v1/sessions/{session_id}/analyses"
    assert_problem(client.post(url, headers=clinic.device), 403)
    assert_problem(client.post(url, headers=clinic.ehr), 403)
    assert_problem(client.post(url), 401)
    assert_problem(client.post(url, headers=other.clinician), 404)  # another organisation's
    assert_problem(client.post(f"/api/v1/sessions/{uuid.uuid4()}/analyses",
                               headers=clinic.clinician), 404)
    assert len(_session_analyses(db, session_id)) == 1
