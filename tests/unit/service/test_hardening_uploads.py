"""Hostile uploads: each is refused with a problem body that names what is wrong, nothing is
stored, and a compression bomb or a huge nested document is refused within bounded memory."""

from __future__ import annotations

import gzip
import json
import tracemalloc
import zlib
from collections.abc import Iterator
from pathlib import Path

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given
from hypothesis import settings as hsettings
from hypothesis import strategies as st
from sqlalchemy.orm import Session

from app.db.engine import sessionmaker_for
from app.db.migrate import upgrade
from app.db.models import AuditEvent, GaitSession
from app.errors import InputError
from app.imu.io import load_session
from app.main import create_app
from app.settings import Settings
from tests.service_helpers import PATIENT, Clinic, imu_csv, make_clinic

LIMIT = 1_000_000
GOOD = imu_csv(seconds=6.0)


@pytest.fixture
def small(tmp_path: Path) -> Settings:
    s = Settings(
        data_dir=tmp_path / "var",
        environment="test",
        reaper_interval_s=0,
        max_upload_bytes=LIMIT,
    )
    s.ensure_dirs()
    upgrade(s.effective_database_url)
    return s


@pytest.fixture
def small_client(small: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(small, frontend_dir=None)) as c:
        yield c


@pytest.fixture
def small_db(small: Settings) -> Iterator[Session]:
    with sessionmaker_for(small.effective_database_url)() as session:
        yield session


@pytest.fixture
def clinic(small_client: TestClient, small_db: Session) -> Clinic:
    return make_clinic(small_client, small_db, "Clinic A")


def post(
    client: TestClient, clinic: Clinic, body: bytes | Iterator[bytes], ct: str, **headers: str
) -> object:
    return client.post(
        "/api/v1/device/sessions",
        content=body,
        headers={**clinic.device, "Content-Type": ct, **headers},
    )


def nothing_stored(db: Session, settings: Settings) -> None:
    db.expire_all()
    assert db.scalar(sa.select(sa.func.count()).select_from(GaitSession)) == 0
    assert not any(p.is_file() for p in settings.effective_storage_dir.rglob("*"))
    uploads = db.scalars(sa.select(AuditEvent).where(AuditEvent.resource_type == "Session")).all()
    assert uploads == []


def truncated_json() -> bytes:
    doc = json.dumps({"metadata": {"sample_rate_hz": 100}, "columns": ["t_s"], "rows": [[0.0]]})
    return doc.encode()[:-7]


