"""The service on the embedded default: SQLite and the filesystem broker in a temporary
AFOGAIT_DATA_DIR, migrations applied, no worker consuming (analyses stay queued)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db.engine import sessionmaker_for
from app.db.migrate import upgrade
from app.main import create_app
from app.settings import Settings


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    s = Settings(data_dir=tmp_path / "var", environment="test", reaper_interval_s=0)
    s.ensure_dirs()
    upgrade(s.effective_database_url)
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
