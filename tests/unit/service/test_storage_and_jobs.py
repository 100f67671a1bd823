"""Immutable storage; jobs sent only after the commit; the reaper."""

from __future__ import annotations

import stat
from datetime import timedelta
from pathlib import Path

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db.engine import on_commit
from app.db.models import Analysis, utcnow
from app.main import create_app
from app.settings import Settings
from app.storage import LocalStorage, StorageError
from tests.service_helpers import imu_csv, make_clinic
from tests.unit.service.conftest import broker_messages


def test_storage_is_write_once(tmp_path: Path) -> None:
    storage = LocalStorage(tmp_path)
    storage.put(key="org/sessions/ab/abc", data=b"one")
    storage.put(key="org/sessions/ab/abc", data=b"one")  # same bytes: a no-op
    with pytest.raises(StorageError):
        storage.put(key="org/sessions/ab/abc", data=b"two")
    assert storage.get(key="org/sessions/ab/abc") == b"one"
    mode = (tmp_path / "org/sessions/ab/abc").stat().st_mode
    assert not mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH)
    assert [p.name for p in (tmp_path / "org/sessions/ab").iterdir()] == ["abc"]
    for bad in ("../x", "a//b", "", "a/./b"):
        with pytest.raises(StorageError):
            storage.put(key=bad, data=b"x")
    with pytest.raises(StorageError):
        storage.get(key="org/missing")


def test_after_commit_jobs_run_after_commit_and_are_dropped_on_rollback(db: Session) -> None:
    ran: list[str] = []
    on_commit(db, lambda: ran.append("committed"))
    assert ran == []
    db.commit()
    assert ran == ["committed"]
    on_commit(db, lambda: ran.append("rolled back"))
    db.rollback()
    db.commit()
    assert ran == ["committed"]


def _analysis(db: Session) -> Analysis:
    analysis = db.scalar(sa.select(Analysis))
    assert analysis is not None
    return analysis


def test_reaper_resends_lost_and_requeues_stuck_analyses(
    client: TestClient, db: Session, settings: Settings
) -> None:
    from app.api.jobs import reap_stale

    clinic = make_clinic(client, db, "Clinic A")
    r = client.post(
        "/api/v1/device/sessions",
        content=imu_csv(),
        headers={**clinic.device, "Content-Type": "text/csv"},
    )
    assert r.status_code == 202
    dispatcher = client.app.state.dispatcher  # type: ignore[attr-defined]
    assert reap_stale(dispatcher=dispatcher) == {"redispatched": 0, "failed": 0,
                                                 "aggregated": 0, "waiting": 0}
    assert len(broker_messages(settings)) == 1

    # past the lease with its message still in the queue: waiting behind a backlog, kept
    analysis = _analysis(db)
    analysis.lease_expires_at = utcnow() - timedelta(seconds=1)
    db.commit()
    assert reap_stale(dispatcher=dispatcher) == {"redispatched": 0, "failed": 0,
                                                 "aggregated": 0, "waiting": 1}
    assert len(broker_messages(settings)) == 1

    # the message was lost (e.g. the broker restarted without persistence): past the lease
    for message in broker_messages(settings):
        message.unlink()
    db.expire_all()
    analysis = _analysis(db)
    analysis.lease_expires_at = utcnow() - timedelta(seconds=1)
    db.commit()
    assert reap_stale(dispatcher=dispatcher) == {"redispatched": 1, "failed": 0,
                                                 "aggregated": 0, "waiting": 0}
    assert len(broker_messages(settings)) == 1

    # a worker claimed it and died: its lease expires, the analysis is queued again
    db.expire_all()
    analysis = _analysis(db)
    analysis.status, analysis.attempts = "running", 1
    analysis.lease_expires_at = utcnow() - timedelta(seconds=1)
    db.commit()
    assert reap_stale(dispatcher=dispatcher) == {"redispatched": 1, "failed": 0,
                                                 "aggregated": 0, "waiting": 0}
    db.expire_all()
    assert _analysis(db).status == "queued"

    # ... until it has used all its attempts
    analysis = _analysis(db)
    analysis.status, analysis.attempts = "running", settings.analysis_max_attempts
    analysis.lease_expires_at = utcnow() - timedelta(seconds=1)
    db.commit()
    assert reap_stale(dispatcher=dispatcher) == {"redispatched": 0, "failed": 1,
                                                 "aggregated": 0, "waiting": 0}
    db.expire_all()
    assert _analysis(db).status == "failed" and "worker lost" in (_analysis(db).error or "")


def test_upload_while_the_broker_is_down_is_503_and_kept(settings: Settings, db: Session) -> None:
    down = settings.model_copy(update={"broker_url": "redis://127.0.0.1:1/0"})
    with TestClient(create_app(down, frontend_dir=None)) as client:
        clinic = make_clinic(client, db, "Clinic A")
        headers = {**clinic.device, "Content-Type": "text/csv", "Idempotency-Key": "w1"}
        r = client.post("/api/v1/device/sessions", content=imu_csv(), headers=headers)
        assert r.status_code == 503, r.text
        assert r.headers["content-type"] == "application/problem+json"
        assert int(r.headers["Retry-After"]) > 0
        analysis = _analysis(db)
        assert analysis.status == "queued" and analysis.dispatched_at is None
        ready = client.get("/readyz")
        assert ready.status_code == 503 and ready.json()["checks"]["database"] == "ok"
    # the broker is back: the device retries and the stored session is sent, not duplicated
    with TestClient(create_app(settings, frontend_dir=None)) as client:
        r = client.post("/api/v1/device/sessions", content=imu_csv(), headers=headers)
        assert r.status_code == 200 and r.json()["analysis_id"] == str(analysis.id)
    db.expire_all()
    assert _analysis(db).dispatched_at is not None
    assert len(broker_messages(settings)) == 1
