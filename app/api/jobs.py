"""Sending background work: only after the commit, and recording that it was sent.

The analysis row is the source of truth; the broker message only says "look at analysis X".
If the broker is down the row stays ``queued`` with ``dispatched_at`` empty and the reaper
(:func:`reap_stale`) or a retried upload sends it later. The same reaper rounds delete simulation
jobs finished longer ago than the retention (:func:`purge_finished_simulations`).
"""

from __future__ import annotations

import logging
import threading
import uuid
from datetime import datetime, timedelta
from typing import Any, cast

import sqlalchemy as sa
from celery import Celery
from sqlalchemy.orm import Session, sessionmaker

from app.db import repository as repo
from app.db.engine import on_commit
from app.db.models import Analysis, utcnow
from app.settings import Settings
from worker.queues import QUEUE_ROLES, TASK_ROLES, queue_for_task, queue_name

log = logging.getLogger("afogait.jobs")

TASK_FOR_KIND = {
    "session": "afogait.analyze_session",
    "whatif": "afogait.run_whatif",
    "simulate": "afogait.simulate",
}
AGGREGATE_FOR_KIND = {
    "session": "afogait.aggregate_session",
    "whatif": "afogait.aggregate_whatif",
}
"""The task that finishes a fanned-out analysis once all its parts are stored."""


class Dispatcher:
    def __init__(self, *, celery: Celery, sessions: sessionmaker[Session], settings: Settings):
        self.celery = celery
        self.sessions = sessions
        self.settings = settings

    def publish(self, *, analysis_id: uuid.UUID, kind: str, task: str | None = None) -> None:
        """Publish the task message only (raises if the broker is down): the kind's first
        task, or ``task``."""
        task = task or TASK_FOR_KIND[kind]
        self.celery.send_task(
            task,
            args=[str(analysis_id)],
            queue=queue_for_task(self.settings.queue, task),
            retry=True,
            ignore_result=True,
            retry_policy={
                "max_retries": 2,
                "interval_start": 0,
                "interval_step": 0.2,
                "interval_max": 0.5,
            },
        )

    def lease(self, now: datetime) -> dict[str, datetime]:
        """The columns of an analysis marked dispatched at ``now``."""
        return {
            "dispatched_at": now,
            "lease_expires_at": now + timedelta(seconds=self.settings.analysis_lease_s),
        }

    def queue_depths(self) -> dict[str, int] | None:
        """Messages waiting in each role's queue (:data:`worker.queues.QUEUE_ROLES`; taken
        messages a worker is running are not counted), or None when the broker cannot say
        (down, or a transport without the count)."""
        from kombu.exceptions import ChannelError

        depths: dict[str, int] = {}
        try:
            with self.celery.connection_for_read() as conn:
                for role in QUEUE_ROLES:
                    channel: Any = conn.channel()  # kombu's StdChannel declares neither call
                    try:
                        ok = channel.queue_declare(queue=queue_name(self.settings.queue, role),
                                                   passive=True)
                        depths[role] = int(ok.message_count)
                    except ChannelError:  # never declared, or (Redis) emptied: no messages
                        depths[role] = 0
                    finally:
                        channel.close()
        except Exception as exc:
            log.warning("reaper could not read the queue depths: %s", exc)
            return None
        return depths

    def send(self, *, analysis_id: uuid.UUID, kind: str) -> None:
        """Publish the task now and mark the row dispatched (raises if the broker is down)."""
        self.publish(analysis_id=analysis_id, kind=kind)
        with self.sessions() as db:
            db.execute(
                sa.update(Analysis)
                .where(Analysis.id == analysis_id, Analysis.status == "queued")
                .values(**self.lease(utcnow()))
            )
            db.commit()

    def publish_committed(self, *, db: Session, analysis: Analysis) -> None:
        """Publish the task of ``analysis``, committed already marked dispatched (its
        :meth:`lease` set in the same transaction as the row: no second transaction when the
        broker is up). If the publish fails the mark is taken back, so that a retry of the
        request or the reaper sends it, and the error is raised. Should that fail too (the
        database went down as well), the reaper sends it once the lease has run out."""
        analysis_id, dispatched_at = analysis.id, analysis.dispatched_at
        try:
            self.publish(analysis_id=analysis_id, kind=analysis.kind)
        except Exception:
            try:
                db.execute(
                    sa.update(Analysis)
                    .where(
                        Analysis.id == analysis_id,
                        Analysis.status == "queued",
                        Analysis.dispatched_at == dispatched_at,
                    )
                    .values(dispatched_at=None, lease_expires_at=None)
                )
                db.commit()
            except Exception as exc:  # the lease runs out, the reaper sends it
                db.rollback()
                log.warning("could not unmark undispatched analysis %s: %s", analysis_id, exc)
            raise

    def send_after_commit(self, *, db: Session, analysis: Analysis) -> None:
        analysis_id, kind = analysis.id, analysis.kind
        on_commit(db, lambda: self.send(analysis_id=analysis_id, kind=kind))


