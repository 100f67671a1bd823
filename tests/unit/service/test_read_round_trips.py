"""How many database round trips a clinician's read costs on PostgreSQL (the production
database), counted on the wire: libpq's trace of every connection, one ``ReadyForQuery`` per
round trip (the pool's pre-ping, BEGIN, each statement, COMMIT / ROLLBACK). Under upload load a
read waits for a CPU after each of them, so the counts are pinned here; every read still writes
its audit entry (checked after each route)."""

from __future__ import annotations

import os
import re
import secrets
import tempfile
import uuid
from collections.abc import Iterator
from pathlib import Path

import psycopg
import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlalchemy import event

from app.db.engine import engine_for, sessionmaker_for
from app.db.migrate import upgrade
from app.db.models import AuditEvent
from app.main import create_app
from app.settings import Settings
from tests.service_helpers import PATIENT, imu_csv, make_clinic

PG_ADMIN = "postgresql://postgres@127.0.0.1:5432/test"
PG_BASE = "postgresql+psycopg://postgres@127.0.0.1:5432/"


class WireTrace:
    """libpq's trace of every pooled connection of ``engine``; :meth:`messages` gives the
    frontend queries and the round trips (``ReadyForQuery``) since the last call. The trace
    is buffered by libpq, so it is flushed (untraced and traced again) when a connection goes
    back to the pool: read it between requests."""

    def __init__(self, engine: sa.Engine) -> None:
        self.engine = engine
        self.files: dict[int, tuple[int, str]] = {}
        self.read_upto: dict[int, int] = {}
        event.listen(engine, "checkin", self._flush)
        engine.dispose()  # connections opened from now on are traced
        event.listen(engine, "connect", self._trace)

    def _trace(self, dbapi_conn, _record) -> None:
        key = id(dbapi_conn)
        if key not in self.files:
            fd, path = tempfile.mkstemp(prefix="afogait-pqtrace-")
            self.files[key] = (fd, path)
        flags = psycopg.pq.Trace.SUPPRESS_TIMESTAMPS | psycopg.pq.Trace.REGRESS_MODE
        dbapi_conn.pgconn.trace(self.files[key][0])
        dbapi_conn.pgconn.set_trace_flags(flags)

    def _flush(self, dbapi_conn, record) -> None:
        if dbapi_conn is None or id(dbapi_conn) not in self.files or dbapi_conn.closed:
            return
        dbapi_conn.pgconn.untrace()
        self._trace(dbapi_conn, record)

    def messages(self) -> tuple[list[str], int]:
        queries, round_trips = [], 0
        for key, (_fd, path) in self.files.items():
            text = Path(path).read_text()
            new = text[self.read_upto.get(key, 0) :]
            self.read_upto[key] = len(text)
            lines: list[str] = []
            for line in new.splitlines():  # a query's own newlines continue its message
                if line.startswith(("F\t", "B\t")) or not lines:
                    lines.append(line)
                else:
                    lines[-1] += " " + line
            for line in lines:
                parts = line.split("\t")
                if len(parts) < 3:
                    continue
                if parts[0] == "B" and parts[2].startswith("ReadyForQuery"):
                    round_trips += 1
                elif parts[0] == "F" and parts[2].startswith(("Query", "Parse")):
                    queries.append(_label(parts[3] if len(parts) > 3 else ""))
        return queries, round_trips

    def close(self) -> None:
        event.remove(self.engine, "connect", self._trace)
        event.remove(self.engine, "checkin", self._flush)
        self.engine.dispose()
        for fd, path in self.files.values():
            os.close(fd)
            Path(path).unlink(missing_ok=True)


def _label(sql: str) -> str:
    """``"SELECT patients"``-style label of a traced query (its verb and first table)."""
    sql = sql.strip().removeprefix('"" ').strip('"')
    verb = sql.split()[0].upper() if sql.split() else "?"
    table = re.search(r"\b(?:FROM|INTO|UPDATE)\s+(\w+)", sql, re.IGNORECASE)
    if verb == "WITH":
        table = re.search(r"\bINSERT\s+INTO\s+(\w+)", sql, re.IGNORECASE) or table
    return f"{verb} {table.group(1)}" if table else verb


@pytest.fixture
def pg_app(tmp_path: Path) -> Iterator[tuple[Settings, TestClient]]:
    try:
        with psycopg.connect(PG_ADMIN, connect_timeout=3):
            pass
    except psycopg.Error as exc:
        pytest.fail(f"PostgreSQL at 127.0.0.1:5432 is not reachable ({exc}); scripts/services-up")
    name = f"afogait_rt_{secrets.token_hex(4)}"
    with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    url = PG_BASE + name
    try:
        upgrade(url)
        settings = Settings(
            data_dir=tmp_path / "var", environment="test", reaper_interval_s=0, database_url=url
        )
        with TestClient(create_app(settings, frontend_dir=None)) as client:
            yield settings, client
    finally:
        engine_for(url).dispose()
        with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


SIMULATION = {"stature_m": 1.78, "mass_kg": 68.4, "sex": "male", "k_afo_nm_per_deg": 0.0}
PING = ";"  # the pool's pre-ping (a restarted PostgreSQL stays invisible to requests)

