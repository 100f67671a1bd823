"""Real PostgreSQL, Redis and a Celery worker process for the service's integration tests.

One throwaway database per test run (``afogait_it_<random>``, dropped at the end), a queue name
of its own on the shared Redis (so parallel runs do not steal each other's tasks), and one
worker subprocess started from here with the same settings.
"""

from __future__ import annotations

import os
import secrets
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import psycopg
import pytest
import redis
from fastapi.testclient import TestClient

from app.db.engine import engine_for, sessionmaker_for
from app.db.migrate import upgrade
from app.settings import Settings
from worker.queues import consumed_queues

PG_ADMIN = "postgresql://postgres@127.0.0.1:5432/test"
PG_BASE = "postgresql+psycopg://postgres@127.0.0.1:5432/"
REDIS_URL = "redis://127.0.0.1:6379/0"


def _services_up() -> str | None:
    try:
        with psycopg.connect(PG_ADMIN, connect_timeout=3):
            pass
    except psycopg.Error as exc:
        return f"PostgreSQL at 127.0.0.1:5432 is not reachable ({exc}); run scripts/services-up"
    try:
        redis.Redis.from_url(REDIS_URL, socket_connect_timeout=3).ping()
    except redis.RedisError as exc:
        return f"Redis at 127.0.0.1:6379 is not reachable ({exc}); run scripts/services-up"
    return None


def create_database(name: str) -> str:
    with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    return PG_BASE + name


def drop_database(name: str) -> None:
    with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@pytest.fixture(scope="session")
def services() -> None:
    problem = _services_up()
    if problem:
        pytest.fail(problem)


@pytest.fixture(scope="session")
def run_id() -> str:
    return secrets.token_hex(4)


@pytest.fixture(scope="session")
def pg_url(services: None, run_id: str) -> Iterator[str]:
    name = f"afogait_it_{run_id}"
    url = create_database(name)
    upgrade(url)
    yield url
    engine_for(url).dispose()
    drop_database(name)


@pytest.fixture(scope="session")
def it_settings(
    pg_url: str, run_id: str, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Settings]:
    settings = Settings(
        environment="test",
        data_dir=tmp_path_factory.mktemp("afogait-data"),
        database_url=pg_url,
        broker_url=REDIS_URL,
        queue=f"afogait-it-{run_id}",
        secret_key=secrets.token_urlsafe(48),
        reaper_interval_s=0,
        analysis_lease_s=120,
    )
    settings.ensure_dirs()
    yield settings
    delete_queues(settings.queue)


def delete_queues(prefix: str) -> None:
    """Drop this run's queues (and their priority lists and bindings) from the shared Redis."""
    r = redis.Redis.from_url(REDIS_URL)
    for queue in consumed_queues(prefix):
        r.delete(queue, f"_kombu.binding.{queue}", *(f"{queue}\x06\x16{p}" for p in range(10)))


def settings_env(settings: Settings) -> dict[str, str]:
    return {
        **os.environ,
        "AFOGAIT_ENVIRONMENT": settings.environment,
        "AFOGAIT_DATA_DIR": str(settings.data_path),
        "AFOGAIT_DATABASE_URL": settings.effective_database_url,
        "AFOGAIT_BROKER_URL": settings.effective_broker_url,
        "AFOGAIT_QUEUE": settings.queue,
        "AFOGAIT_SECRET_KEY": settings.secret_key,
        "AFOGAIT_ANALYSIS_LEASE_S": str(settings.analysis_lease_s),
    }


class WorkerProcess:
    def __init__(
        self, settings: Settings, log_path: Path, concurrency: int = 2, *, own_group: bool = False
    ) -> None:
        self.log_path = log_path
        self.log = open(log_path, "wb")  # noqa: SIM115 (closed in stop())
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "celery",
                "-A",
                "worker.celery_app:celery_app",
                "worker",
                "--loglevel=INFO",
                f"--concurrency={concurrency}",
                "--pool=prefork",
                "-Q",
                ",".join(consumed_queues(settings.queue)),
                "--without-gossip",
                "--without-mingle",
                "--without-heartbeat",
                "-n",
                f"it-{secrets.token_hex(3)}@%h",
            ],
            env=settings_env(settings),
            stdout=self.log,
            stderr=subprocess.STDOUT,
            cwd=Path(__file__).resolve().parents[2],
            start_new_session=own_group,
        )
        deadline = time.monotonic() + 60
        while b" ready." not in log_path.read_bytes():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("Celery worker did not start:\n" + self.output())
            time.sleep(0.2)

    def output(self) -> str:
        return self.log_path.read_text(errors="replace")[-5000:]

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()


@pytest.fixture(scope="session")
def worker(
    it_settings: Settings, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[WorkerProcess]:
    proc = WorkerProcess(it_settings, tmp_path_factory.mktemp("worker") / "worker.log")
    yield proc
    proc.stop()


@pytest.fixture(scope="session")
def it_client(it_settings: Settings) -> Iterator[TestClient]:
    from app.main import create_app

    with TestClient(create_app(it_settings, frontend_dir=None)) as client:
        yield client


@pytest.fixture
def it_db(it_settings: Settings) -> Iterator[object]:
    with sessionmaker_for(it_settings.effective_database_url)() as session:
        yield session
