"""Duplicate messages under a long queue: the reaper re-sends an analysis that waited past its
lease, so a worker may get a second message for an analysis another worker is running. That
message must not start the analysis again (a second anchor solve and a second chord per
duplicate would grow the backlog without end); once the lease has run out, it must."""

from __future__ import annotations

from datetime import timedelta

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db.models import Analysis, utcnow
from app.settings import Settings
from tests.service_helpers import imu_csv, make_clinic


@pytest.fixture
def analysis_id(client: TestClient, db: Session) -> str:
    clinic = make_clinic(client, db, "Clinic A")
    r = client.post(
        "/api/v1/device/sessions",
        content=imu_csv(),
        headers={**clinic.device, "Content-Type": "text/csv"},
    )
    assert r.status_code == 202, r.text
    return str(r.json()["analysis_id"])


def test_a_duplicate_message_leaves_a_running_analysis_alone_until_its_lease_runs_out(
    analysis_id: str, db: Session, settings: Settings, monkeypatch: pytest.MonkeyPatch
) -> None:
    import uuid

    from worker import tasks

    monkeypatch.setattr(tasks, "get_settings", lambda: settings)
    aid = uuid.UUID(analysis_id)

    first = tasks._claim(aid, "session")
    assert first is not None
    row = db.get(Analysis, aid)
    assert row is not None and row.status == "running" and row.attempts == 1

    assert tasks._claim(aid, "session") is None  # the duplicate: someone holds the lease
    db.expire_all()
    row = db.get(Analysis, aid)
    assert row is not None and row.status == "running" and row.attempts == 1

    db.execute(
        sa.update(Analysis)
        .where(Analysis.id == aid)
        .values(lease_expires_at=utcnow() - timedelta(seconds=1))
    )
    db.commit()
    again = tasks._claim(aid, "session")  # the holder died: this message takes over
    assert again is not None
    db.expire_all()
    row = db.get(Analysis, aid)
    assert row is not None and row.status == "running"
    assert row.lease_expires_at is not None and row.lease_expires_at > utcnow()
