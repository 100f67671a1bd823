"""What the dashboard asked for: ``latest_session`` on every patient of the list (in a fixed
number of queries, whatever the page size) and ``start_side``/``afo_side`` on a cycle
trajectory."""

from __future__ import annotations

import uuid

import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db.models import Analysis, CycleResult, SessionSummary
from tests.service_helpers import PATIENT, Clinic, bearer, imu_csv, make_clinic


def _add_patient(client: TestClient, clinic: Clinic, n: int, *, upload: bool) -> str:
    c = clinic.clinician
    pid = client.post(
        "/api/v1/patients",
        json={**PATIENT, "mrn": f"N-{n}", "display_name": f"Patient {n:02d}"},
        headers=c,
    ).json()["id"]
    if upload:
        afo = client.post(
            f"/api/v1/patients/{pid}/afos",
            json={"label": "afo", "stiffness_nm_per_deg": 1.0},
            headers=c,
        ).json()["id"]
        device = client.post(
            f"/api/v1/patients/{pid}/devices", json={"serial": f"S-{n}", "afo_id": afo}, headers=c
        ).json()
        for k in range(2):  # two sessions: the newer one is "latest"
            r = client.post(
                "/api/v1/device/sessions",
                content=imu_csv(phase=0.1 * n + 0.01 * k),
                headers={**bearer(device["token"]), "Content-Type": "text/csv"},
            )
            assert r.status_code == 202, r.text
    return pid


def _succeed(db: Session, session_id: uuid.UUID, gait: dict, **trajectory: object) -> Analysis:
    """What the worker stores when a session analysis succeeds (one cycle, one summary)."""
    analysis = db.scalar(sa.select(Analysis).where(Analysis.session_id == session_id))
    assert analysis is not None
    analysis.status, analysis.progress = "succeeded", 100.0
    db.add(
        CycleResult(
            organisation_id=analysis.organisation_id,
            analysis_id=analysis.id,
            index=0,
            result={"index": 0},
            trajectory={"anthropometry": {}, **trajectory},
        )
    )
    db.add(
        SessionSummary(
            organisation_id=analysis.organisation_id,
            analysis_id=analysis.id,
            session_id=session_id,
            summary={"gait": gait, "n_cycles": 1, "n_feasible": 1},
        )
    )
    db.commit()
    return analysis


def _statements(client: TestClient, url: str, headers: dict[str, str]) -> tuple[dict, int]:
    engine = client.app.state.engine  # type: ignore[attr-defined]
    seen: list[str] = []

    def count(conn, cursor, statement, *args) -> None:
        seen.append(statement)

    sa.event.listen(engine, "before_cursor_execute", count)
    try:
        r = client.get(url, headers=headers)
    finally:
        sa.event.remove(engine, "before_cursor_execute", count)
    assert r.status_code == 200, r.text
    return r.json(), len(seen)


def test_patient_list_carries_latest_session_without_n_plus_one(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "List Clinic")
    other = make_clinic(client, db, "List Other")
    # the clinic's own patient (make_clinic) has no session; two more with sessions
    with_sessions = [_add_patient(client, clinic, n, upload=True) for n in (1, 2)]
    page, small = _statements(client, "/api/v1/patients?limit=2", clinic.clinician)
    items = {p["id"]: p for p in page["items"]}
    assert len(items) == 2 and page["total"] == 3

    full, _ = _statements(client, "/api/v1/patients", clinic.clinician)
    by_id = {p["id"]: p for p in full["items"]}
    assert by_id[clinic.patient_id]["latest_session"] is None
    first = by_id[with_sessions[0]]["latest_session"]
    assert first["analysis_status"] == "queued" and first["progress"] == 0
    assert first["si_step_length_pct"] is None and first["walking_speed_m_s"] is None
    sessions = client.get(
        f"/api/v1/patients/{with_sessions[0]}/sessions", headers=clinic.clinician
    ).json()["items"]
    newest = sessions[0]  # newest first
    assert first["id"] == newest["id"] and first["uploaded_at"] == newest["uploaded_at"]

    analysis = _succeed(
        db,
        uuid.UUID(newest["id"]),
        {
            "si_step_length_pct": {"mean": 12.5, "sd": 1.0, "n": 1},
            "si_swing_time_pct": {"mean": -4.0, "sd": 0.5, "n": 1},
            "walking_speed_m_s": {"mean": 1.08, "sd": 0.1, "n": 1},
        },
    )
    full, _ = _statements(client, "/api/v1/patients", clinic.clinician)
    done = {p["id"]: p for p in full["items"]}[with_sessions[0]]["latest_session"]
    assert done["analysis_id"] == str(analysis.id) and done["analysis_status"] == "succeeded"
    assert (done["si_step_length_pct"], done["si_swing_time_pct"], done["walking_speed_m_s"]) == (
        12.5,
        -4.0,
        1.08,
    )

    # more patients, more sessions: the same number of statements for the page
    for n in range(3, 9):
        _add_patient(client, clinic, n, upload=n % 2 == 0)
    bigger, large = _statements(client, "/api/v1/patients", clinic.clinician)
    assert len(bigger["items"]) == 9
    assert sum(p["latest_session"] is not None for p in bigger["items"]) == 5
    assert large == small, (small, large)
    # another organisation sees none of it
    theirs, _ = _statements(client, "/api/v1/patients", other.clinician)
    assert [p["id"] for p in theirs["items"]] == [other.patient_id]
    assert theirs["items"][0]["latest_session"] is None


def test_trajectory_carries_start_side_and_afo_side(client: TestClient, db: Session) -> None:
    clinic = make_clinic(client, db, "Side Clinic")  # the patient's AFO is on the left
    ids = []
    for k in range(2):
        r = client.post(
            "/api/v1/device/sessions",
            content=imu_csv(phase=0.5 + k),
            headers={**clinic.device, "Content-Type": "text/csv"},
        )
        ids.append(r.json()["session_id"])
    # the forward pass's phase labels say the cycle starts with the right toe-off
    _succeed(
        db,
        uuid.UUID(ids[0]),
        {},
        trajectory={"t_s": [0.0, 0.005], "phase": ["swing_right", "swing_right"]},
    )
    # no labels stored: a session cycle starts at the AFO side's toe-off
    _succeed(db, uuid.UUID(ids[1]), {}, trajectory={"t_s": [0.0]})
    first = client.get(f"/api/v1/sessions/{ids[0]}/cycles/0/trajectory", headers=clinic.ehr)
    assert first.status_code == 200, first.text
    assert (first.json()["start_side"], first.json()["afo_side"]) == ("right", "left")
    assert first.json()["trajectory"]["phase"][0] == "swing_right"
    second = client.get(
        f"/api/v1/sessions/{ids[1]}/cycles/0/trajectory", headers=clinic.clinician
    ).json()
    assert (second["start_side"], second["afo_side"]) == ("left", "left")
