"""An analysis's lifecycle through the worker's tasks and the reaper, on the embedded default
(SQLite): a part that fails for any reason fails its analysis at once with a reason a
clinician can read; long calls keep the lease alive; the reaper never changes an analysis a
worker moved on meanwhile, and sends a missing aggregate instead of re-running a complete
analysis; parts that finish after a failure store nothing.

The science is replaced by cheap stand-ins and the broker by recorders (the tasks' own code
runs, through Celery's ``apply`` where its failure handling is what is tested)."""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import timedelta
from typing import Any

import pytest
import sqlalchemy as sa
from celery.exceptions import SoftTimeLimitExceeded
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.analysis import session as science
from app.api import jobs
from app.api.jobs import Dispatcher, reap_stale
from app.db import repository as repo
from app.db.engine import sessionmaker_for
from app.db.models import Analysis, CycleResult, SessionSummary, utcnow
from app.settings import Settings
from tests.service_helpers import imu_csv, make_clinic


@dataclass
class Prepared:
    cycles: list[dict[str, Any]]

    def to_dict(self) -> dict[str, Any]:
        return {"cycles": self.cycles, "source_name": "walk.csv"}


@dataclass
class World:
    tasks: Any
    dispatcher: Dispatcher
    sent: list[tuple[str, list[str]]] = field(default_factory=list)
    chords: list[list[tuple[Any, ...]]] = field(default_factory=list)

    def run_chord(self) -> None:
        """Run the fanned-out cycle tasks the last analyze_session sent (as a worker would)."""
        for args in self.chords.pop():
            self.tasks.analyze_cycle.apply(args=args)


def a_cycle(c: dict[str, Any], **_: Any) -> dict[str, Any]:
    return {"index": c["index"], "feasible": True, "gait": {"walking_speed_m_s": 1.0}}


@pytest.fixture
def world(settings: Settings, monkeypatch: pytest.MonkeyPatch) -> Callable[..., World]:
    def make(*, lease_s: int | None = None, anchor: Callable[..., Any] | None = None,
             cycle: Callable[..., Any] = a_cycle, n_cycles: int = 3) -> World:
        from worker import tasks

        s = settings if lease_s is None else settings.model_copy(
            update={"analysis_lease_s": lease_s})
        monkeypatch.setattr(tasks, "get_settings", lambda: s)
        monkeypatch.setattr(science, "prepare_session",
                            lambda raw, **kw: Prepared([{"index": i} for i in range(n_cycles)]))
        monkeypatch.setattr(science, "solve_anchor", anchor or (lambda cycles, **kw: [{"a": 1}]))
        monkeypatch.setattr(science, "analyze_cycle", cycle)

        class Celery:
            def send_task(self, name: str, args: list[str], **_: Any) -> None:
                w.sent.append((name, args))

        w = World(tasks=tasks, dispatcher=Dispatcher(
            celery=Celery(), sessions=sessionmaker_for(s.effective_database_url), settings=s))

        class Chord:
            def __init__(self, g: Any) -> None:
                self.g = g

            def __call__(self, callback: Any) -> None:
                w.chords.append([sig.args for sig in self.g.tasks])

        monkeypatch.setattr(tasks, "chord", Chord)
        return w

    return make


def upload(client: TestClient, db: Session, clinic_name: str = "Clinic A") -> uuid.UUID:
    clinic = make_clinic(client, db, clinic_name)
    r = client.post("/api/v1/device/sessions", content=imu_csv(),
                    headers={**clinic.device, "Content-Type": "text/csv"})
    assert r.status_code == 202, r.text
    return uuid.UUID(r.json()["analysis_id"])


def state(db: Session, aid: uuid.UUID) -> dict[str, Any]:
    db.expire_all()
    a = db.get(Analysis, aid)
    assert a is not None
    cycles = db.scalar(sa.select(sa.func.count()).select_from(CycleResult)
                       .where(CycleResult.analysis_id == aid))
    summaries = db.scalar(sa.select(sa.func.count()).select_from(SessionSummary)
                          .where(SessionSummary.analysis_id == aid))
    out = {"status": a.status, "attempts": a.attempts, "progress": a.progress, "stage": a.stage,
           "error": a.error, "lease": a.lease_expires_at, "cycles": cycles,
           "summaries": summaries}
    db.rollback()
    return out


