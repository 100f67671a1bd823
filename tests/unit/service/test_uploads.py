"""Device uploads: stored immutably with their sha256, queued after the commit, idempotent,
and every bad upload a 4xx problem that names the problem with nothing stored."""

from __future__ import annotations

import hashlib
import json
import uuid
from pathlib import Path

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db.models import Analysis, GaitSession
from app.main import create_app
from app.settings import Settings
from tests.service_helpers import imu_csv, make_clinic
from tests.unit.service.conftest import broker_messages

URL = "/api/v1/device/sessions"


def stored_files(settings: Settings) -> list[Path]:
    return [p for p in settings.effective_storage_dir.rglob("*") if p.is_file()]


def test_upload_is_stored_hashed_and_queued_after_commit(
    client: TestClient, db: Session, settings: Settings
) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    raw = imu_csv()
    r = client.post(URL, content=raw, headers={**clinic.device, "Content-Type": "text/csv"})
    assert r.status_code == 202, r.text
    body = r.json()
    assert body["status"] == "queued" and body["duplicate"] is False
    session = db.get(GaitSession, uuid.UUID(body["session_id"]))
    assert session is not None
    assert session.sha256 == hashlib.sha256(raw).hexdigest()
    assert session.size_bytes == len(raw)
    assert session.meta["n_samples"] == 600
    files = stored_files(settings)
    assert len(files) == 1 and files[0].read_bytes() == raw
    assert files[0].name == session.sha256
    analysis = db.scalar(sa.select(Analysis).where(Analysis.session_id == session.id))
    assert analysis is not None and analysis.status == "queued"
    assert analysis.dispatched_at is not None
    assert analysis.parameters["k_afo_nm_per_deg"] == 1.2
    assert analysis.parameters["afo_side"] == "left"
    messages = broker_messages(settings)
    assert len(messages) == 1
    envelope = json.loads(messages[0].read_text())
    assert envelope["headers"]["task"] == "afogait.analyze_session"
    assert body["analysis_id"] in envelope["headers"]["argsrepr"]


def test_same_content_or_same_key_returns_the_existing_session(
    client: TestClient, db: Session, settings: Settings
) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    headers = {**clinic.device, "Content-Type": "text/csv", "Idempotency-Key": "walk-1"}
    first = client.post(URL, content=imu_csv(), headers=headers)
    assert first.status_code == 202
    again = client.post(URL, content=imu_csv(), headers=headers)
    assert again.status_code == 200
    assert again.json()["session_id"] == first.json()["session_id"]
    assert again.json()["analysis_id"] == first.json()["analysis_id"]
    assert again.json()["duplicate"] is True
    same_bytes_new_key = client.post(
        URL, content=imu_csv(), headers={**headers, "Idempotency-Key": "walk-2"}
    )
    assert same_bytes_new_key.status_code == 200
    assert same_bytes_new_key.json()["session_id"] == first.json()["session_id"]
    other = client.post(
        URL, content=imu_csv(phase=1.0), headers={**clinic.device, "Content-Type": "text/csv"}
    )
    assert other.status_code == 202
    assert db.scalar(sa.select(sa.func.count()).select_from(GaitSession)) == 2
    assert len(broker_messages(settings)) == 2


def test_reusing_a_key_for_different_content_is_refused(
    client: TestClient, db: Session, settings: Settings
) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    headers = {**clinic.device, "Content-Type": "text/csv", "Idempotency-Key": "k"}
    assert client.post(URL, content=imu_csv(), headers=headers).status_code == 202
    r = client.post(URL, content=imu_csv(phase=2.0), headers=headers)
    assert r.status_code == 422
    assert r.headers["content-type"] == "application/problem+json"
    assert r.json()["errors"][0]["field"] == "Idempotency-Key"
    assert db.scalar(sa.select(sa.func.count()).select_from(GaitSession)) == 1
    assert len(stored_files(settings)) == 1


def test_multipart_upload(client: TestClient, db: Session) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    r = client.post(URL, files={"file": ("walk.csv", imu_csv(), "text/csv")}, headers=clinic.device)
    assert r.status_code == 202, r.text
    session = db.get(GaitSession, uuid.UUID(r.json()["session_id"]))
    assert session is not None and session.source_name == "walk.csv"


