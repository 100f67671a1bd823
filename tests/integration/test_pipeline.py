"""End to end on PostgreSQL, Redis and a real Celery worker process: a device uploads a
session, the chord analyses it, and results, trends and FHIR equal ``afogait analyze``."""

from __future__ import annotations

import json
import time
import uuid
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from fhir.resources.R4B.bundle import Bundle
from fhir.resources.R4B.patient import Patient as FhirPatient
from sqlalchemy.orm import Session

from app.db.models import CycleResult, SessionSummary
from app.fhir import DECIMALS, METRICS
from app.provenance import model_version
from tests.integration.conftest import WorkerProcess
from tests.service_helpers import PATIENT, make_clinic

EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "walk_canonical.csv"
SUBJECT = {"stature_m": 1.72, "mass_kg": 68.0, "sex": "female"}
K_AFO = 1.2


def wait_for(
    client: TestClient,
    headers: dict[str, str],
    analysis_id: str,
    worker: WorkerProcess,
    timeout_s: float = 1200,
) -> tuple[dict[str, Any], list[float]]:
    seen: list[float] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        doc = client.get(f"/api/v1/analyses/{analysis_id}", headers=headers).json()
        seen.append(doc["progress"])
        if doc["status"] in ("succeeded", "failed"):
            return doc, seen
        time.sleep(0.5)
    raise AssertionError(f"analysis {analysis_id} did not finish:\n{worker.output()}")


def normal(doc: Any) -> Any:
    """JSON round trip, without the solver's wall-clock times (they differ run to run)."""
    out = json.loads(json.dumps(doc))
    for cycle in out.get("cycles", []) if isinstance(out, dict) else []:
        cycle.get("solver", {}).pop("wall_time_s", None)
    return out