def expire_lease(db: Session, aid: uuid.UUID, **values: Any) -> None:
    db.execute(sa.update(Analysis).where(Analysis.id == aid)
               .values(lease_expires_at=utcnow() - timedelta(seconds=1), **values))
    db.commit()


# ---------------------------------------------------------------- failures have a reason
def test_a_code_error_in_a_cycle_fails_the_analysis_at_once_with_a_readable_reason(
    client: TestClient, db: Session, world: Callable[..., World]
) -> None:
    def cycle(c: dict[str, Any], **kw: Any) -> dict[str, Any]:
        if c["index"] == 1:
            raise ZeroDivisionError("float division by zero")
        return a_cycle(c)

    w = world(cycle=cycle)
    aid = upload(client, db)
    w.tasks.analyze_session.apply(args=[str(aid)])
    w.run_chord()
    got = state(db, aid)
    assert got["status"] == "failed" and got["lease"] is None
    assert got["error"].startswith(
        "an internal error stopped the analysis while analysing cycle 1 (reference ")
    assert "ZeroDivision" not in got["error"] and "Traceback" not in got["error"]
    # the reaper has nothing left to do with it
    assert reap_stale(dispatcher=w.dispatcher) == {"redispatched": 0, "failed": 0,
                                                   "aggregated": 0, "waiting": 0}


@pytest.mark.parametrize("where", ["prepare", "anchor"])
def test_the_time_limit_outside_a_cycle_fails_the_analysis_naming_where(
    client: TestClient, db: Session, world: Callable[..., World],
    monkeypatch: pytest.MonkeyPatch, where: str,
) -> None:
    def over(*_: Any, **__: Any) -> Any:
        raise SoftTimeLimitExceeded()

    w = world(anchor=over if where == "anchor" else None)
    if where == "prepare":
        monkeypatch.setattr(science, "prepare_session", over)
    aid = upload(client, db)
    w.tasks.analyze_session.apply(args=[str(aid)])
    got = state(db, aid)
    assert got["status"] == "failed"
    assert got["error"] == "the analysis exceeded the time limit while preparing the session"


