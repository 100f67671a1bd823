"""The what-if aggregate (``afogait.aggregate_whatif``): the recommendation, the trade-off and
the cross-check for other periodic gaits over the stored points, and a cross-check that fails
or runs out of time does not fail the analysis."""

from __future__ import annotations

import uuid
from collections.abc import Callable

import pytest
from celery.exceptions import SoftTimeLimitExceeded
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db.models import Analysis, WhatifPrediction
from app.settings import Settings
from tests.service_helpers import make_clinic


def _point(k: float, si: float) -> dict:
    return {"k_afo": k, "status": "complete", "periodic": True, "global_error": 0.5,
            "adaptation": {"mode": "none"},
            "search": {"reduced_state": {"front_hip_deg": 6.9}},
            "gait": {"si_step_length_pct": si, "si_swing_time_pct": si / 2,
                     "walking_speed_m_s": 1.0}}


OTHER_GAIT = {"k_afo": 3.0, "seeded_from_k_afo": 0.0, "point_periodic": True,
              "global_error": 0.4, "gait": {"si_step_length_pct": 19.6,
                                            "si_swing_time_pct": 47.5,
                                            "walking_speed_m_s": 0.72}}
"""What the stubbed cross-check finds: another periodic gait at 3 Nm/deg."""


def finding_other_gait(then: Callable[[list[dict]], None] = lambda results: None) -> Callable:
    """A stand-in for ``alternative_gaits``: reports half its progress, calls ``then`` with
    the points it was given, and finds :data:`OTHER_GAIT`."""
    def found(anthropometry: object, params: object, results: list[dict], **kw: object) -> list:
        kw["progress"](0.5, "1/2 cross-checks")  # type: ignore[operator]
        then(results)
        return [OTHER_GAIT]
    return found


@pytest.fixture
def stored_sweep(client: TestClient, db: Session, settings: Settings,
                 monkeypatch: pytest.MonkeyPatch) -> tuple[uuid.UUID, TestClient, object]:
    """A what-if analysis of the model defaults with both its points stored, running."""
    import worker.tasks

    monkeypatch.setattr(worker.tasks, "get_settings", lambda: settings)
    clinic = make_clinic(client, db, "Aggregate Clinic")
    r = client.post(f"/api/v1/patients/{clinic.patient_id}/whatif",
                    json={"stiffnesses_nm_per_deg": [0.0, 3.0]}, headers=clinic.clinician)
    assert r.status_code == 202, r.text
    aid = uuid.UUID(r.json()["analysis_id"])
    analysis = db.get(Analysis, aid)
    assert analysis is not None and analysis.parameters["adaptation"] == "none"
    analysis.status, analysis.n_tasks = "running", 2
    for i, (k, si) in enumerate(((0.0, 8.0), (3.0, 2.0))):
        db.add(WhatifPrediction(organisation_id=analysis.organisation_id, analysis_id=aid,
                                index=i, k_afo_nm_per_deg=k, result=_point(k, si)))
    db.commit()
    return aid, client, clinic


@pytest.mark.parametrize(("error", "reason"), [
    (RuntimeError("boom"), "not checked: the cross-check failed"),
    (SoftTimeLimitExceeded(), "not checked: the cross-check exceeded the time limit"),
])
def test_a_failed_cross_check_stores_the_points_and_says_it_did_not_check(
    stored_sweep, db: Session, monkeypatch: pytest.MonkeyPatch, error: BaseException,
    reason: str,
) -> None:
    import worker.tasks

    aid, client, clinic = stored_sweep

    def fail(*args: object, **kwargs: object) -> list:
        raise error

    monkeypatch.setattr("app.analysis.whatif.alternative_gaits", fail)
    worker.tasks.aggregate_whatif.run(str(aid))
    db.expire_all()
    analysis = db.get(Analysis, aid)
    assert analysis is not None and analysis.status == "succeeded", analysis.error
    body = client.get(f"/api/v1/whatif/{aid}", headers=clinic.ehr).json()
    assert body["cross_check"] == {"checked": False, "reason": reason}
    assert body["alternative_gaits"] == []
    assert body["recommendation"]["k_afo"] == 3.0  # the lower step-length SI, as without it
    assert body["by_objective"]["si_step_length"]["k_afo"] == 3.0


def test_the_aggregate_stores_what_the_cross_check_found(
    stored_sweep, db: Session, monkeypatch: pytest.MonkeyPatch
) -> None:
    import worker.tasks

    aid, client, clinic = stored_sweep
    seen: list[list[dict]] = []
    recorded: list[tuple[float, str]] = []

    def look(results: list[dict]) -> None:
        seen.append(results)
        db.expire_all()
        row = db.get(Analysis, aid)
        assert row is not None
        recorded.append((row.progress, row.stage))

    monkeypatch.setattr("app.analysis.whatif.alternative_gaits", finding_other_gait(look))
    worker.tasks.aggregate_whatif.run(str(aid))
    assert [r["k_afo"] for r in seen[0]] == [0.0, 3.0]  # the stored points, in order
    assert recorded == [(97.0, "checking for other periodic gaits (1/2 cross-checks)")]
    body = client.get(f"/api/v1/whatif/{aid}", headers=clinic.ehr).json()
    assert body["cross_check"]["checked"] is True
    assert body["alternative_gaits"] == [OTHER_GAIT]
    assert body["trade_off"]["alternative_gaits"] == [0, 1]
    assert "another periodic gait at the recommended stiffness: 3 Nm/deg" in (
        body["recommendation"]["reason"])
    db.expire_all()
    analysis = db.get(Analysis, aid)
    assert analysis is not None and analysis.progress == 100.0 and analysis.stage == "done"