EXPECTED = {
    "patient": [PING, "SELECT users", "WITH audit_events"],
    "sessions": [PING, "SELECT users", "WITH audit_events", "SELECT sessions"],
    "trends": [PING, "SELECT users", "WITH audit_events", "SELECT sessions"],
    "analysis": [PING, "SELECT users", "WITH audit_events"],
}  # fmt: skip


def test_each_read_is_a_few_round_trips_and_still_audited(pg_app) -> None:
    """The bench's four reads on PostgreSQL: no BEGIN / COMMIT / ROLLBACK (a read's session
    is in autocommit), one pool checkout, one round trip per statement, and exactly one new
    audit row of the read's type each."""
    settings, client = pg_app
    url = settings.effective_database_url
    with sessionmaker_for(url)() as db:
        clinic = make_clinic(client, db, "Clinic RT")
    r = client.post(
        "/api/v1/device/sessions",
        content=imu_csv(),
        headers={**clinic.device, "Content-Type": "text/csv"},
    )
    assert r.status_code == 202, r.text
    pid, analysis_id = clinic.patient_id, r.json()["analysis_id"]
    reads = {
        "patient": (f"/api/v1/patients/{pid}", "Patient"),
        "sessions": (f"/api/v1/patients/{pid}/sessions?limit=20", "SessionList"),
        "trends": (f"/api/v1/patients/{pid}/trends", "Trends"),
        "analysis": (f"/api/v1/analyses/{analysis_id}", "Analysis"),
    }

    def audited(resource_type: str) -> list[AuditEvent]:
        with sessionmaker_for(url)() as db:
            stmt = sa.select(AuditEvent).where(AuditEvent.resource_type == resource_type)
            return list(db.scalars(stmt.order_by(AuditEvent.at)))

    trace = WireTrace(engine_for(url))
    counted: dict[str, tuple[list[str], int]] = {}
    entries: dict[str, AuditEvent] = {}
    try:
        for name, (path, resource_type) in reads.items():
            before = audited(resource_type)
            trace.messages()
            r = client.get(path, headers=clinic.clinician)
            assert r.status_code == 200, r.text
            counted[name] = trace.messages()
            after = audited(resource_type)
            assert len(after) == len(before) + 1, name
            entries[name] = after[-1]
        # another clinic's patient: 404 in the same round trips, and no audit row
        other = str(uuid.uuid4())
        before = audited("Patient")
        trace.messages()
        assert client.get(f"/api/v1/patients/{other}", headers=clinic.clinician).status_code == 404
        assert trace.messages() == ([PING, "SELECT users", "WITH audit_events"], 3)
        assert len(audited("Patient")) == len(before)
    finally:
        trace.close()
    me = client.get("/api/v1/me", headers=clinic.clinician).json()
    for name, entry in entries.items():
        assert (entry.actor_kind, entry.actor_id, entry.action) == ("user", me["id"], "read")
        assert str(entry.organisation_id) == me["organisation"]["id"], name
        assert entry.client_ip == "testclient", name
        assert entry.at is not None and entry.id is not None, name
    assert entries["patient"].route == "GET /api/v1/patients/{patient_id}"
    assert entries["analysis"].route == "GET /api/v1/analyses/{analysis_id}"
    assert [entries[k].resource_id for k in reads] == [pid, None, None, analysis_id]
    assert {str(entries[k].patient_id) for k in reads} == {pid}
    assert {k: q for k, (q, _n) in counted.items()} == EXPECTED
    # one round trip per query: nothing else went over the wire
    assert {k: n for k, (_q, n) in counted.items()} == {k: len(q) for k, q in EXPECTED.items()}


def test_the_one_statement_read_keeps_each_callers_filter(pg_app) -> None:
    """The audited read's statement is built once per model and caller kind: an EHR client
    reads the organisation's patient (audited as the client) but not a clinician's simulation
    job, nor another organisation's patient; a clinician reads the job."""
    settings, client = pg_app
    url = settings.effective_database_url
    with sessionmaker_for(url)() as db:
        clinic = make_clinic(client, db, "Clinic A")
        other = make_clinic(client, db, "Clinic B", patient={**PATIENT, "mrn": "MRN-B"})
    job = client.post("/api/v1/simulate", json=SIMULATION, headers=clinic.clinician)
    assert job.status_code == 202, job.text
    job_id = job.json()["id"]
    assert client.get(f"/api/v1/analyses/{job_id}", headers=clinic.clinician).status_code == 200
    assert client.get(f"/api/v1/analyses/{job_id}", headers=clinic.ehr).status_code == 404
    r = client.get(f"/api/v1/patients/{clinic.patient_id}", headers=clinic.ehr)
    assert r.status_code == 200 and r.json()["id"] == clinic.patient_id
    for caller in (clinic.ehr, clinic.clinician):
        assert client.get(f"/api/v1/patients/{other.patient_id}", headers=caller).status_code == 404
    with sessionmaker_for(url)() as db:
        reads = db.scalars(
            sa.select(AuditEvent).where(AuditEvent.action == "read").order_by(AuditEvent.at)
        ).all()
    assert [(e.actor_kind, e.resource_type, e.resource_id) for e in reads] == [
        ("user", "Analysis", job_id),
        ("client", "Patient", clinic.patient_id),
    ]
    assert reads[1].patient_id == uuid.UUID(clinic.patient_id)