def test_an_error_in_the_summary_fails_the_analysis(
    client: TestClient, db: Session, world: Callable[..., World],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    w = world()
    aid = upload(client, db)
    w.tasks.analyze_session.apply(args=[str(aid)])
    w.run_chord()

    def broken(*_: Any, **__: Any) -> Any:
        raise KeyError("gait")

    monkeypatch.setattr(science, "summarize_cycles", broken)
    w.tasks.aggregate_session.apply(args=[str(aid)])
    got = state(db, aid)
    assert got["status"] == "failed" and got["summaries"] == 0
    assert "while summarising the cycles" in got["error"]


# ---------------------------------------------------------------- the lease of live work
def test_a_long_call_keeps_the_lease_alive(
    client: TestClient, db: Session, world: Callable[..., World]
) -> None:
    """A 1 s lease and an anchor solve of 2 s: the heartbeat renews the lease meanwhile, so
    the reaper, run in the middle of the solve, leaves the analysis alone."""
    reaped: list[dict[str, int]] = []

    def slow_anchor(cycles: Any, **_: Any) -> Any:
        time.sleep(1.5)
        reaped.append(reap_stale(dispatcher=w.dispatcher))
        time.sleep(0.5)
        return [{"a": 1}]

    w = world(lease_s=1, anchor=slow_anchor)
    aid = upload(client, db)
    w.tasks.analyze_session.apply(args=[str(aid)])
    assert reaped == [{"redispatched": 0, "failed": 0, "aggregated": 0, "waiting": 0}]
    got = state(db, aid)
    assert got["status"] == "running" and got["attempts"] == 1 and w.chords


def test_a_complete_analysis_whose_aggregate_waits_gets_it_sent_again_not_re_run(
    client: TestClient, db: Session, world: Callable[..., World]
) -> None:
    """Every cycle stored, the aggregate still in the queue when the lease runs out: the
    reaper sends the aggregate again (no attempt counted, nothing re-queued), however many
    leases it waits; the analysis then succeeds once."""
    w = world()
    aid = upload(client, db)
    w.tasks.analyze_session.apply(args=[str(aid)])
    w.run_chord()
    for _ in range(4):  # four leases: before, the third gave up as "worker lost 3 times"
        expire_lease(db, aid)
        assert reap_stale(dispatcher=w.dispatcher) == {"redispatched": 0, "failed": 0,
                                                       "aggregated": 1, "waiting": 0}
        got = state(db, aid)
        assert got["status"] == "running" and got["attempts"] == 1 and got["lease"] > utcnow()
    assert [name for name, _ in w.sent].count("afogait.aggregate_session") == 4
    for _ in range(2):  # the queued aggregates run: the first finishes, the rest do nothing
        w.tasks.aggregate_session.apply(args=[str(aid)])
    got = state(db, aid)
    assert got["status"] == "succeeded" and got["summaries"] == 1


# ---------------------------------------------------------------- the reaper and the worker
@pytest.mark.parametrize("attempts", [1, 3])
def test_the_reaper_leaves_an_analysis_that_finished_while_it_looked(
    client: TestClient, db: Session, world: Callable[..., World],
    monkeypatch: pytest.MonkeyPatch, attempts: int,
) -> None:
    """SQLite has no row lock: the worker's aggregate commits between the reaper's read and
    its write. Before, the reaper then set the succeeded analysis back to queued (or, at the
    last attempt, failed it with its results stored)."""
    w = world()
    aid = upload(client, db)
    w.tasks.analyze_session.apply(args=[str(aid)])
    *first, last = w.chords.pop()
    for args in first:
        w.tasks.analyze_cycle.apply(args=args)
    expire_lease(db, aid, attempts=attempts)  # two of three cycles stored, the lease run out
    real = repo.stale_analyses
    reads: list[int] = []

    def read_then_finish(**kw: Any) -> Any:
        found = real(**kw)
        reads.append(len(found))
        if len(reads) == 2:  # the read it acts on (the first only asks whether to count queues)
            assert [a.id for a in found] == [aid]
            w.tasks.analyze_cycle.apply(args=last)  # the worker finishes meanwhile
            w.tasks.aggregate_session.apply(args=[str(aid)])
        return found

    monkeypatch.setattr(repo, "stale_analyses", read_then_finish)
    assert jobs.reap_stale(dispatcher=w.dispatcher) == {"redispatched": 0, "failed": 0,
                                                        "aggregated": 0, "waiting": 0}
    got = state(db, aid)
    assert got["status"] == "succeeded" and got["error"] is None and got["summaries"] == 1
    assert w.sent == []


def test_a_part_that_finishes_after_a_failure_stores_nothing_and_moves_nothing(
    client: TestClient, db: Session, world: Callable[..., World]
) -> None:
    w = world()
    aid = upload(client, db)
    w.tasks.analyze_session.apply(args=[str(aid)])
    w.tasks._fail(aid, "cycle 0 cannot be analysed: test")
    before = state(db, aid)
    w.run_chord()
    got = state(db, aid)
    assert got == before and got["cycles"] == 0 and got["status"] == "failed"


# ---------------------------------------------------------------- waiting behind a backlog
def backlog(w: World, monkeypatch: pytest.MonkeyPatch, **depths: int) -> None:
    """The broker's queues, as the dispatcher reads them (role -> messages waiting)."""
    full = {role: depths.get(role, 0) for role in ("cycles", "simulate", "whatif", "prepare")}
    monkeypatch.setattr(w.dispatcher, "queue_depths", lambda: full)


def test_a_fanned_out_analysis_waiting_behind_a_backlog_keeps_its_attempts(
    client: TestClient, db: Session, world: Callable[..., World],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Its cycles wait behind another analysis's in the cycles queue longer than the lease:
    before, each lease re-queued it (an attempt, the anchor found again) and the third failed
    it as "worker lost 3 times". Now the lease is renewed, nothing sent, however many leases
    it waits; once the queues are empty and the lease runs out, it is lost and re-queued."""
    w = world()
    aid = upload(client, db)
    w.tasks.analyze_session.apply(args=[str(aid)])
    backlog(w, monkeypatch, cycles=430)
    for _ in range(4):
        expire_lease(db, aid)
        assert reap_stale(dispatcher=w.dispatcher) == {"redispatched": 0, "failed": 0,
                                                       "aggregated": 0, "waiting": 1}
        got = state(db, aid)
        assert got["status"] == "running" and got["attempts"] == 1 and got["lease"] > utcnow()
    assert w.sent == []
    backlog(w, monkeypatch, prepare=12)  # queued behind it, not ahead of its cycles
    expire_lease(db, aid)
    assert reap_stale(dispatcher=w.dispatcher)["redispatched"] == 1
    assert state(db, aid)["status"] == "queued"
    assert [name for name, _ in w.sent] == ["afogait.analyze_session"]


def test_a_queued_analysis_waiting_behind_a_backlog_is_not_sent_again(
    client: TestClient, db: Session, world: Callable[..., World],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Its prepare message waits behind other prepares (and anything a worker takes first):
    a duplicate per lease only lengthened the backlog. The broker unreadable (None): as
    before, sent again."""
    w = world()
    aid = upload(client, db)
    for ahead in ({"prepare": 3}, {"cycles": 40}):
        backlog(w, monkeypatch, **ahead)
        expire_lease(db, aid)
        assert reap_stale(dispatcher=w.dispatcher)["waiting"] == 1
        assert state(db, aid)["status"] == "queued" and w.sent == []
    monkeypatch.setattr(w.dispatcher, "queue_depths", lambda: None)
    expire_lease(db, aid)
    assert reap_stale(dispatcher=w.dispatcher)["redispatched"] == 1
    assert w.sent == [("afogait.analyze_session", [str(aid)])]


def test_the_wait_behind_a_backlog_has_a_limit_and_a_worker_held_analysis_never_waits(
    client: TestClient, db: Session, world: Callable[..., World],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Created longer ago than ``analysis_backlog_wait_s``: re-queued as lost, backlog or not.
    A running analysis that has not fanned out yet (its worker holds it, solving the anchor)
    whose lease ran out is lost whatever the queues hold."""
    w = world()
    aid = upload(client, db)
    w.tasks.analyze_session.apply(args=[str(aid)])
    backlog(w, monkeypatch, cycles=430)
    wait = timedelta(seconds=w.dispatcher.settings.analysis_backlog_wait_s + 1)
    expire_lease(db, aid, created_at=utcnow() - wait)
    assert reap_stale(dispatcher=w.dispatcher)["redispatched"] == 1
    other = upload(client, db, "Clinic B")
    expire_lease(db, other, status="running", attempts=1, n_tasks=None)
    assert reap_stale(dispatcher=w.dispatcher)["redispatched"] == 1
    assert state(db, other)["status"] == "queued"


def test_the_dispatcher_reads_the_queue_depths_from_the_embedded_broker(
    client: TestClient, db: Session, settings: Settings,
) -> None:
    """The embedded default's filesystem broker: an upload's prepare message is counted in its
    queue (kombu's message count), the other queues are empty."""
    from worker.celery_app import make_celery

    upload(client, db)
    dispatcher = Dispatcher(celery=make_celery(settings),
                            sessions=sessionmaker_for(settings.effective_database_url),
                            settings=settings)
    assert dispatcher.queue_depths() == {"cycles": 0, "simulate": 0, "whatif": 0, "prepare": 1}


def test_a_row_the_first_read_did_not_see_is_left_for_the_next_round(
    client: TestClient, db: Session, world: Callable[..., World],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Two reapers (five processes in the shipped compose): the rows the first read sees are
    locked by the other reaper, so this one asks the broker nothing, and its locked read
    returns a row that may be waiting behind a backlog. Treated as lost, it would be re-queued
    with an attempt counted (the review's reproduction); it is left alone instead, and the
    next round, which sees it, asks the broker."""
    w = world()
    aid = upload(client, db)
    w.tasks.analyze_session.apply(args=[str(aid)])
    expire_lease(db, aid)
    backlog(w, monkeypatch, cycles=430)
    asked: list[int] = []
    depths = w.dispatcher.queue_depths
    monkeypatch.setattr(w.dispatcher, "queue_depths", lambda: asked.append(1) or depths())
    real = repo.stale_analyses
    reads: list[bool] = []

    def another_reaper_holds_it_at_first(**kw: Any) -> Any:
        reads.append(kw["lock"])
        return [] if len(reads) == 1 else real(**kw)

    monkeypatch.setattr(repo, "stale_analyses", another_reaper_holds_it_at_first)
    assert jobs.reap_stale(dispatcher=w.dispatcher) == {"redispatched": 0, "failed": 0,
                                                        "aggregated": 0, "waiting": 0}
    assert asked == [] and w.sent == []
    got = state(db, aid)
    assert got["status"] == "running" and got["attempts"] == 1
    monkeypatch.setattr(repo, "stale_analyses", real)
    assert jobs.reap_stale(dispatcher=w.dispatcher)["waiting"] == 1
    assert asked == [1] and w.sent == []