CASES = {
    # name: (body, content type, extra headers, status, words the message must contain)
    "truncated CSV": (GOOD[: len(GOOD) // 2 + 5], "text/csv", {}, 422, "expected 7 values"),
    "truncated JSON": (truncated_json(), "application/json", {}, 422, "invalid JSON"),
    "UTF-16 CSV": (GOOD.decode().encode("utf-16"), "text/csv", {}, 422, "not UTF-8"),
    "Latin-1 bytes": (b"t_s,caf\xe9\n0,1\n", "text/csv", {}, 422, "not UTF-8"),
    "deeply nested JSON": (b"[" * 200_000 + b"]" * 200_000, "application/json", {}, 422, "nested"),
    "nested metadata": (
        b'{"metadata":' + b'{"a":' * 900 + b"1" + b"}" * 900 + b',"channels":{}}',
        "application/json",
        {},
        422,
        "nested deeper than 16 levels",
    ),
    "gzip without Content-Encoding": (
        gzip.compress(GOOD),
        "text/csv",
        {},
        415,
        "Content-Encoding: gzip",
    ),
    "unknown Content-Encoding": (GOOD, "text/csv", {"Content-Encoding": "br"}, 415, "'br'"),
    "not gzip data": (GOOD, "text/csv", {"Content-Encoding": "gzip"}, 400, "not valid gzip"),
    "truncated gzip": (
        gzip.compress(GOOD)[:-100],
        "text/csv",
        {"Content-Encoding": "gzip"},
        400,
        "truncated",
    ),
    "gzip with trailing garbage": (
        gzip.compress(GOOD) + b"this is trailing garbage not gzip",
        "text/csv",
        {"Content-Encoding": "gzip"},
        400,
        f"data after the end of the compressed stream (at byte {len(gzip.compress(GOOD))} of "
        f"the body) that is not another gzip member",
    ),
    "gzip with trailing zero padding": (
        gzip.compress(GOOD) + b"\0" * 512,
        "text/csv",
        {"Content-Encoding": "gzip"},
        400,
        "not another gzip member",
    ),
    "gzip with one trailing byte of a magic": (
        gzip.compress(GOOD) + b"\x1f",
        "text/csv",
        {"Content-Encoding": "gzip"},
        400,
        "not another gzip member",
    ),
    "gzip whose second member is truncated": (
        gzip.compress(GOOD[:1000]) + gzip.compress(GOOD[1000:])[:-30],
        "text/csv",
        {"Content-Encoding": "gzip"},
        400,
        "truncated",
    ),
    "deflate with trailing data": (
        zlib.compress(GOOD) + zlib.compress(GOOD),
        "text/csv",
        {"Content-Encoding": "deflate"},
        400,
        "not part of the deflate stream",
    ),
    "gzip bomb in the second member": (
        gzip.compress(GOOD) + gzip.compress(b"0" * (64 * LIMIT)),
        "text/csv",
        {"Content-Encoding": "gzip"},
        413,
        f"limit of {LIMIT} bytes",
    ),
    "oversize": (b"0" * (LIMIT + 1), "text/csv", {}, 413, f"limit of {LIMIT} bytes"),
    "gzip bomb": (
        gzip.compress(b"0" * (64 * LIMIT)),
        "text/csv",
        {"Content-Encoding": "gzip"},
        413,
        f"limit of {LIMIT} bytes",
    ),
    "deflate bomb": (
        zlib.compress(b"1," * (32 * LIMIT)),
        "text/csv",
        {"Content-Encoding": "deflate"},
        413,
        f"limit of {LIMIT} bytes",
    ),
    "wrong media type": (GOOD, "application/xml", {}, 415, "application/xml"),
    "data cell over csv's 128 KiB field limit": (
        GOOD.replace(b"\n0.100,", b"\n" + b"9" * 70_000 + b"x" * 70_000 + b",", 1),
        "text/csv",
        {},
        422,
        "row 12, column 't_s': not a number",
    ),
    "header cell over csv's 128 KiB field limit": (
        GOOD.replace(b"gyr_z_deg_s", b"gyr_z_deg_s," + b"x" * 140_000, 1),
        "text/csv",
        {},
        422,
        "row 1: the header row could not be read",
    ),
    "one absurd acceleration": (
        GOOD.replace(b"\n0.100,0.0499,0.1000,10.0933,", b"\n0.100,0.0499,0.1000,1e30,", 1),
        "text/csv",
        {},
        422,
        "row 12, column 'acc_z_m_s2': 1e+30 m/s^2 is outside [-2000, 2000]",
    ),
    "quoted number": (
        GOOD.replace(b"\n0.100,", b'\n"0.100",', 1), "text/csv", {}, 422,
        "row 12, column 't_s': quoted value",
    ),
    "full-width digits": (
        GOOD.replace(b"\n0.100,", "\n\uff10.100,".encode(), 1), "text/csv", {}, 422,
        "row 12, column 't_s': not a plain number",
    ),
    "start_time past year 9999 in UTC": (
        b"# start_time: 9999-12-31T23:00:00-05:00\n" + GOOD, "text/csv", {}, 422,
        "start_time '9999-12-31T23:00:00-05:00' cannot be expressed in UTC",
    ),
    "start_time before year 1 in UTC": (
        b"# start_time: 0001-01-01T00:00:00+05:00\n" + GOOD, "text/csv", {}, 422,
        "start_time '0001-01-01T00:00:00+05:00' cannot be expressed in UTC",
    ),
    "start_time before 1990": (
        b"# start_time: 1970-01-01T00:00:00Z\n" + GOOD, "text/csv", {}, 422,
        "not a plausible recording time",
    ),
    "multipart with Content-Encoding": (
        b"--x\r\n\r\n--x--\r\n",
        "multipart/form-data; boundary=x",
        {"Content-Encoding": "gzip"},
        415,
        "multipart",
    ),
    "a gzip file in a multipart part": (
        b'--x\r\nContent-Disposition: form-data; name="file"; filename="a.csv.gz"\r\n'
        b"Content-Type: application/gzip\r\n\r\n" + gzip.compress(GOOD) + b"\r\n--x--\r\n",
        "multipart/form-data; boundary=x",
        {},
        415,
        "a.csv.gz: the file is gzip-compressed",
    ),
    "gzip twice under Content-Encoding: gzip": (
        gzip.compress(gzip.compress(GOOD)),
        "text/csv",
        {"Content-Encoding": "gzip"},
        415,
        "gzip-compressed twice",
    ),
    "two files in one multipart body": (
        b'--x\r\nContent-Disposition: form-data; name="file"; filename="a.csv"\r\n\r\n'
        + GOOD + b'\r\n--x\r\nContent-Disposition: form-data; name="file"; filename="b.csv"'
        b"\r\n\r\n" + GOOD + b"\r\n--x--\r\n",
        "multipart/form-data; boundary=x",
        {},
        400,
        "unreadable multipart body: Too many files",
    ),
}


@pytest.mark.parametrize("name", list(CASES))
def test_bad_upload_is_refused_with_its_reason_and_nothing_is_stored(
    name: str, small_client: TestClient, small_db: Session, small: Settings, clinic: Clinic
) -> None:
    body, ct, headers, status, words = CASES[name]
    r = post(small_client, clinic, body, ct, **headers)
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    problem = r.json()
    assert problem["status"] == status
    assert words in problem["detail"], problem
    assert problem["errors"], problem
    nothing_stored(small_db, small)


def test_a_session_row_that_cannot_be_committed_leaves_no_stored_file(
    small: Settings, small_db: Session, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the database refusing the rows (here: a recording time no database can hold, past the
    # parser's check) must not leave the raw file in storage without its session
    from datetime import datetime, timedelta, timezone

    import app.api.service as service

    with TestClient(create_app(small, frontend_dir=None), raise_server_exceptions=False) as c:
        clinic = make_clinic(c, small_db, "Clinic A")
        beyond = datetime(9999, 12, 31, 23, tzinfo=timezone(timedelta(hours=-5)))
        monkeypatch.setattr(service, "_parse_recorded_at", lambda value: beyond)
        r = post(c, clinic, GOOD, "text/csv")
        assert r.status_code == 500
        nothing_stored(small_db, small)
        monkeypatch.undo()

        # the commit itself failing: the file stored just before it is removed again
        def failing_commit(self: Session) -> None:
            raise sa.exc.OperationalError("COMMIT", {}, Exception("disk I/O error"))

        monkeypatch.setattr(service.Session, "commit", failing_commit)
        r = post(c, clinic, GOOD, "text/csv")
        monkeypatch.undo()
        assert r.status_code >= 500
        nothing_stored(small_db, small)

        # and the upload goes through once the database is back
        assert post(c, clinic, GOOD, "text/csv").status_code == 202


def test_an_uncommitted_upload_keeps_a_file_another_session_refers_to(
    small: Settings, small_db: Session, monkeypatch: pytest.MonkeyPatch
) -> None:
    import app.api.service as service

    with TestClient(create_app(small, frontend_dir=None), raise_server_exceptions=False) as c:
        clinic = make_clinic(c, small_db, "Clinic A")
        assert post(c, clinic, GOOD, "text/csv").status_code == 202
        # a second patient of the same clinic uploads the same bytes; its commit fails
        pid = c.post(
            "/api/v1/patients", json={**PATIENT, "mrn": "MRN-002"}, headers=clinic.clinician
        ).json()["id"]
        afo = c.post(
            f"/api/v1/patients/{pid}/afos",
            json={"label": "a", "stiffness_nm_per_deg": 1.0},
            headers=clinic.clinician,
        ).json()["id"]
        token = c.post(
            f"/api/v1/patients/{pid}/devices",
            json={"serial": "IMU-2", "afo_id": afo},
            headers=clinic.clinician,
        ).json()["token"]

        def failing_commit(self: Session) -> None:
            raise sa.exc.OperationalError("COMMIT", {}, Exception("disk I/O error"))

        monkeypatch.setattr(service.Session, "commit", failing_commit)
        r = c.post(
            "/api/v1/device/sessions",
            content=GOOD,
            headers={"Authorization": f"Bearer {token}", "Content-Type": "text/csv"},
        )
        monkeypatch.undo()
        assert r.status_code >= 500
        stored = [p for p in small.effective_storage_dir.rglob("*") if p.is_file()]
        assert [p.read_bytes() for p in stored] == [GOOD]


def test_oversize_streamed_without_content_length_is_cut_at_the_limit(
    small_client: TestClient, small_db: Session, small: Settings, clinic: Clinic
) -> None:
    sent = 0

    def chunks() -> Iterator[bytes]:
        nonlocal sent
        for _ in range(64):
            sent += 1
            yield b"0" * 65536

    r = post(small_client, clinic, chunks(), "text/csv")
    assert r.status_code == 413, r.text
    assert f"limit of {LIMIT} bytes" in r.json()["detail"]
    nothing_stored(small_db, small)


def test_a_chunked_multipart_body_over_the_limit_is_not_read_on() -> None:
    """Without a Content-Length the multipart parser would read (and spool to disk) the whole
    body before the part's size is checked: the body is cut where it passes the limit, and
    what follows is never received."""
    import asyncio
    from concurrent.futures import ThreadPoolExecutor

    from starlette.requests import Request

    from app.api.problems import ApiError
    from app.api.routes.uploads import MULTIPART_SLACK, _body_of

    chunk = 65536
    pulled = 0

    async def receive() -> dict[str, object]:
        nonlocal pulled
        pulled += 1
        body = (b'--x\r\nContent-Disposition: form-data; name="file"; filename="a.csv"\r\n\r\n'
                if pulled == 1 else b"0" * chunk)
        return {"type": "http.request", "body": body, "more_body": pulled < 10_000}

    scope = {"type": "http", "method": "POST", "path": "/", "query_string": b"",
             "headers": [(b"content-type", b"multipart/form-data; boundary=x")]}
    # in a thread of its own: the suite may leave an event loop running in this one
    with ThreadPoolExecutor(1) as thread, pytest.raises(ApiError) as err:
        thread.submit(asyncio.run, _body_of(Request(scope, receive), LIMIT)).result()
    assert err.value.status == 413 and f"limit of {LIMIT} bytes" in err.value.detail
    assert pulled <= (LIMIT + MULTIPART_SLACK) // chunk + 2  # not the 655 MB offered


@pytest.mark.parametrize("name", ["gzip bomb", "deflate bomb", "deeply nested JSON", "oversize"])
def test_rejection_memory_is_bounded_by_the_limit_not_the_payload(
    name: str, small_client: TestClient, clinic: Clinic
) -> None:
    body, ct, headers, status, _ = CASES[name]
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        r = post(small_client, clinic, body, ct, **headers)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert r.status_code == status
    # the bombs inflate to 32-64 MB; the service never holds more than a few times the limit
    assert peak < 8 * LIMIT + 4 * len(body), f"peak {peak / 1e6:.1f} MB"


def test_gzip_upload_is_stored_decompressed_and_deduplicated_with_the_plain_one(
    small_client: TestClient, small_db: Session, small: Settings, clinic: Clinic
) -> None:
    first = post(
        small_client, clinic, gzip.compress(GOOD), "text/csv", **{"Content-Encoding": "gzip"}
    )
    assert first.status_code == 202, first.text
    again = post(small_client, clinic, GOOD, "text/csv")
    assert again.status_code == 200 and again.json()["duplicate"] is True
    assert again.json()["session_id"] == first.json()["session_id"]
    stored = list(p for p in small.effective_storage_dir.rglob("*") if p.is_file())
    assert [p.read_bytes() for p in stored] == [GOOD]


@pytest.mark.parametrize("chunk", [1, 7, 65536])
def test_a_multi_member_gzip_upload_is_inflated_whole(
    chunk: int, small_client: TestClient, small_db: Session, small: Settings, clinic: Clinic
) -> None:
    lines = GOOD.splitlines(keepends=True)
    # three members, as `cat a.gz b.gz c.gz` (or a logger appending to a .gz) writes them
    body = b"".join(gzip.compress(b"".join(part)) for part in (lines[:301], lines[301:450],
                                                                 lines[450:]))

    def chunks() -> Iterator[bytes]:
        for i in range(0, len(body), chunk):
            yield body[i : i + chunk]

    r = post(small_client, clinic, chunks(), "text/csv", **{"Content-Encoding": "gzip"})
    assert r.status_code == 202, r.text
    detail = small_client.get(f"/api/v1/sessions/{r.json()['session_id']}",
                              headers=clinic.clinician).json()
    assert detail["meta"]["n_samples"] == len(lines) - 1
    assert detail["size_bytes"] == len(GOOD)
    stored = [p for p in small.effective_storage_dir.rglob("*") if p.is_file()]
    assert [p.read_bytes() for p in stored] == [GOOD]


# ------------------------------------------------------------------ parser fuzzing (JSON side)
json_values = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=False) | st.integers() | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=40,
)


@hsettings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    doc=st.fixed_dictionaries(
        {},
        optional={
            "metadata": json_values,
            "channels": json_values,
            "columns": json_values,
            "rows": json_values,
        },
    )
    | json_values
)
def test_any_json_document_is_parsed_or_refused_with_an_input_error(doc: object) -> None:
    raw = json.dumps(doc).encode()
    try:
        session = load_session(raw, source_name="fuzz.json", content_type="application/json")
    except InputError as exc:
        assert str(exc)
    else:
        assert session.n_samples > 0


@hsettings(max_examples=150, deadline=None)
@given(cut=st.integers(min_value=1, max_value=len(GOOD) - 1), junk=st.binary(max_size=16))
def test_any_truncated_or_corrupted_csv_is_parsed_or_refused_with_an_input_error(
    cut: int, junk: bytes
) -> None:
    raw = GOOD[:cut] + junk
    try:
        session = load_session(raw, source_name="fuzz.csv", content_type="text/csv")
    except InputError as exc:
        assert str(exc)
    else:
        assert session.n_samples > 0


def test_a_session_from_the_other_side_than_the_patients_afo_is_refused_at_upload(
    small_client: TestClient, small_db: Session, small: Settings, clinic: Clinic
) -> None:
    # the patient's AFO is on the left (tests.service_helpers.PATIENT)
    r = post(small_client, clinic, b"# side: right\n" + GOOD, "text/csv")
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    problem = r.json()
    assert "recorded on the right side" in problem["detail"]
    assert "AFO is on the left" in problem["detail"]
    assert [(e["field"], e["row"]) for e in problem["errors"]] == [("side", 1)]  # its line
    nothing_stored(small_db, small)
    # a JSON session's metadata is named by its path, as the schema's problems name it
    lines = GOOD.decode().split()
    doc = {
        "format": "afogait-imu-session", "version": 1,
        "metadata": {"sample_rate_hz": 100, "placement": "afo_calf", "side": "right"},
        "columns": lines[0].split(","),
        "rows": [[float(x) for x in line.split(",")] for line in lines[1:]],
    }
    r = post(small_client, clinic, json.dumps(doc).encode(), "application/json")
    assert r.status_code == 422, r.text
    assert [(e["field"], e["row"]) for e in r.json()["errors"]] == [("metadata.side", None)]
    nothing_stored(small_db, small)
    r = post(small_client, clinic, b"# side: left\n" + GOOD, "text/csv")
    assert r.status_code == 202, r.text


def test_a_session_whose_metadata_holds_a_control_character_is_refused_by_field(
    small_client: TestClient, small_db: Session, small: Settings, clinic: Clinic
) -> None:
    """A NUL in the device serial (which PostgreSQL cannot store in a text or jsonb value)
    or an escape sequence in the firmware name: 422 naming the field and its line, nothing
    stored."""
    for line, field in ((b"# device_serial: IMU\x00-1\n", "device_serial"),
                        (b"# firmware: v1\x1b[31m\n", "firmware")):
        r = post(small_client, clinic, line + GOOD, "text/csv")
        assert r.status_code == 422, r.text
        problem = r.json()
        assert "control character U+00" in problem["detail"]
        assert [(e["field"], e["row"]) for e in problem["errors"]] == [(field, 1)]
        nothing_stored(small_db, small)
    lines = GOOD.decode().split()
    doc = {
        "format": "afogait-imu-session", "version": 1,
        "metadata": {"sample_rate_hz": 100, "placement": "afo_calf",
                     "device_serial": "IMU\u0000-1"},
        "columns": lines[0].split(","),
        "rows": [[float(x) for x in line.split(",")] for line in lines[1:]],
    }
    r = post(small_client, clinic, json.dumps(doc).encode(), "application/json")
    assert r.status_code == 422, r.text
    assert [(e["field"], e["row"]) for e in r.json()["errors"]] == [
        ("metadata.device_serial", None)]
    nothing_stored(small_db, small)
