"""Engine and session factory, plus jobs that run only after a successful commit.

``on_commit(db, job)`` registers a callable that runs after the transaction commits and is
dropped on rollback (Polar's pattern): a Celery task is never sent for a row the worker could
not see yet.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import lru_cache
from typing import Any

import sqlalchemy as sa
from sqlalchemy import event
from sqlalchemy.orm import Session, sessionmaker

log = logging.getLogger(__name__)

_JOBS = "afogait_after_commit"


def make_engine(url: str) -> sa.Engine:
    if url.startswith("sqlite"):
        engine = sa.create_engine(url, connect_args={"timeout": 30, "check_same_thread": False})

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_conn: Any, _record: Any) -> None:
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute("PRAGMA busy_timeout=30000")
            cur.close()

        return engine
    return sa.create_engine(url, pool_pre_ping=True, pool_size=10, max_overflow=20)


def make_sessionmaker(engine: sa.Engine) -> sessionmaker[Session]:
    factory = sessionmaker(engine, expire_on_commit=False)
    return factory


@lru_cache(maxsize=8)
def engine_for(url: str) -> sa.Engine:
    return make_engine(url)


@lru_cache(maxsize=8)
def sessionmaker_for(url: str) -> sessionmaker[Session]:
    return make_sessionmaker(engine_for(url))


def on_commit(db: Session, job: Callable[[], None]) -> None:
    """Run ``job`` after ``db`` commits; forget it if the transaction rolls back."""
    db.connection()  # make sure a transaction is open, so that a rollback is seen
    db.info.setdefault(_JOBS, []).append(job)


@event.listens_for(Session, "after_commit")
def _run_after_commit(db: Session) -> None:
    jobs = db.info.pop(_JOBS, [])
    errors: list[BaseException] = []
    for job in jobs:
        try:
            job()
        except Exception as exc:  # one failed job must not stop the others
            log.warning("after-commit job failed: %s", exc)
            errors.append(exc)
    if errors:
        db.info["afogait_after_commit_errors"] = errors


@event.listens_for(Session, "after_soft_rollback")
def _drop_after_rollback(db: Session, _previous: Any) -> None:
    db.info.pop(_JOBS, None)


def pop_after_commit_errors(db: Session) -> list[BaseException]:
    return db.info.pop("afogait_after_commit_errors", [])


@contextmanager
def session_scope(url: str) -> Iterator[Session]:
    """A session that rolls back on error and always closes (workers, CLI)."""
    db = sessionmaker_for(url)()
    try:
        yield db
    except BaseException:
        db.rollback()
        raise
    finally:
        db.close()
