"""The service on the embedded default: SQLite and the filesystem broker in a temporary
AFOGAIT_DATA_DIR, migrations applied, no worker consuming (analyses stay queued)."""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from contextlib import closing
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db.engine import sessionmaker_for
from app.db.migrate import upgrade
from app.main import create_app
from app.settings import Settings


@pytest.fixture(scope="session")
def migrated_database(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An SQLite database file brought to the head revision by the real migrations, once per
    run; each test gets a copy of it (a fresh database, without migrating it again: 0.2-0.4 s
    a test). The migrations themselves are tested in tests/integration/test_migrations.py."""
    s = Settings(data_dir=tmp_path_factory.mktemp("template") / "var", environment="test")
    s.ensure_dirs()
    upgrade(s.effective_database_url)
    return s.data_path / "afogait.sqlite3"


@pytest.fixture
def settings(tmp_path: Path, migrated_database: Path) -> Settings:
    s = Settings(data_dir=tmp_path / "var", environment="test", reaper_interval_s=0)
    s.ensure_dirs()
    database = s.data_path / "afogait.sqlite3"
    assert s.effective_database_url == f"sqlite:///{database}"
    with closing(sqlite3.connect(migrated_database)) as source, \
            closing(sqlite3.connect(database)) as copy:
        source.backup(copy)  # a consistent copy, whatever the template's WAL still holds
    return s


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings, frontend_dir=None)) as c:
        yield c


@pytest.fixture
def db(settings: Settings) -> Iterator[Session]:
    with sessionmaker_for(settings.effective_database_url)() as session:
        yield session


def broker_messages(settings: Settings) -> list[Path]:
    return sorted((settings.broker_folder / "in").glob("*.msg"))
