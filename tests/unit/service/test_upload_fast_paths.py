"""What the upload path's speed-ups must not change: the compiled CSV reader gives Python's
``float`` of every cell or declines, the workers lower only their own priority, and the
security headers come from the plain ASGI middleware on every answer."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.imu.csv_numeric import parse_fixed_point

ROOT = Path(__file__).resolve().parents[3]


def _columns(body: bytes, width: int, delimiter: str = ","):
    end = len(body.rstrip(b"\r\n"))
    return parse_fixed_point(body, 0, end, delimiter, width)


def _bits(values) -> list[bytes]:
    return [np.float64(v).tobytes() for v in values]


def test_plain_rows_give_pythons_floats_bit_for_bit() -> None:
    body = b"0.0000,-0.1000,9.8200\r\n0.0100,-0,+12.5\r\n0.0200,123456789012345,0.00000000000001\n"
    cols = _columns(body, 3)
    assert cols is not None
    rows = [[float(c) for c in line.split(",")] for line in body.decode().splitlines()]
    expected = list(zip(*rows, strict=True))
    for got, want in zip(cols, expected, strict=True):
        assert _bits(got) == _bits(want)  # -0 is -0.0
    assert all(c.flags.c_contiguous for c in cols)


@pytest.mark.parametrize(
    "body",
    [
        b"1e3,0\n",  # exponent
        b"1,,0\n",  # empty cell
        b"1,2\n",  # short row
        b"1,2,3,4\n",  # long row
        b"1,2,3\n\n1,2,3\n",  # empty row inside
        b"1,2,3\r1,2,3\n",  # a lone CR
        b".5,1,2\n",  # no digit before the point
        b"1.,1,2\n",  # none after it
        b"1.2.3,1,2\n",
        b"-,1,2\n",
        b"1-2,1,2\n",
        b"1,2,3,\n",  # a delimiter at the end
        b"1234567890123456,1,2\n",  # 16 digits: beyond the exact range
        b"0.1234567890123456,1,2\n",
        b'"1",2,3\n',
        b"1, 2,3\n",
    ],
)
def test_anything_else_is_declined(body: bytes) -> None:
    assert _columns(body, 3) is None


def test_rows_shorter_than_the_first_are_all_read() -> None:
    # the reader sizes its output from the first row's length; rows a fifth as long overflow
    # that estimate and are counted and read again, every row kept
    rows = [["-123.4567", "98765.4321", "0.000001"]] + [["1", "2", "3"]] * 500
    cols = _columns("\n".join(",".join(r) for r in rows).encode(), 3)
    assert cols is not None
    for k in range(3):
        assert _bits(cols[k]) == _bits([float(r[k]) for r in rows])


cell = st.from_regex(r"\A[+-]?[0-9]{1,8}(\.[0-9]{1,7})?\Z", fullmatch=True)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(
    st.lists(st.lists(cell, min_size=4, max_size=4), min_size=1, max_size=30),
    st.sampled_from([",", ";", "\t"]),
    st.sampled_from(["\n", "\r\n"]),
    st.booleans(),
)
def test_fuzzed_plain_cells_match_float(rows, delimiter, newline, final_newline) -> None:
    text = newline.join(delimiter.join(r) for r in rows) + (newline if final_newline else "")
    cols = _columns(text.encode(), 4, delimiter)
    assert cols is not None
    for k in range(4):
        assert _bits(cols[k]) == _bits([float(r[k]) for r in rows])


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.text(alphabet="0123456789.+-,\r\n", max_size=40))
def test_fuzzed_bytes_are_floats_or_declined(text) -> None:
    body = text.encode()
    end = len(body.rstrip(b"\r\n"))
    cols = parse_fixed_point(body, 0, end, ",", 2)
    if cols is None:
        return
    lines = body[:end].split(b"\r\n") if b"\r" in body[:end] else body[:end].split(b"\n")
    cells = [line.decode().split(",") for line in lines]
    assert all(len(c) == 2 for c in cells)
    for k in range(2):
        assert _bits(cols[k]) == _bits([float(c[k]) for c in cells])


def test_a_worker_lowers_its_own_priority_only(tmp_path: Path) -> None:
    code = (
        "import os\n"
        "from worker.celery_app import lower_priority\n"
        "print(lower_priority(7), lower_priority(3))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        env={**os.environ, "AFOGAIT_DATA_DIR": str(tmp_path)},
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    base = os.getpriority(os.PRIO_PROCESS, 0)
    assert out == [str(max(7, base)), str(max(7, base))]  # raised to 7, never lowered again
    assert os.getpriority(os.PRIO_PROCESS, 0) == base  # this process is untouched


def test_worker_nice_defaults_to_10_in_production_only() -> None:
    from app.settings import Settings

    secret = "x" * 40
    assert Settings(environment="production", secret_key=secret).effective_worker_nice == 10
    assert Settings(environment="test").effective_worker_nice == 0
    explicit = Settings(environment="production", secret_key=secret, worker_nice=0)
    assert explicit.effective_worker_nice == 0


def test_security_headers_on_static_files_and_api_answers(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from app.main import create_app
    from app.settings import Settings

    frontend = tmp_path / "frontend"
    frontend.mkdir()
    (frontend / "index.html").write_text("<p>hi</p>")
    s = Settings(data_dir=tmp_path / "var", environment="test", reaper_interval_s=0)
    with TestClient(create_app(s, frontend_dir=frontend)) as client:
        page = client.get("/")
        api = client.get("/api/v1/patients")
        docs = client.get("/docs")
    assert page.status_code == 200 and page.headers["Cache-Control"] == "no-cache"
    assert api.status_code == 401 and api.headers["Cache-Control"] == "no-store"
    for r in (page, api, docs):
        assert r.headers["X-Frame-Options"] == "DENY"
        assert r.headers["X-Content-Type-Options"] == "nosniff"
    assert "frame-ancestors 'none'" in page.headers["Content-Security-Policy"]
    assert "Content-Security-Policy" not in docs.headers


def test_an_upload_is_six_statements_in_one_transaction(settings, client, db) -> None:
    """Device (with its patient and AFO) by token, the duplicate check, then the session, its
    analysis (already marked dispatched), the audit entry and the device's last_seen_at: one
    commit, and the task message sent after it."""
    from sqlalchemy import event

    from app.db.engine import engine_for
    from app.db.models import Analysis, AuditEvent
    from tests.service_helpers import imu_csv, make_clinic
    from tests.unit.service.conftest import broker_messages

    engine = engine_for(settings.effective_database_url)
    statements: list[str] = []
    commits: list[int] = []

    def on_execute(_conn, _cursor, statement, *_args) -> None:
        table = re.search(r"\b(?:FROM|INTO|UPDATE)\s+(\w+)", statement)
        statements.append(f"{statement.split()[0]} {table.group(1) if table else '?'}")

    clinic = make_clinic(client, db, "Clinic S")
    event.listen(engine, "before_cursor_execute", on_execute)
    event.listen(engine, "commit", lambda _c: commits.append(1))
    try:
        r = client.post(
            "/api/v1/device/sessions",
            content=imu_csv(),
            headers={**clinic.device, "Content-Type": "text/csv"},
        )
    finally:
        event.remove(engine, "before_cursor_execute", on_execute)
    assert r.status_code == 202, r.text
    assert len(commits) == 1
    assert statements == [
        "SELECT devices",
        "SELECT sessions",
        "INSERT sessions",
        "INSERT analyses",
        "INSERT audit_events",
        "UPDATE devices",
    ], statements
    analysis = db.get(Analysis, uuid.UUID(r.json()["analysis_id"]))
    assert analysis is not None and analysis.dispatched_at is not None
    assert analysis.lease_expires_at is not None
    assert db.query(AuditEvent).filter_by(resource_id=r.json()["session_id"]).count() == 1
    assert len(broker_messages(settings)) == 1


def test_upload_answers_close_their_connection(client, db) -> None:
    """Accepted and duplicate uploads end their connection (the next upload is accepted by
    whichever API process is free); reads keep theirs."""
    from tests.service_helpers import imu_csv, make_clinic

    clinic = make_clinic(client, db, "Clinic C")
    headers = {**clinic.device, "Content-Type": "text/csv"}
    first = client.post("/api/v1/device/sessions", content=imu_csv(), headers=headers)
    again = client.post("/api/v1/device/sessions", content=imu_csv(), headers=headers)
    assert (first.status_code, again.status_code) == (202, 200)
    assert first.headers["connection"] == again.headers["connection"] == "close"
    analysis = first.json()["analysis_id"]
    read = client.get(f"/api/v1/analyses/{analysis}", headers=clinic.clinician)
    assert read.status_code == 200 and "connection" not in read.headers


def test_the_api_process_hands_the_gil_over_within_its_setting(tmp_path: Path) -> None:
    from app.main import create_app
    from app.settings import Settings

    before = sys.getswitchinterval()
    try:
        s = Settings(data_dir=tmp_path / "var", environment="test", gil_switch_interval_ms=0.75)
        create_app(s, frontend_dir=None)
        assert sys.getswitchinterval() == pytest.approx(0.00075)
        assert Settings().gil_switch_interval_ms == 0.5
    finally:
        sys.setswitchinterval(before)


def test_uploads_are_parsed_on_threads_below_the_process_priority(tmp_path: Path) -> None:
    import threading

    from app.api.routes.uploads import upload_executor
    from app.settings import Settings

    s = Settings(data_dir=tmp_path / "var", environment="test", upload_nice=3, upload_threads=2)
    pool = upload_executor(s)
    try:
        nice = pool.submit(
            lambda: os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
        ).result(timeout=30)
    finally:
        pool.shutdown()
    # this process's own nice unchanged; the kernel caps nice at 19 (a test run at nice 17+)
    assert nice == min(19, os.getpriority(os.PRIO_PROCESS, 0) + 3)
    assert Settings().upload_nice == 5


def test_freed_memory_is_kept_on_glibc_only_when_asked() -> None:
    import platform

    from app.main import keep_freed_memory
    from app.settings import Settings

    assert keep_freed_memory(0) is False
    assert keep_freed_memory(256) is (platform.libc_ver()[0] == "glibc")
    assert Settings().malloc_keep_mb == 256
