"""POST /api/v1/simulate: a job (202, polled at /api/v1/simulations/{id}) run by the worker,
bounded input, rate-limited, a cap on jobs in flight; with an initial state, one synchronous
forward pass (200). No worker consumes here: the worker task is called in-process."""

from __future__ import annotations

import json
import uuid
from pathlib import Path

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.api.service import SIMULATIONS_IN_FLIGHT_PER_ORGANISATION
from app.db.models import Analysis
from app.main import create_app
from app.settings import Settings
from tests.service_helpers import imu_csv, make_clinic
from tests.unit.service.conftest import broker_messages
from worker.queues import queue_name

DATA = Path(__file__).resolve().parents[2] / "data"
BODY = {"stature_m": 1.78, "mass_kg": 68.4, "sex": "male", "k_afo_nm_per_deg": 0.0}


def _jobs(db: Session) -> list[Analysis]:
    db.expire_all()
    return list(db.scalars(sa.select(Analysis).where(Analysis.kind == "simulate")).all())


def test_simulate_queues_a_job_polled_by_get(
    client: TestClient, db: Session, settings: Settings
) -> None:
    clinic = make_clinic(client, db, "Sim Clinic")
    other = make_clinic(client, db, "Other Sim Clinic")
    before = len(broker_messages(settings))
    r = client.post("/api/v1/simulate", json=BODY, headers=clinic.clinician)
    assert r.status_code == 202, r.text
    job = r.json()
    assert job["status"] == "queued" and job["progress"] == 0 and job["result"] is None
    assert r.headers["location"] == f"/api/v1/simulations/{job['id']}"
    assert job["parameters"]["stature_m"] == 1.78 and job["parameters"]["initial_state"] is None
    # one message, on the simulate queue
    messages = broker_messages(settings)[before:]
    assert len(messages) == 1
    envelope = json.loads(messages[0].read_text())
    assert envelope["headers"]["task"] == "afogait.simulate"
    assert envelope["properties"]["delivery_info"]["routing_key"] == queue_name(
        settings.queue, "simulate"
    )

    got = client.get(f"/api/v1/simulations/{job['id']}", headers=clinic.clinician)
    assert got.status_code == 200 and got.json()["status"] == "queued"
    # the same job through the generic analysis resource
    assert (
        client.get(f"/api/v1/analyses/{job['id']}", headers=clinic.clinician).json()["kind"]
        == "simulate"
    )
    # another organisation's clinician does not see it; EHR clients and devices do not simulate
    assert (
        client.get(f"/api/v1/simulations/{job['id']}", headers=other.clinician).status_code == 404
    )
    assert client.get(f"/api/v1/simulations/{job['id']}", headers=clinic.ehr).status_code == 403
    assert client.post("/api/v1/simulate", json=BODY, headers=clinic.device).status_code == 403
    assert (
        client.get(f"/api/v1/simulations/{uuid.uuid4()}", headers=clinic.clinician).status_code
        == 404
    )


def test_worker_task_runs_the_job_and_stores_the_simulate_document(
    client: TestClient, db: Session, settings: Settings, monkeypatch: pytest.MonkeyPatch
) -> None:
    import worker.tasks

    clinic = make_clinic(client, db, "Sim Worker Clinic")
    job = client.post("/api/v1/simulate", json=BODY, headers=clinic.clinician).json()
    monkeypatch.setattr(worker.tasks, "get_settings", lambda: settings)
    calls = []

    def fake_run(parameters: dict) -> dict:
        calls.append(parameters)
        return {"status": "complete", "global_error": 0.5, "trajectory": {"t_s": [0.0, 0.1]}}

    monkeypatch.setattr("app.api.service.run_simulation", fake_run)
    worker.tasks.simulate.run(job["id"])
    assert calls == [job["parameters"]]
    doc = client.get(f"/api/v1/simulations/{job['id']}", headers=clinic.clinician).json()
    assert doc["status"] == "succeeded" and doc["progress"] == 100
    assert doc["result"]["global_error"] == 0.5
    assert "simulate_s" in doc["timings"]
    # a redelivered message leaves the finished job alone
    worker.tasks.simulate.run(job["id"])
    assert len(calls) == 1


