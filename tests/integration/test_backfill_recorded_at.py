"""``afogait db backfill-recorded-at`` on PostgreSQL: the scenario of
tests/unit/service/test_backfill_recorded_at.py (filled in UTC, the unfillable listed with
their reason, a dry run writing nothing, a second run filling nothing more) on a database of
its own, so that the sessions of other tests are not in its lists."""

from __future__ import annotations

import secrets
from pathlib import Path

from app.db.engine import engine_for
from app.db.migrate import upgrade
from app.settings import Settings
from tests.integration.conftest import create_database, drop_database
from tests.unit.service.test_backfill_recorded_at import run_scenario


def test_backfill_recorded_at_on_postgresql(services: None, tmp_path: Path) -> None:
    name = f"afogait_backfill_{secrets.token_hex(4)}"
    url = create_database(name)
    try:
        upgrade(url)
        settings = Settings(data_dir=tmp_path / "var", environment="test", database_url=url,
                            reaper_interval_s=0)  # fmt: skip
        settings.ensure_dirs()
        run_scenario(settings)
    finally:
        engine_for(url).dispose()
        drop_database(name)