def _as_seen(analysis: Analysis) -> list[sa.ColumnElement[bool]]:
    """The row as the reaper read it (id, status, lease): an update under these conditions
    changes nothing if a worker moved the analysis on meanwhile (renewed its lease, finished
    it). On PostgreSQL the reaper also holds the row lock; SQLite has none, and there a worker
    could commit between the reaper's read and its write (a just-succeeded analysis was set
    back to queued, or failed with its results stored)."""
    lease = analysis.lease_expires_at
    return [
        Analysis.id == analysis.id,
        Analysis.status == analysis.status,
        Analysis.lease_expires_at.is_(None) if lease is None
        else Analysis.lease_expires_at == lease,
    ]


def _parts_stored(db: Session, analysis: Analysis) -> bool:
    """Whether every part of a fanned-out analysis is stored (only its aggregate is missing:
    its message waited in a long queue, or was lost)."""
    from app.db.models import CycleResult, WhatifPrediction

    if analysis.n_tasks is None or analysis.kind not in ("session", "whatif"):
        return False
    column = (CycleResult.analysis_id if analysis.kind == "session"
              else WhatifPrediction.analysis_id)
    stored = db.scalar(sa.select(sa.func.count()).where(column == analysis.id))
    return (stored or 0) >= analysis.n_tasks


def _changed(db: Session, statement: sa.Update) -> int:
    """How many rows ``statement`` changed (an UPDATE runs on a cursor; ``Session.execute``
    declares a plain Result, without ``rowcount``)."""
    result = cast(sa.CursorResult[Any],
                  db.execute(statement.execution_options(synchronize_session=False)))
    return int(result.rowcount or 0)


PART_TASK_FOR_KIND = {"session": "afogait.analyze_cycle", "whatif": "afogait.whatif_point"}
"""The task of a fanned-out analysis's parts (what a running analysis is waiting for)."""


def _may_wait(analysis: Analysis, now: datetime, settings: Settings) -> bool:
    """Whether a stale analysis may be waiting behind a backlog: sent, created less than
    ``analysis_backlog_wait_s`` ago, and either queued or fanned out into parts (a running
    analysis that has not fanned out is held by a worker: lost when its lease runs out)."""
    in_queue = analysis.status == "queued" or (
        analysis.n_tasks is not None and analysis.kind in PART_TASK_FOR_KIND)
    return (in_queue and analysis.dispatched_at is not None
            and now - analysis.created_at < timedelta(seconds=settings.analysis_backlog_wait_s))


def _backlog_ahead(analysis: Analysis, depths: dict[str, int]) -> int:
    """Messages waiting in the queues a worker takes before (or with) the message the
    analysis waits for: a queued analysis its first task, a fanned-out running one its parts
    (the consumption order of :data:`worker.queues.QUEUE_ROLES`)."""
    task = (PART_TASK_FOR_KIND[analysis.kind] if analysis.status == "running"
            else TASK_FOR_KIND[analysis.kind])
    role = TASK_ROLES[task]
    return sum(depths.get(r, 0) for r in QUEUE_ROLES[:QUEUE_ROLES.index(role) + 1])