def test_the_jobs_document_carries_the_searchs_periodic_verdict(
    client: TestClient, db: Session, settings: Settings, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The worker runs the real search and forward pass (the search's answer made the pilot's
    documented fallback state, E 36, to keep it quick): the stored document says periodic
    false, as the dashboard's demo reads it."""
    import numpy as np

    import app.model.search as search
    import worker.tasks
    from app.model.cycle import DEFAULT_REDUCED_STATE, default_initial_state

    def best_is_the_fallback(anthropometry, *_: object, **kw: object) -> search.SearchResult:
        state = default_initial_state(anthropometry, str(kw["start_side"]))
        return search.SearchResult(reduced=np.array(list(DEFAULT_REDUCED_STATE.values())),
                                   global_error=36.0, method="fast", evaluations=1,
                                   initial_state=state, periodic=False)

    monkeypatch.setattr(worker.tasks, "get_settings", lambda: settings)
    monkeypatch.setattr(search, "find_periodic_state", best_is_the_fallback)
    clinic = make_clinic(client, db, "Sim Verdict Clinic")
    job = client.post("/api/v1/simulate", json=BODY, headers=clinic.clinician).json()
    worker.tasks.simulate.run(job["id"])
    doc = client.get(f"/api/v1/simulations/{job['id']}", headers=clinic.clinician).json()
    assert doc["status"] == "succeeded", doc
    assert doc["result"]["status"] == "complete" and doc["result"]["global_error"] > 3
    assert doc["result"]["periodic"] is False


def test_bad_or_oversized_input_is_refused_before_anything_is_queued(
    client: TestClient, db: Session, settings: Settings
) -> None:
    clinic = make_clinic(client, db, "Sim Bad Clinic")
    before = len(broker_messages(settings))
    cases = [
        ({**BODY, "params": {"k_999": 1.0}}, "k_999"),
        ({**BODY, "params": {f"k_{i}": 1.0 for i in range(11)}}, "params"),
        ({**BODY, "stature_m": 9.0}, "stature_m"),
        ({**BODY, "output_dt_s": 0.00001}, "output_dt_s"),
        ({**BODY, "initial_state": {"theta_deg": [0] * 5, "thetadot_deg_s": [0] * 6}}, "theta_deg"),
        (
            {
                **BODY,
                "initial_state": {"theta_deg": [0, 0, 0, 0, 0, 400], "thetadot_deg_s": [0] * 6},
            },
            "theta_deg",
        ),
    ]
    for body, field in cases:
        r = client.post("/api/v1/simulate", json=body, headers=clinic.clinician)
        assert r.status_code == 422, (body, r.text)
        assert r.headers["content-type"] == "application/problem+json"
        assert field in r.text
    assert _jobs(db) == [] and len(broker_messages(settings)) == before


def test_jobs_in_flight_are_capped_per_organisation(client: TestClient, db: Session) -> None:
    clinic = make_clinic(client, db, "Sim Cap Clinic")
    other = make_clinic(client, db, "Sim Cap Other")
    for _ in range(SIMULATIONS_IN_FLIGHT_PER_ORGANISATION):
        assert (
            client.post("/api/v1/simulate", json=BODY, headers=clinic.clinician).status_code == 202
        )
    r = client.post("/api/v1/simulate", json=BODY, headers=clinic.admin)
    assert r.status_code == 429 and "Retry-After" in r.headers
    assert "queued or running" in r.json()["detail"]
    # another organisation is not affected
    assert client.post("/api/v1/simulate", json=BODY, headers=other.clinician).status_code == 202
    # a finished job frees its place
    job = _jobs(db)[0]
    job.status = "succeeded"
    db.commit()
    assert client.post("/api/v1/simulate", json=BODY, headers=clinic.admin).status_code == 202


def test_simulate_is_rate_limited_per_user(tmp_path: Path) -> None:
    from app.db.engine import sessionmaker_for
    from app.db.migrate import upgrade

    settings = Settings(
        data_dir=tmp_path / "var",
        environment="test",
        reaper_interval_s=0,
        simulate_rate_limit="3/hour",
    )
    settings.ensure_dirs()
    upgrade(settings.effective_database_url)
    with (
        TestClient(create_app(settings, frontend_dir=None)) as client,
        sessionmaker_for(settings.effective_database_url)() as db,
    ):
        clinic = make_clinic(client, db, "Sim Rate Clinic")
        bad = {**BODY, "params": {"k_999": 1.0}}  # counted too: validation comes after the limit
        codes = [
            client.post("/api/v1/simulate", json=bad, headers=clinic.clinician).status_code
            for _ in range(4)
        ]
        assert codes == [422, 422, 422, 429]
        # per user: the admin of the same clinic still may
        assert client.post("/api/v1/simulate", json=BODY, headers=clinic.admin).status_code == 202


def test_explicit_initial_state_is_one_synchronous_forward_pass(
    client: TestClient, db: Session, settings: Settings
) -> None:
    clinic = make_clinic(client, db, "Sim Fast Clinic")
    state = json.loads((DATA / "pilot_afo_left_initial_state.json").read_text())
    body = {**BODY, "k_afo_nm_per_deg": 3.4, "afo_side": "left", "start_side": "left",
            "initial_state": state}  # fmt: skip
    r = client.post("/api/v1/simulate", json=body, headers=clinic.clinician)
    assert r.status_code == 200, r.text
    doc = r.json()
    assert doc["status"] in ("complete", "incomplete")
    from app.model.anthropometry import anthropometry_from_stature
    from app.model.cycle import simulate

    direct = simulate(
        anthropometry_from_stature(1.78, 68.4, "male"),
        k_afo_nm_per_deg=3.4,
        afo_side="left",
        start_side="left",
        initial_state=state,
    ).to_dict()
    assert doc["initial_state"] == direct["initial_state"]
    assert doc["global_error"] == pytest.approx(direct["global_error"])
    assert doc["events_s"] == pytest.approx(direct["events_s"])
    assert doc["start_side"] == "left" and doc["afo_side"] == "left"
    assert doc["periodic"] is None  # no search ran: no verdict (global_error says how close)
    assert len(doc["trajectory"]["t_s"]) > 10
    assert _jobs(db) == []  # nothing queued


def test_ehr_clients_get_the_same_404_for_a_simulation_job_as_for_any_unseen_id(
    client: TestClient, db: Session
) -> None:
    from app.db.models import AuditEvent

    clinic = make_clinic(client, db, "Sim EHR Clinic")
    job = client.post("/api/v1/simulate", json=BODY, headers=clinic.clinician).json()
    # the clinician reads it through the generic analysis resource
    assert client.get(f"/api/v1/analyses/{job['id']}", headers=clinic.clinician).status_code == 200

    def audited() -> list[tuple[str, str | None]]:
        db.expire_all()
        return [(e.actor_kind, e.resource_id) for e in db.scalars(sa.select(AuditEvent)).all()]

    before = audited()
    hidden = client.get(f"/api/v1/analyses/{job['id']}", headers=clinic.ehr)
    unknown = client.get(f"/api/v1/analyses/{uuid.uuid4()}", headers=clinic.ehr)
    assert hidden.status_code == unknown.status_code == 404
    assert hidden.headers["content-type"] == "application/problem+json"
    body, other_body = hidden.json(), unknown.json()
    assert {k: v for k, v in body.items() if k != "instance"} == {
        k: v for k, v in other_body.items() if k != "instance"
    }
    assert job["id"] not in body["detail"] and "simulat" not in hidden.text
    # a 404 writes no audit entry, for a hidden job as for an unknown id (nothing was read)
    assert audited() == before
    # the EHR client still reads the organisation's session analyses
    upload = client.post(
        "/api/v1/device/sessions",
        content=imu_csv(),
        headers={**clinic.device, "Content-Type": "text/csv"},
    )
    assert upload.status_code == 202, upload.text
    analysis_id = upload.json()["analysis_id"]
    seen = client.get(f"/api/v1/analyses/{analysis_id}", headers=clinic.ehr)
    assert seen.status_code == 200 and seen.json()["kind"] == "session"
    assert ("client", analysis_id) in audited()



@pytest.mark.parametrize(("body", "field", "says"), [
    # an AFO stiffness without an AFO side was queued, and failed in the worker
    ({"k_afo_nm_per_deg": 3.0}, "k_afo_nm_per_deg", "k_afo must be 0 when afo_side is 'none'"),
    ({"params": {"k_999": 1}}, "params.k_999", "unknown"),
    ({"params": {"k_112": -5}}, "params.k_112", ""),
])
def test_a_simulation_the_worker_would_refuse_is_a_422_naming_the_request_s_field(
    client: TestClient, db: Session, body: dict, field: str, says: str
) -> None:
    clinic = make_clinic(client, db, "Sim Clinic")
    for initial in (None, {"theta_deg": [10, -5, 0, -10, 20, 0], "thetadot_deg_s": [0] * 6}):
        request = {**BODY, **body, **({"initial_state": initial} if initial else {})}
        r = client.post("/api/v1/simulate", json=request, headers=clinic.clinician)
        assert r.status_code == 422, r.text
        (error,) = r.json()["errors"]
        assert error["field"] == field and says in error["message"], error
    assert _jobs(db) == []  # nothing queued


def test_an_infeasible_initial_state_names_its_entry_as_the_request_does(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Sim Clinic")
    request = {**BODY, "initial_state": {"theta_deg": [90, -5, 0, -10, 20, 0],
                                         "thetadot_deg_s": [0] * 6}}
    r = client.post("/api/v1/simulate", json=request, headers=clinic.clinician)
    assert r.status_code == 422, r.text
    fields = [e["field"] for e in r.json()["errors"]]
    assert fields and all(f.startswith("initial_state.") for f in fields), fields
