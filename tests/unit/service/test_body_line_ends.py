"""A JSON body's refusal names the same line and column whether its lines end at LF, CRLF or
CR (app.text_position, as the IMU loader counts): only the character or byte offset, which
counts the CR of a CRLF too, differs."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from tests.service_helpers import make_clinic
from tests.unit.service.test_request_bodies import JSON, assert_validation

ENDINGS = pytest.mark.parametrize("ending", ["\n", "\r\n", "\r"], ids=["LF", "CRLF", "CR"])


def _refused(client: TestClient, db: Session, raw: bytes, message: str) -> None:
    clinic = make_clinic(client, db, "Clinic L")
    r = client.post("/api/v1/patients", content=raw, headers={**clinic.clinician, **JSON})
    assert_validation(r, [("body", message)])


@ENDINGS
def test_malformed_json_is_placed_on_the_same_line_whatever_the_line_ends(
    client: TestClient, db: Session, ending: str
) -> None:
    raw = f'{{"mrn": "a",{ending} "display_name": }}'.encode()
    _refused(client, db, raw, f"malformed JSON at character {29 + len(ending)}: Expecting "
                              "value (line 2, column 18)")  # fmt: skip


@ENDINGS
def test_a_bad_byte_is_placed_on_the_same_line_whatever_the_line_ends(
    client: TestClient, db: Session, ending: str
) -> None:
    raw = b'{"mrn": "M\xc3\xbcller",' + ending.encode() + b' "display_name": "\xc3("}'
    _refused(client, db, raw, f"not valid UTF-8 at byte {36 + len(ending)} (0xC3): invalid "
                              "continuation byte (line 2, column 19)")  # fmt: skip


@ENDINGS
def test_too_deep_a_body_is_placed_on_the_same_line_whatever_the_line_ends(
    client: TestClient, db: Session, ending: str
) -> None:
    raw = b'{"mrn": "[{[{",' + ending.encode() + b' "x": ' + b"[" * 5_000
    _refused(client, db, raw, f"nested too deeply at byte {120 + len(ending)} (line 2, column "
                              "106): an array or object opens there at depth 101, and the body "
                              "is nested deeper than the JSON parser can follow")  # fmt: skip


def test_a_body_on_one_line_is_placed_by_its_offset_alone(client: TestClient, db: Session) -> None:
    _refused(
        client,
        db,
        b'{"mrn": "a", "display_name": }',
        "malformed JSON at character 29: Expecting value",
    )


def test_a_bad_byte_after_encoded_lone_surrogates_is_placed_at_its_character_column(
    client: TestClient, db: Session
) -> None:
    """json.loads decodes a body with 'surrogatepass', so a UTF-8-encoded lone surrogate
    (ED A0 80, three bytes) is one character of the text it parses: the column of a bad byte
    after two of them counts each once (it counted each as the three replacement characters
    of its bytes: column 36)."""
    raw = b'{"mrn": 1,\n "display_name": "\xed\xa0\x80\xed\xa0\x80", "sex": "\xff"}'
    _refused(client, db, raw, "not valid UTF-8 at byte 46 (0xFF): invalid start byte (line 2, "
                              "column 32)")  # fmt: skip
