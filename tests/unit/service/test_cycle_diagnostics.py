"""The trajectory route and the session results carry a cycle's clearance diagnostics as the
worker stored them in the cycle's result (``app.analysis.session.CYCLE_DIAGNOSTICS``); a cycle
stored before results kept them still answers, its ``diagnostics`` null."""

from __future__ import annotations

import uuid

import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db.models import Analysis, CycleResult, SessionSummary
from tests.service_helpers import imu_csv, make_clinic

DIAGNOSTICS = {"min_swing_toe_clearance_m": -0.0174, "heel_height_before_strike_m": [-0.009, None]}
TRAJECTORY = {"t_s": [0.0, 0.005], "phase": ["swing_left", "swing_left"]}


def _stored(db: Session, session_id: str, result: dict) -> None:
    """What the worker stores for a one-cycle session analysis that succeeded."""
    analysis = db.scalar(sa.select(Analysis).where(Analysis.session_id == uuid.UUID(session_id)))
    assert analysis is not None
    analysis.status, analysis.progress = "succeeded", 100.0
    db.add(CycleResult(organisation_id=analysis.organisation_id, analysis_id=analysis.id,
                       index=0, result=result,
                       trajectory={"trajectory": TRAJECTORY, "anthropometry": {}}))
    db.add(SessionSummary(organisation_id=analysis.organisation_id, analysis_id=analysis.id,
                          session_id=uuid.UUID(session_id),
                          summary={"gait": {}, "n_cycles": 1, "n_feasible": 1}))
    db.commit()


def test_the_trajectory_and_the_results_carry_the_cycles_diagnostics(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Diagnostics Clinic")
    ids = []
    for k in range(2):
        r = client.post("/api/v1/device/sessions", content=imu_csv(phase=0.3 + k),
                        headers={**clinic.device, "Content-Type": "text/csv"})
        assert r.status_code == 202, r.text
        ids.append(r.json()["session_id"])
    _stored(db, ids[0], {"index": 0, "feasible": True, "diagnostics": DIAGNOSTICS})
    _stored(db, ids[1], {"index": 0, "feasible": True})  # stored before results kept them

    new = client.get(f"/api/v1/sessions/{ids[0]}/cycles/0/trajectory", headers=clinic.clinician)
    assert new.status_code == 200, new.text
    assert new.json()["diagnostics"] == DIAGNOSTICS
    assert new.json()["trajectory"] == TRAJECTORY and new.json()["start_side"] == "left"
    results = client.get(f"/api/v1/sessions/{ids[0]}/results", headers=clinic.ehr).json()
    assert results["cycles"][0]["diagnostics"] == DIAGNOSTICS

    old = client.get(f"/api/v1/sessions/{ids[1]}/cycles/0/trajectory", headers=clinic.clinician)
    assert old.status_code == 200, old.text
    assert old.json()["diagnostics"] is None  # the viewer falls back to the drawn depth
    assert old.json()["trajectory"] == TRAJECTORY
    results = client.get(f"/api/v1/sessions/{ids[1]}/results", headers=clinic.ehr).json()
    assert "diagnostics" not in results["cycles"][0]