def test_an_uploaded_file_name_keeps_neither_folders_nor_control_characters(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    body = (b'--xx\r\nContent-Disposition: form-data; name="file"; '
            b'filename="../up/wa\x07lk\x1b[31m.csv"\r\nContent-Type: text/csv\r\n\r\n'
            + imu_csv() + b"\r\n--xx--\r\n")
    r = client.post(URL, content=body, headers={
        **clinic.device, "Content-Type": "multipart/form-data; boundary=xx"})
    assert r.status_code == 202, r.text
    session = db.get(GaitSession, uuid.UUID(r.json()["session_id"]))
    assert session is not None and session.source_name == "walk[31m.csv"


BAD_UPLOADS = [
    # (content type, body, status, text the problem must contain)
    ("text/csv", b"t_s,acc,gyr\n0,1,2\n", 422, "column 'acc'"),
    ("text/csv", b"", 422, "empty"),
    ("text/csv", b"\xff\xfe\x00garbage", 422, "not UTF-8"),
    ("application/json", b'{"samples": [1, 2', 422, "session.json"),
    ("text/csv", imu_csv(seconds=1.0), 422, "session.csv"),
    ("application/pdf", b"%PDF-1.4", 415, "application/pdf"),
    (
        "multipart/form-data; boundary=xx",
        b'--xx\r\nContent-Disposition: form-data; name="other"\r\n\r\nv\r\n--xx--\r\n',
        422,
        "'file'",
    ),
]


@pytest.mark.parametrize(("content_type", "body", "status", "needle"), BAD_UPLOADS)
def test_bad_upload_is_a_problem_and_nothing_is_stored(
    client: TestClient,
    db: Session,
    settings: Settings,
    content_type: str,
    body: bytes,
    status: int,
    needle: str,
) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    r = client.post(URL, content=body, headers={**clinic.device, "Content-Type": content_type})
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == "application/problem+json"
    problem = r.json()
    assert problem["status"] == status
    assert needle in problem["detail"], problem
    assert "Traceback" not in r.text
    assert db.scalar(sa.select(sa.func.count()).select_from(GaitSession)) == 0
    assert db.scalar(sa.select(sa.func.count()).select_from(Analysis)) == 0
    assert stored_files(settings) == []
    assert broker_messages(settings) == []


def test_oversize_upload_is_413(settings: Settings, db: Session) -> None:
    small = settings.model_copy(update={"max_upload_bytes": 10_000})
    with TestClient(create_app(small, frontend_dir=None)) as client:
        clinic = make_clinic(client, db, "Clinic A")
        r = client.post(
            URL, content=imu_csv(), headers={**clinic.device, "Content-Type": "text/csv"}
        )
        assert r.status_code == 413
        assert r.json()["errors"][0]["field"] == "body"
        assert stored_files(small) == []


def test_revoked_device_cannot_upload(client: TestClient, db: Session) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    r = client.post(f"/api/v1/devices/{clinic.device_id}/revoke", headers=clinic.clinician)
    assert r.status_code == 200 and r.json()["revoked_at"] is not None
    r = client.post(URL, content=imu_csv(), headers={**clinic.device, "Content-Type": "text/csv"})
    assert r.status_code == 401


def test_clinician_upload_on_behalf_of_a_device_is_audited_as_the_clinician(
    client: TestClient, db: Session
) -> None:
    from app.db.models import AuditEvent

    clinic = make_clinic(client, db, "Clinic A")
    url = f"/api/v1/devices/{clinic.device_id}/sessions"
    r = client.post(
        url, files={"file": ("walk.csv", imu_csv(), "text/csv")}, headers=clinic.clinician
    )
    assert r.status_code == 202, r.text
    event = db.scalar(sa.select(AuditEvent).where(AuditEvent.resource_type == "Session"))
    assert event is not None and event.actor_kind == "user"
    client.post(f"/api/v1/devices/{clinic.device_id}/revoke", headers=clinic.clinician)
    r = client.post(
        url, files={"file": ("walk.csv", imu_csv(phase=1.0), "text/csv")}, headers=clinic.clinician
    )
    assert r.status_code == 409


def test_an_upload_for_an_afo_outside_the_models_range_is_refused_and_nothing_stored(
    client: TestClient, db: Session, settings: Settings
) -> None:
    """An AFO stored before the API bounded the stiffness to the model's 0-20 Nm/deg: its
    sessions could only fail in the worker, so the upload says so at once."""
    from app.db.models import Afo

    clinic = make_clinic(client, db, "Clinic A")
    afo = db.scalars(sa.select(Afo)).one()
    afo.stiffness_nm_per_deg = 30.0
    db.commit()
    before = stored_files(settings)
    r = client.post(URL, content=imu_csv(), headers={**clinic.device, "Content-Type": "text/csv"})
    assert r.status_code == 422, r.text
    body = r.json()
    assert "30 Nm/deg" in body["detail"] and "0-20" in body["detail"]
    assert body["errors"][0]["field"] == "stiffness_nm_per_deg"
    assert db.scalars(sa.select(GaitSession)).all() == []
    assert stored_files(settings) == before


@pytest.mark.parametrize(
    ("start_time", "recorded_at"),
    [
        ("2026-03-01T10:00:00", "2026-03-01T10:00:00Z"),  # no offset: UTC (was: dropped)
        ("2026-03-01T10:00", "2026-03-01T10:00:00Z"),
        ("2026-03-01T11:00:00+01:00", "2026-03-01T10:00:00Z"),
        ("2026-03-01T10:00:00Z", "2026-03-01T10:00:00Z"),
    ],
)
@pytest.mark.parametrize("form", ["csv", "json"])
def test_a_start_time_is_stored_as_recorded_at_in_utc_with_or_without_an_offset(
    client: TestClient, db: Session, start_time: str, recorded_at: str, form: str
) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    raw = f"# start_time: {start_time}\n".encode() + imu_csv()
    content_type = "text/csv"
    if form == "json":
        rows = [[float(x) for x in line.split(",")] for line in imu_csv().decode().split()[1:]]
        raw = json.dumps({
            "format": "afogait-imu-session", "version": 1,
            "metadata": {"sample_rate_hz": 100, "placement": "afo_calf", "start_time": start_time},
            "columns": imu_csv().decode().split()[0].split(","), "rows": rows,
        }).encode()
        content_type = "application/json"
    r = client.post(URL, content=raw, headers={**clinic.device, "Content-Type": content_type})
    assert r.status_code == 202, r.text
    sid = r.json()["session_id"]
    detail = client.get(f"/api/v1/sessions/{sid}", headers=clinic.clinician).json()
    assert detail["recorded_at"] == recorded_at
    assert detail["meta"]["device"]["start_time"] == start_time  # the text as given, kept


@pytest.mark.parametrize("start_time", ["2026-03-01", "20260301", "2026-W09-7"])
def test_a_start_time_without_a_time_of_day_is_refused_naming_it(
    client: TestClient, db: Session, settings: Settings, start_time: str
) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    raw = f"# start_time: {start_time}\n".encode() + imu_csv()
    r = client.post(URL, content=raw, headers={**clinic.device, "Content-Type": "text/csv"})
    assert r.status_code == 422, r.text
    problem = r.json()["errors"][0]
    assert problem["field"] == "start_time"
    assert "is a date without a time of day" in problem["message"]
    assert db.scalar(sa.select(sa.func.count()).select_from(GaitSession)) == 0
    assert stored_files(settings) == []


@pytest.mark.parametrize(
    ("disposition", "stored"),
    [
        (b"attachment; filename*=UTF-8''na%C3%AFve%20walk.csv", "na\u00efve walk.csv"),
        ('attachment; filename="na\u00efve.csv"'.encode(), "na\u00efve.csv"),  # raw UTF-8
        ('attachment; filename="na\u00efve.csv"'.encode("latin-1"), "na\u00efve.csv"),
        (b"attachment; filename=\"walk.csv\"; filename*=UTF-8''w%C3%A4lk.csv", "w\u00e4lk.csv"),
        (b"attachment; filename*=UTF-8''w%C3%A4lk.csv; filename=\"walk.csv\"", "w\u00e4lk.csv"),
        (b"attachment; filename*=ISO-8859-1''w%E4lk.csv", "w\u00e4lk.csv"),
        (b"attachment; filename*=UTF-8''..%2Fup%2Fwa%07lk.csv", "walk.csv"),
        (b'attachment; filename="C:\\\\up\\\\a \\"b\\".csv"', 'a "b".csv'),
        (b"attachment; filename=walk;x.csv", "walk"),
        (b'attachment; filename="walk;x.csv"', "walk;x.csv"),
        (b"attachment", "session.csv"),
        (b'attachment; filename=""', "session.csv"),
        # bidi controls and the other format characters (Unicode Cf) are dropped, so a name
        # cannot show reversed in the dashboard ('walk<U+202E>vsc.csv' as 'walkcsv.csv')
        (b"attachment; filename*=UTF-8''walk%E2%80%AEvsc.csv", "walkvsc.csv"),
        ('attachment; filename="report\u202efdp.exe.csv"'.encode(), "reportfdp.exe.csv"),
        (b"attachment; filename*=UTF-8''%E2%81%A7walk%E2%81%A9%E2%80%8F.csv", "walk.csv"),
        (b"attachment; filename*=UTF-8''%EF%BB%BFwa%E2%80%8Blk%C2%AD.csv", "walk.csv"),
        (b"attachment; filename*=UTF-8''%E2%80%AE", "session.csv"),  # nothing left
        # a space of another kind is a plain space, not dropped (the words stay apart)
        (b"attachment; filename*=UTF-8''left%C2%A0walk%E3%80%80two.csv", "left walk two.csv"),
    ],
)
def test_the_content_disposition_file_name_is_decoded_and_kept_without_folders(
    client: TestClient, db: Session, disposition: bytes, stored: str
) -> None:
    clinic = make_clinic(client, db, "Clinic A")
    headers = [
        (b"Authorization", clinic.device["Authorization"].encode()),
        (b"Content-Type", b"text/csv"),
        (b"Content-Disposition", disposition),
    ]
    r = client.post(URL, content=imu_csv(), headers=headers)
    assert r.status_code == 202, r.text
    detail = client.get(f"/api/v1/sessions/{r.json()['session_id']}", headers=clinic.clinician)
    assert detail.json()["source_name"] == stored


@pytest.mark.parametrize(
    ("body", "column"),
    [(b"[" * 100_000, 17),  # the bracket that opens level 17
     (b'{"a":' * 100_000, 81),
     (b'{"metadata": ' + b'{"a": ' * 50_000 + b"1" + b"}" * 50_000 + b', "channels": {}}', 104)],
)
def test_a_session_nested_deeper_than_the_json_parser_follows_is_refused_naming_the_file(
    client: TestClient, db: Session, settings: Settings, body: bytes, column: int
) -> None:
    """The JSON loader's RecursionError is a 422 naming the file, the line and column where
    the document passes the 16 levels a session may have; nothing is stored."""
    clinic = make_clinic(client, db, "Clinic A")
    r = client.post(URL, content=body, headers={
        **clinic.device, "Content-Type": "application/json",
        "Content-Disposition": 'attachment; filename="walk.json"'})
    assert r.status_code == 422, r.text
    message = f"JSON is nested deeper than 16 levels at line 1, column {column}"
    assert r.json()["errors"] == [{"message": message, "field": None, "row": 1,
                                   "column": str(column), "source": "walk.json"}]
    assert r.json()["detail"] == f"walk.json, row 1, column '{column}': {message}"
    assert db.scalar(sa.select(sa.func.count()).select_from(GaitSession)) == 0
    assert stored_files(settings) == []


def test_a_declared_charset_reaches_the_parser_and_a_non_utf8_one_is_refused(
    client: TestClient, db: Session, settings: Settings
) -> None:
    """The body's ``charset`` goes with its media type to the parser: UTF-8 is stored as
    declared; another charset on a file that is not plain ASCII is a 415 on content_type, with
    nothing stored (it was read as UTF-8 whatever the label said)."""
    clinic = make_clinic(client, db, "Clinic Charset")
    latin = "# firmware: caf\u00e9\n".encode() + imu_csv(phase=0.3)
    r = client.post(URL, content=latin, headers={
        **clinic.device, "Content-Type": "text/csv; charset=ISO-8859-1"})
    assert r.status_code == 415, r.text
    problem = r.json()
    assert problem["errors"][0]["field"] == "content_type"
    assert "declares charset=iso-8859-1" in problem["detail"]
    assert "in iso-8859-1 this file's bytes mean other characters" in problem["detail"]
    assert db.scalars(sa.select(GaitSession)).all() == [] and stored_files(settings) == []
    r = client.post(URL, content=latin, headers={
        **clinic.device, "Content-Type": 'text/csv; charset="utf-8"'})
    assert r.status_code == 202, r.text
    session = db.get(GaitSession, uuid.UUID(r.json()["session_id"]))
    assert session is not None and session.content_type == "text/csv; charset=utf-8"
