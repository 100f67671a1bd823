"""What-if sweeps fan out per stiffness on the real worker; /simulate is a job the worker runs."""

from __future__ import annotations

import uuid

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db.models import WhatifPrediction
from tests.integration.conftest import WorkerProcess
from tests.integration.test_pipeline import normal, wait_for
from tests.service_helpers import make_clinic


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_whatif_sweep_fans_out_and_recommends(
    it_client: TestClient, worker: WorkerProcess, it_db: Session
) -> None:
    from app.analysis.session import subject_anthropometry
    from app.analysis.whatif import alternative_gaits, by_objective, recommend, trade_off
    from app.model.parameters import default_lumped_parameters

    clinic = make_clinic(it_client, it_db, f"Whatif {uuid.uuid4().hex[:6]}")
    r = it_client.post(
        f"/api/v1/patients/{clinic.patient_id}/whatif",
        json={"stiffnesses_nm_per_deg": [2.0, 0.5], "objective": "walking_speed"},
        headers=clinic.clinician,
    )
    assert r.status_code == 202, r.text
    analysis_id = r.json()["analysis_id"]
    doc, progress = wait_for(it_client, clinic.clinician, analysis_id, worker)
    assert doc["status"] == "succeeded", doc
    assert doc["n_tasks"] == 2 and progress == sorted(progress)
    assert doc["parameters"]["lumped_parameters_source"].startswith("model defaults")
    assert doc["parameters"]["adaptation"] == "none"  # the defaults are held fixed

    body = it_client.get(f"/api/v1/whatif/{analysis_id}", headers=clinic.ehr).json()
    results = body["results"]
    assert body["adaptation"] == "none" and body["lumped_parameters_source"].startswith("model")
    assert [p["k_afo"] for p in results] == [0.5, 2.0]
    # no session: the defaults scaled to this patient's body (dynamic similarity)
    body_defaults = default_lumped_parameters(subject_anthropometry(doc["parameters"]["subject"]))
    for point in results:
        assert point["lumped_parameters"] == pytest.approx(body_defaults.to_dict())
        assert point["status"] in ("complete", "incomplete")
        assert point["afo_side"] == "left" and isinstance(point["periodic"], bool)
    # the aggregate cross-checks the points for other periodic gaits as run_whatif does
    alternatives = alternative_gaits(subject_anthropometry(doc["parameters"]["subject"]),
                                     body_defaults, results, afo_side="left")
    assert normal(body["alternative_gaits"]) == normal(alternatives)
    assert body["cross_check"]["checked"] is True
    assert normal(body["recommendation"]) == normal(
        recommend(results, "walking_speed", alternatives=alternatives))
    assert normal(body["trade_off"]) == normal(trade_off(results, alternatives))
    assert normal(body["by_objective"]) == normal(by_objective(results, None, alternatives))
    rows = it_db.scalars(
        sa.select(WhatifPrediction.index).where(
            WhatifPrediction.analysis_id == uuid.UUID(analysis_id)
        )
    ).all()
    assert sorted(rows) == [0, 1]


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_simulate_is_a_job_run_by_the_worker(
    it_client: TestClient, worker: WorkerProcess, it_db: Session
) -> None:
    from app.api.service import run_simulation
    from app.model.anthropometry import anthropometry_from_stature
    from app.model.parameters import default_lumped_parameters

    clinic = make_clinic(it_client, it_db, f"Simulate {uuid.uuid4().hex[:6]}")
    body = {
        "stature_m": 1.7,
        "mass_kg": 70.0,
        "sex": "male",
        "k_afo_nm_per_deg": 1.0,
        "afo_side": "left",
    }
    r = it_client.post("/api/v1/simulate", json=body, headers=clinic.clinician)
    assert r.status_code == 202, r.text
    job = r.json()
    assert r.headers["location"] == f"/api/v1/simulations/{job['id']}"
    doc, progress = wait_for(it_client, clinic.clinician, job["id"], worker)
    assert doc["status"] == "succeeded", doc
    assert progress == sorted(progress)
    result = it_client.get(job_url := r.headers["location"], headers=clinic.clinician).json()
    assert result["status"] == "succeeded" and result["progress"] == 100, job_url
    sim = result["result"]
    assert sim["status"] in ("complete", "incomplete")
    assert sim["k_afo_nm_per_deg"] == 1.0 and sim["afo_side"] == "left"
    assert sim["anthropometry"]["stature_m"] == 1.7
    assert sim["lumped_parameters"] == pytest.approx(
        default_lumped_parameters(anthropometry_from_stature(1.7, 70.0, "male")).to_dict())
    assert len(sim["trajectory"]["hip_xy_m"]) == len(sim["trajectory"]["t_s"]) > 10
    # the same document as the model run here on the same request (the search is deterministic)
    assert normal(sim) == normal(run_simulation(job["parameters"]))

    bad = it_client.post(
        "/api/v1/simulate",
        json={**body, "params": {"k_999": 1.0}},
        headers=clinic.clinician,
    )
    assert bad.status_code == 422 and bad.headers["content-type"] == "application/problem+json"
    assert "k_999" in bad.json()["detail"]
