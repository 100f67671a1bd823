"""Identical uploads racing on PostgreSQL: the second of two uploads of the same bytes for the
same patient is answered with the first one's session (200, ``duplicate: true``), one session
row, one analysis, one task message, and the stored file stays whole, also when the first of
them fails after it stored the file while the second one commits.

The interleavings are forced, not left to chance: hooks on the repository's look-up and on
the storage make each request wait for the other at the point the race is about."""

from __future__ import annotations

import hashlib
import threading
import uuid
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
import sqlalchemy as sa
import sqlalchemy.exc
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db import repository as repo
from app.db.models import Analysis, GaitSession
from app.storage import Storage, session_key
from tests.integration.interleave import both_miss_before_either_writes
from tests.service_helpers import PATIENT, Clinic, imu_csv, make_clinic

URL = "/api/v1/device/sessions"
WAIT_S = 10.0
"""How long a hook waits for the other request before it fails the test."""
GRACE_S = 3.0
"""How long a hook waits for a step of the other request that a correct service may hold back
(behind a lock the waiting request holds) before it carries on."""


@pytest.fixture
def clinic(it_client: TestClient, it_db: Session) -> Clinic:
    tag = uuid.uuid4().hex[:6]
    return make_clinic(
        it_client, it_db, f"Race {tag}", patient={**PATIENT, "mrn": f"RACE-{tag}"}
    )


@pytest.fixture
def published(it_client: TestClient, monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The analysis ids of every task message the API sends from now on."""
    dispatcher = it_client.app.state.dispatcher  # type: ignore[attr-defined]
    sent: list[str] = []
    real = dispatcher.publish

    def publish(*, analysis_id: uuid.UUID, kind: str) -> None:
        sent.append(str(analysis_id))
        real(analysis_id=analysis_id, kind=kind)

    monkeypatch.setattr(dispatcher, "publish", publish)
    return sent


@pytest.fixture
def storage(it_client: TestClient) -> Storage:
    store: Storage = it_client.app.state.storage  # type: ignore[attr-defined]
    return store


def _post(client: TestClient, clinic: Clinic, raw: bytes) -> httpx.Response:
    return client.post(URL, content=raw, headers={**clinic.device, "Content-Type": "text/csv"})


def _in_threads(*calls: Callable[[], httpx.Response]) -> list[httpx.Response]:
    with ThreadPoolExecutor(max_workers=len(calls)) as pool:
        futures = [pool.submit(call) for call in calls]
        return [f.result(timeout=60) for f in futures]


def _rows(db: Session, clinic: Clinic, raw: bytes) -> tuple[list[GaitSession], list[Analysis]]:
    db.rollback()  # a fresh snapshot
    sessions = db.scalars(
        sa.select(GaitSession).where(
            GaitSession.patient_id == uuid.UUID(clinic.patient_id),
            GaitSession.sha256 == hashlib.sha256(raw).hexdigest(),
        )
    ).all()
    analyses = db.scalars(
        sa.select(Analysis).where(Analysis.session_id.in_([s.id for s in sessions]))
    ).all()
    return list(sessions), list(analyses)


def _assert_stored_whole(storage: Storage, session: GaitSession, raw: bytes) -> None:
    assert session.storage_key == session_key(
        organisation_id=session.organisation_id, sha256=hashlib.sha256(raw).hexdigest()
    )
    assert storage.exists(key=session.storage_key), "the committed session's file is gone"
    assert storage.get(key=session.storage_key) == raw


def test_two_identical_uploads_that_both_found_no_earlier_copy_get_one_session(
    it_client: TestClient,
    it_db: Session,
    clinic: Clinic,
    storage: Storage,
    published: list[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Both requests read "no existing session" before either inserts (a barrier after the
    look-up), so the database's unique (patient, sha256) decides: the loser's insert fails and
    it answers with the winner's session."""
    raw = imu_csv(phase=0.123)
    both_miss_before_either_writes(monkeypatch, repo, "find_uploaded_session")
    answers = _in_threads(
        lambda: _post(it_client, clinic, raw), lambda: _post(it_client, clinic, raw)
    )

    assert sorted(r.status_code for r in answers) == [200, 202], [r.text for r in answers]
    new, duplicate = sorted(answers, key=lambda r: r.status_code, reverse=True)
    assert new.json()["duplicate"] is False and duplicate.json()["duplicate"] is True
    assert duplicate.json()["session_id"] == new.json()["session_id"]
    assert duplicate.json()["analysis_id"] == new.json()["analysis_id"]
    assert duplicate.json()["status"] == "queued"
    assert duplicate.headers["location"] == f"/api/v1/analyses/{new.json()['analysis_id']}"
    sessions, analyses = _rows(it_db, clinic, raw)
    assert [str(s.id) for s in sessions] == [new.json()["session_id"]]
    assert [str(a.id) for a in analyses] == [new.json()["analysis_id"]]
    assert analyses[0].status == "queued" and analyses[0].dispatched_at is not None
    _assert_stored_whole(storage, sessions[0], raw)
    assert published == [new.json()["analysis_id"]], "the task was not sent exactly once"


def test_a_failed_upload_does_not_remove_the_file_a_concurrent_identical_upload_commits(
    it_client: TestClient,
    it_db: Session,
    clinic: Clinic,
    storage: Storage,
    published: list[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Upload A stores the file and then fails (the database goes away before its commit:
    503), upload B of the same bytes goes on after A's rollback, finds the file stored and
    commits. A's clean-up of "its" file must not remove the file B's session now refers to:
    the hooks make A's removal come after B's write and before B's commit, the moment the
    clean-up used to get wrong (its check saw no committed session and removed the file)."""
    raw = imu_csv(phase=0.456)
    a_stored, b_stored, a_removed = threading.Event(), threading.Event(), threading.Event()
    roles: dict[int, str] = {}
    real_put, real_delete = storage.put, storage.delete

    def put(*, key: str, data: bytes) -> None:
        role = roles.setdefault(threading.get_ident(), "A" if not roles else "B")
        real_put(key=key, data=data)
        if role == "A":
            a_stored.set()
            raise sqlalchemy.exc.OperationalError("COMMIT", {}, Exception("connection lost"))
        b_stored.set()
        a_removed.wait(GRACE_S)  # B commits after A's clean-up, or after a grace period

    def delete(*, key: str) -> None:
        b_stored.wait(GRACE_S)  # A's clean-up removes after B stored, or after a grace period
        real_delete(key=key)
        a_removed.set()

    monkeypatch.setattr(storage, "put", put)
    monkeypatch.setattr(storage, "delete", delete)

    def upload_b() -> httpx.Response:
        assert a_stored.wait(WAIT_S), "upload A never stored its file"
        return _post(it_client, clinic, raw)

    a, b = _in_threads(lambda: _post(it_client, clinic, raw), upload_b)

    assert a.status_code == 503, a.text
    assert a.json()["detail"] == "the database is unavailable; retry later"
    assert b.status_code == 202, b.text
    assert b.json()["duplicate"] is False
    sessions, analyses = _rows(it_db, clinic, raw)
    assert [str(s.id) for s in sessions] == [b.json()["session_id"]]
    assert [str(a.id) for a in analyses] == [b.json()["analysis_id"]]
    _assert_stored_whole(storage, sessions[0], raw)
    assert published == [b.json()["analysis_id"]]
    # and a retry of A is answered with B's session
    again = _post(it_client, clinic, raw)
    assert again.status_code == 200, again.text
    assert again.json()["session_id"] == b.json()["session_id"]
    assert published == [b.json()["analysis_id"]], "a duplicate re-sent a dispatched task"

