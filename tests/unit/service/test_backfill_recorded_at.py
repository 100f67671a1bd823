"""``afogait db backfill-recorded-at``: sessions stored before their file's start_time was read
(recorded_at NULL) get it from their stored file, in UTC; those it cannot fill are listed with
the reason; a dry run writes nothing; a second run fills nothing more. On SQLite here, on
PostgreSQL in tests/integration/test_backfill_recorded_at.py (the same scenario)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import uuid
from datetime import UTC
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from fastapi.testclient import TestClient

from app.db.engine import sessionmaker_for
from app.db.models import GaitSession
from app.main import create_app
from app.settings import Settings
from app.storage import storage_from_settings
from tests.service_helpers import imu_csv, make_clinic

ROOT = Path(__file__).resolve().parents[3]
URL = "/api/v1/device/sessions"


def backfill(settings: Settings, *args: str) -> tuple[int, dict[str, Any], str]:
    """Run the command against ``settings``' database and storage: (exit code, the JSON it
    printed, its stderr)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("AFOGAIT_")}
    env.update(AFOGAIT_ENVIRONMENT="test", AFOGAIT_DATA_DIR=str(settings.data_path),
               AFOGAIT_DATABASE_URL=settings.effective_database_url)  # fmt: skip
    out = subprocess.run(
        [sys.executable, "-m", "app.cli", "db", "backfill-recorded-at", *args],
        capture_output=True, text=True, env=env, cwd=ROOT, timeout=300,
    )  # fmt: skip
    doc = json.loads(out.stdout) if out.returncode == 0 else {}
    return out.returncode, doc, out.stderr


def _recorded(settings: Settings) -> dict[str, str | None]:
    """Each session's recorded_at in UTC (SQLite hands it back without an offset)."""
    with sessionmaker_for(settings.effective_database_url)() as db:
        rows = db.execute(sa.select(GaitSession.id, GaitSession.recorded_at)).all()
    return {
        str(sid): None if at is None else
        (at if at.tzinfo is None else at.astimezone(UTC)).strftime("%Y-%m-%dT%H:%M:%S")
        for sid, at in rows
    }  # fmt: skip


def run_scenario(settings: Settings) -> None:
    """Six sessions uploaded through the API, five of them then stored as before recorded_at
    was filled (NULL); the command's dry run, run and second run."""
    with TestClient(create_app(settings, frontend_dir=None)) as client, sessionmaker_for(
        settings.effective_database_url
    )() as db:
        clinic = make_clinic(client, db, f"Backfill {uuid.uuid4().hex[:6]}")
        ids: dict[str, str] = {}
        for n, (name, start_time) in enumerate(
            [("offset", "2026-03-01T10:00:00+01:00"), ("no_offset", "2026-03-02T08:30:00"),
             ("none", None), ("missing", "2026-03-03T10:00:00Z"),
             ("broken", "2026-03-04T10:00:00Z"), ("known", "2026-03-05T10:00:00Z")]
        ):  # fmt: skip
            raw = imu_csv(phase=0.1 * n)
            if start_time is not None:
                raw = f"# start_time: {start_time}\n".encode() + raw
            r = client.post(URL, content=raw, headers={
                **clinic.device, "Content-Type": "text/csv",
                "Content-Disposition": f'attachment; filename="{name}.csv"'})  # fmt: skip
            assert r.status_code == 202, r.text
            ids[name] = r.json()["session_id"]
        stored = {name: db.get(GaitSession, uuid.UUID(sid)) for name, sid in ids.items()}
        keys = {name: s.storage_key for name, s in stored.items() if s is not None}
        db.execute(
            sa.update(GaitSession)
            .where(GaitSession.id.in_([uuid.UUID(ids[n]) for n in ids if n != "known"]))
            .values(recorded_at=None)
        )
        db.commit()
    storage = storage_from_settings(settings)
    storage.delete(key=keys["missing"])
    broken = settings.effective_storage_dir.joinpath(*keys["broken"].split("/"))
    broken.chmod(0o644)
    broken.write_bytes(b"\xff\xfe not a session")

    unfilled = [
        {"session_id": ids["none"], "source_name": "none.csv",
         "reason": "the file has no start_time"},
        {"session_id": ids["missing"], "source_name": "missing.csv",
         "reason": "the stored file is missing"},
        {"session_id": ids["broken"], "source_name": "broken.csv",
         "reason": "the stored file does not parse as a session: broken.csv, row 1: not "
                   "UTF-8 text: byte 0xff at byte 1 of the line (byte 0 of the file); expected "
                   "a CSV or JSON session in UTF-8 (a spreadsheet's 'CSV UTF-8' export)"},
    ]  # fmt: skip
    unfilled.sort(key=lambda u: u["session_id"])  # in the order of the ids
    filled = sorted(
        [{"session_id": ids["offset"], "recorded_at": "2026-03-01T09:00:00Z"},
         {"session_id": ids["no_offset"], "recorded_at": "2026-03-02T08:30:00Z"}],
        key=lambda f: f["session_id"],
    )  # fmt: skip
    before = _recorded(settings)

    code, doc, err = backfill(settings, "--dry-run")
    assert code == 0, err
    assert doc == {"dry_run": True, "filled": filled, "unfilled": unfilled}
    assert _recorded(settings) == before  # nothing written

    code, doc, err = backfill(settings)
    assert code == 0, err
    assert doc == {"dry_run": False, "filled": filled, "unfilled": unfilled}
    after = _recorded(settings)
    assert after == {**before, ids["offset"]: "2026-03-01T09:00:00",
                     ids["no_offset"]: "2026-03-02T08:30:00"}  # fmt: skip
    assert after[ids["known"]] == "2026-03-05T10:00:00"  # untouched
    assert [after[ids[n]] for n in ("none", "missing", "broken")] == [None, None, None]

    code, doc, err = backfill(settings)  # again: nothing more to fill, the same three listed
    assert code == 0, err
    assert doc == {"dry_run": False, "filled": [], "unfilled": unfilled}
    assert _recorded(settings) == after


def test_backfill_recorded_at_on_sqlite(settings: Settings) -> None:
    run_scenario(settings)


def test_backfill_with_nothing_to_do_exits_0_and_an_unreachable_database_does_not(
    settings: Settings, tmp_path: Path
) -> None:
    code, doc, err = backfill(settings)
    assert (code, doc, err) == (0, {"dry_run": False, "filled": [], "unfilled": []}, "")
    gone = Settings(data_dir=tmp_path / "other", environment="test",
                    database_url="postgresql+psycopg://nobody@127.0.0.1:1/none")  # fmt: skip
    code, doc, err = backfill(gone)
    assert code == 1
    assert err.strip().splitlines()[-1] == (
        "afogait db backfill-recorded-at: error: the database is unavailable "
        "(OperationalError); nothing more was filled"
    )