def reap_stale(*, dispatcher: Dispatcher) -> dict[str, int]:
    """Re-send analyses whose message was never sent or was lost, and re-queue (or fail, after
    ``analysis_max_attempts``) running analyses whose worker stopped renewing the lease. A
    running analysis whose parts are all stored gets its aggregate sent again instead (no
    attempt is counted: no work was lost). A sent analysis whose lease ran out while the
    queues ahead of it hold messages (:meth:`Dispatcher.queue_depths`,
    :func:`_backlog_ahead`) is waiting behind a backlog, not lost: its lease is renewed, with
    no message sent and no attempt counted (``waiting``), until ``analysis_backlog_wait_s``
    after it was created. Each change is made only if the row is still as read
    (:func:`_as_seen`)."""
    settings = dispatcher.settings
    now = utcnow()
    counts = {"redispatched": 0, "failed": 0, "aggregated": 0, "waiting": 0}
    to_send: list[tuple[uuid.UUID, str]] = []
    to_aggregate: list[tuple[uuid.UUID, str]] = []
    undispatched_before = now - timedelta(seconds=30)
    # the broker is asked before the transaction that locks the rows, and only when a stale
    # analysis may be waiting behind a backlog
    with dispatcher.sessions() as db:
        may_wait = any(_may_wait(a, now, settings) for a in repo.stale_analyses(
            db=db, now=now, undispatched_before=undispatched_before, lock=False))
        db.rollback()
    depths = dispatcher.queue_depths() if may_wait else None
    with dispatcher.sessions() as db:
        lock = db.get_bind().dialect.name == "postgresql"
        stale = repo.stale_analyses(
            db=db,
            now=now,
            undispatched_before=undispatched_before,
            lock=lock,
        )
        for analysis in stale:
            seen = _as_seen(analysis)
            renewed = sa.update(Analysis).where(*seen).values(
                lease_expires_at=dispatcher.lease(now)["lease_expires_at"])
            if analysis.status == "running" and _parts_stored(db, analysis):
                if _changed(db, renewed):
                    to_aggregate.append((analysis.id, analysis.kind))
                continue
            if _may_wait(analysis, now, settings):
                if not may_wait:
                    # the first read did not see it (another reaper held the rows it saw, or
                    # it turned stale since): left for the next round, which asks the broker
                    continue
                if depths is not None and _backlog_ahead(analysis, depths) > 0:
                    counts["waiting"] += _changed(db, renewed)
                    continue
            if analysis.status == "running" and analysis.attempts >= settings.analysis_max_attempts:
                changed = _changed(db, sa.update(Analysis).where(*seen).values(
                    status="failed",
                    error=f"worker lost {analysis.attempts} times (lease of "
                    f"{settings.analysis_lease_s} s expired); giving up",
                    finished_at=now,
                    lease_expires_at=None,
                ))
                counts["failed"] += changed
                continue
            changed = _changed(db, sa.update(Analysis).where(*seen).values(
                status="queued", dispatched_at=None, lease_expires_at=None))
            if changed:
                to_send.append((analysis.id, analysis.kind))
        db.commit()
    for analysis_id, kind in to_aggregate:
        try:
            dispatcher.publish(analysis_id=analysis_id, kind=kind, task=AGGREGATE_FOR_KIND[kind])
            counts["aggregated"] += 1
        except Exception as exc:  # broker still down: the lease runs out again, next round
            log.warning("reaper could not send the aggregate of %s: %s", analysis_id, exc)
    for analysis_id, kind in to_send:
        try:
            dispatcher.send(analysis_id=analysis_id, kind=kind)
            counts["redispatched"] += 1
        except Exception as exc:  # broker still down: next round
            log.warning("reaper could not dispatch %s: %s", analysis_id, exc)
    return counts


def purge_finished_simulations(
    *, sessions: sessionmaker[Session], settings: Settings, now: datetime | None = None
) -> int:
    """Delete simulation jobs that finished (succeeded or failed) more than
    ``settings.simulation_retention_days`` ago; returns how many. Queued and running jobs,
    session analyses, what-if analyses, sessions and patients are never touched."""
    cutoff = (now or utcnow()) - timedelta(days=settings.simulation_retention_days)
    with sessions() as db:
        deleted = repo.purge_finished_simulations(db=db, finished_before=cutoff)
        db.commit()
    if deleted:
        log.info("purged %d simulation jobs finished before %s", deleted, cutoff.isoformat())
    return deleted


class Reaper(threading.Thread):
    """Runs :func:`reap_stale` and :func:`purge_finished_simulations` every ``interval_s``
    seconds until stopped."""

    def __init__(self, *, dispatcher: Dispatcher, interval_s: float) -> None:
        super().__init__(name="afogait-reaper", daemon=True)
        self.dispatcher = dispatcher
        self.interval_s = interval_s
        self.stopped = threading.Event()

    def run(self) -> None:
        while not self.stopped.wait(self.interval_s):
            try:
                reap_stale(dispatcher=self.dispatcher)
            except Exception as exc:
                log.warning("reaper round failed: %s", exc)
            try:
                purge_finished_simulations(
                    sessions=self.dispatcher.sessions, settings=self.dispatcher.settings
                )
            except Exception as exc:
                log.warning("simulation purge failed: %s", exc)

    def stop(self) -> None:
        self.stopped.set()