def test_a_progress_line_that_cannot_be_written_does_not_discard_the_cross_check(
    stored_sweep, db: Session, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sqlalchemy as sa

    import worker.tasks

    aid, client, clinic = stored_sweep

    def locked(*args: object, **kwargs: object) -> None:
        raise sa.exc.OperationalError("UPDATE analyses", {}, Exception("database is locked"))

    monkeypatch.setattr("app.analysis.whatif.alternative_gaits", finding_other_gait())
    monkeypatch.setattr(worker.tasks, "_set_progress", locked)
    worker.tasks.aggregate_whatif.run(str(aid))
    body = client.get(f"/api/v1/whatif/{aid}", headers=clinic.ehr).json()
    assert body["cross_check"]["checked"] is True
    assert body["alternative_gaits"] == [OTHER_GAIT]


FAILED_CALIBRATION = {"k_afo": 3.4, "periodic": False, "global_error": 180.63,
                      "max_abs_change_pct": 0.0,
                      "lumped_parameters": {"k_112": 10.0, "k_122": 20.0, "r_132": 1.5,
                                            "k_113": 24.0, "k_123": 4.0, "k_212": 10.0,
                                            "k_222": 20.0, "r_232": 1.5, "k_213": 24.0,
                                            "k_223": 4.0},
                      "reduced_state": {"front_hip_deg": 9.0, "back_hip_deg": -15.0,
                                        "back_knee_deg": 30.0, "front_hip_rate_deg_s": -120.0,
                                        "back_hip_rate_deg_s": 120.0,
                                        "back_knee_rate_deg_s": 150.0}}


def test_the_worker_does_not_start_the_points_from_a_failed_calibration(
    stored_sweep, db: Session, monkeypatch: pytest.MonkeyPatch
) -> None:
    """As ``run_whatif`` (tests/unit/model/test_whatif.py): a calibration that found no
    periodic gait is stored and shown, but each point starts from the analysis's own lumped
    parameters with no warm state, and the aggregate records that it was not used."""
    import worker.tasks
    from app.model.search import REDUCED_NAMES

    aid, client, clinic = stored_sweep
    assert set(FAILED_CALIBRATION["reduced_state"]) == set(REDUCED_NAMES)
    analysis = db.get(Analysis, aid)
    assert analysis is not None
    analysis.parameters = {**analysis.parameters, "calibration": FAILED_CALIBRATION,
                           "adaptation": "minimal"}
    db.query(WhatifPrediction).filter(WhatifPrediction.analysis_id == aid,
                                      WhatifPrediction.index == 1).delete()
    db.commit()
    started: list[tuple[object, object, str]] = []

    def predict(anthropometry, params, k, *, afo_side, adaptation, seed_state):
        started.append((params, seed_state, adaptation))
        return {**_point(k, 2.0), "provenance": {}}

    monkeypatch.setattr("app.analysis.whatif.whatif_point", predict)
    worker.tasks.whatif_point.run(str(aid), 1, 3.0)
    (params, seed, adaptation) = started[0]
    assert seed is None and adaptation == "minimal"
    assert params.k_112 != FAILED_CALIBRATION["lumped_parameters"]["k_112"]  # the fitted set
    worker.tasks.aggregate_whatif.run(str(aid))
    body = client.get(f"/api/v1/whatif/{aid}", headers=clinic.ehr).json()
    assert body["calibration"] == FAILED_CALIBRATION and body["calibration_used"] is False
    assert ("the calibration to the session at 3.4 Nm/deg found no periodic gait (the smallest "
            "global error found was 180.63), so it was not used") in (
        body["recommendation"]["reason"])
    # an analysis stored before the flag: its points started from any calibration it had
    db.expire_all()
    analysis = db.get(Analysis, aid)
    assert analysis is not None
    analysis.result = {k: v for k, v in analysis.result.items() if k != "calibration_used"}
    db.commit()
    assert client.get(f"/api/v1/whatif/{aid}",
                      headers=clinic.ehr).json()["calibration_used"] is True


def test_progress_is_stored_to_a_tenth_of_a_percent(stored_sweep, db: Session) -> None:
    """A review read ``progress: 16.538461538461537`` off the API; it is a percentage."""
    import worker.tasks

    aid, client, clinic = stored_sweep
    worker.tasks._set_progress(db, aid, 100.0 * 43 / 260, "43/260 cycles")
    db.commit()
    body = client.get(f"/api/v1/analyses/{aid}", headers=clinic.ehr).json()
    assert body["progress"] == 16.5 and body["stage"] == "43/260 cycles"
