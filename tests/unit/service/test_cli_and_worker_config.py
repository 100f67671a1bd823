"""``afogait db``/``user``/``client`` on the embedded default, and the Celery delivery policy."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import sqlalchemy as sa

from app.settings import Settings
from worker.celery_app import celery_config

ROOT = Path(__file__).resolve().parents[3]


def afogait(*args: str, data_dir: Path, stdin: str = "") -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("AFOGAIT_")}
    env["AFOGAIT_DATA_DIR"] = str(data_dir)
    return subprocess.run(
        [sys.executable, "-m", "app.cli", *args],
        input=stdin,
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=120,
    )


def test_db_upgrade_user_and_client_create(tmp_path: Path) -> None:
    data = tmp_path / "var"
    assert afogait("db", "upgrade", data_dir=data).returncode == 0
    url = Settings(data_dir=data).effective_database_url
    engine = sa.create_engine(url)
    assert "patients" in sa.inspect(engine).get_table_names()
    done = afogait(
        "user",
        "create",
        "--email",
        "Ada@Example.org",
        "--role",
        "admin",
        "--organisation",
        "Clinic",
        "--password-stdin",
        data_dir=data,
        stdin="a long password\n",
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["email"] == "ada@example.org"
    again = afogait(
        "user",
        "create",
        "--email",
        "ada@example.org",
        "--role",
        "admin",
        "--organisation",
        "Clinic",
        "--password-stdin",
        data_dir=data,
        stdin="a long password\n",
    )
    assert again.returncode == 2 and "exists already" in again.stderr
    short = afogait(
        "user",
        "create",
        "--email",
        "b@example.org",
        "--role",
        "clinician",
        "--organisation",
        "Clinic",
        "--password-stdin",
        data_dir=data,
        stdin="short\n",
    )
    assert short.returncode == 2 and "at least 8" in short.stderr
    client = afogait(
        "client",
        "create",
        "--organisation",
        "Clinic",
        "--name",
        "EHR",
        "--scope",
        "fhir.read",
        data_dir=data,
    )
    assert client.returncode == 0, client.stderr
    doc = json.loads(client.stdout)
    assert doc["scopes"] == ["fhir.read"] and doc["client_secret"].startswith("afoc_")
    # a misspelt organisation is an error, not a client of a new, empty organisation
    typo = afogait("client", "create", "--organisation", "No Such Org", "--name", "EHR",
                   data_dir=data)
    assert typo.returncode == 2 and "no organisation named 'No Such Org'" in typo.stderr
    assert "Traceback" not in typo.stderr and typo.stdout == ""
    with engine.connect() as conn:
        names = conn.execute(sa.text("select name from organisations")).scalars().all()
    assert names == ["Clinic"]
    new_org = afogait("client", "create", "--organisation", "Lab", "--name", "EHR",
                      "--create-organisation", data_dir=data)
    assert new_org.returncode == 0, new_org.stderr
    assert afogait("db", "downgrade", "base", data_dir=data).returncode == 0
    assert set(sa.inspect(engine).get_table_names()) <= {"alembic_version"}
    engine.dispose()


def test_delivery_policy_is_at_least_once_and_consistent(tmp_path: Path) -> None:
    for broker in (None, "redis://127.0.0.1:6379/0"):
        settings = Settings(data_dir=tmp_path, broker_url=broker, task_time_limit_s=600)
        config = celery_config(settings)
        assert config["task_acks_late"] is True
        assert config["task_reject_on_worker_lost"] is True
        assert config["worker_prefetch_multiplier"] == 1
        assert config["task_soft_time_limit"] < config["task_time_limit"] == 600
        # a task still running is never redelivered to a second worker
        assert config["broker_transport_options"]["visibility_timeout"] > 600
    assert Settings(data_dir=tmp_path).effective_result_backend.startswith("db+sqlite:///")
    redis_settings = Settings(data_dir=tmp_path, broker_url="redis://h:6379/0")
    assert redis_settings.effective_result_backend == "redis://h:6379/0"