def differences(a: Any, b: Any, path: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{path}.{k}: only on one side" for k in set(a) ^ set(b)]
        for k in set(a) & set(b):
            out += differences(a[k], b[k], f"{path}.{k}")
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [
            d
            for i, (x, y) in enumerate(zip(a, b, strict=True))
            for d in differences(x, y, f"{path}[{i}]")
        ]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


@pytest.mark.slow
@pytest.mark.timeout(1500)  # the model compiles its kernels in each worker process first
def test_uploaded_session_is_analysed_like_afogait_analyze(
    it_client: TestClient, worker: WorkerProcess, it_db: Session
) -> None:
    from app.analysis.session import analyze_session

    clinic = make_clinic(
        it_client,
        it_db,
        f"Pipeline {uuid.uuid4().hex[:6]}",
        stiffness=K_AFO,
        patient={**PATIENT, **SUBJECT, "afo_side": "left"},
    )
    raw = EXAMPLE.read_bytes()
    r = it_client.post(
        "/api/v1/device/sessions",
        content=raw,
        headers={
            **clinic.device,
            "Content-Type": "text/csv",
            "Content-Disposition": f'attachment; filename="{EXAMPLE.name}"',
        },
    )
    assert r.status_code == 202, r.text
    session_id, analysis_id = r.json()["session_id"], r.json()["analysis_id"]
    doc, progress = wait_for(it_client, clinic.clinician, analysis_id, worker)
    assert doc["status"] == "succeeded", doc
    assert doc["progress"] == 100 and doc["attempts"] == 1
    assert progress == sorted(progress), "progress never goes back"

    expected = analyze_session(
        raw,
        source_name=EXAMPLE.name,
        content_type="text/csv",
        subject=SUBJECT,
        k_afo_nm_per_deg=K_AFO,
        afo_side="left",
        workers=1,
    )
    results = it_client.get(f"/api/v1/sessions/{session_id}/results", headers=clinic.ehr)
    assert results.status_code == 200
    assert differences(normal(results.json()), normal(expected)) == []
    assert doc["n_tasks"] == len(expected["cycles"]) > 0
    # the analysis names the science build that computed it, as its summary does per machine
    assert doc["model_version"] == model_version()
    assert results.json()["summary"]["provenance"]["model_versions"] == [model_version()]

    rows = it_db.scalars(
        sa.select(CycleResult).where(CycleResult.analysis_id == uuid.UUID(analysis_id))
    ).all()
    assert sorted(r.index for r in rows) == [c["index"] for c in expected["cycles"]]
    assert (
        it_db.scalar(
            sa.select(sa.func.count())
            .select_from(SessionSummary)
            .where(SessionSummary.analysis_id == uuid.UUID(analysis_id))
        )
        == 1
    )

    first = expected["cycles"][0]["index"]
    traj = it_client.get(
        f"/api/v1/sessions/{session_id}/cycles/{first}/trajectory", headers=clinic.clinician
    ).json()
    assert traj["index"] == first
    assert {"t_s", "hip_xy_m"} <= set(traj["trajectory"]) and traj["anthropometry"]
    # the forward pass of a session cycle starts at the AFO side's toe-off (its first phase)
    assert traj["afo_side"] == "left"
    assert traj["trajectory"]["phase"][0] == f"swing_{traj['start_side']}"
    assert traj["start_side"] == "left"

    listed = it_client.get(
        "/api/v1/patients", params={"q": PATIENT["mrn"]}, headers=clinic.clinician
    ).json()["items"]
    latest = next(p for p in listed if p["id"] == clinic.patient_id)["latest_session"]
    assert latest["id"] == session_id and latest["analysis_status"] == "succeeded"
    gait = expected["summary"].get("gait") or {}
    for key in ("walking_speed_m_s", "si_step_length_pct", "si_swing_time_pct"):
        assert latest[key] == (gait.get(key) or {}).get("mean"), key

    detail = it_client.get(f"/api/v1/sessions/{session_id}", headers=clinic.clinician).json()
    assert detail["latest_analysis"]["id"] == analysis_id
    assert normal(detail["summary"]) == normal(expected["summary"])

    trends = it_client.get(
        f"/api/v1/patients/{clinic.patient_id}/trends", headers=clinic.clinician
    ).json()["sessions"]
    assert [t["session_id"] for t in trends] == [session_id]
    gait = expected["summary"]["gait"]
    for metric in (
        "walking_speed_m_s",
        "step_length_left_m",
        "step_length_right_m",
        "swing_time_left_s",
        "swing_time_right_s",
        "si_step_length_pct",
    ):
        assert trends[0][metric] == (gait.get(metric) or {}).get("mean")
    assert trends[0]["si_of_means"] == expected["summary"]["si_of_means"]

    bundle_doc = it_client.get(
        "/fhir/r4/Observation", params={"patient": clinic.patient_id}, headers=clinic.ehr
    ).json()
    bundle = Bundle.model_validate(bundle_doc)
    observations = [e.resource for e in bundle.entry or [] if e.search.mode == "match"]
    mapped = {
        code: key
        for code, (key, _, _) in METRICS.items()
        if (gait.get(key) or {}).get("mean") is not None
    }
    assert bundle.total == len(observations) == len(mapped) > 0  # the example's cycles fit
    for obs in observations:
        key = mapped[obs.code.coding[0].code]
        unit = METRICS[obs.code.coding[0].code][2]
        assert float(obs.valueQuantity.value) == round(gait[key]["mean"], DECIMALS[unit])
    patient = FhirPatient.model_validate(
        it_client.get(f"/fhir/r4/Patient/{clinic.patient_id}", headers=clinic.ehr).json()
    )
    assert patient.identifier[0].value == PATIENT["mrn"]

    again = it_client.post(
        "/api/v1/device/sessions",
        content=raw,
        headers={**clinic.device, "Content-Type": "text/csv"},
    )
    assert again.status_code == 200 and again.json()["analysis_id"] == analysis_id
    assert again.json()["status"] == "succeeded"
