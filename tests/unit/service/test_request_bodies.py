"""JSON request bodies refused as documents (bytes not in their encoding, a key named twice) and
text fields refused for characters a reader cannot see: each a 422 validation problem naming
the field and where in it, and nothing written."""

from __future__ import annotations

import json
from typing import Any

import pytest
from fastapi import Depends, FastAPI
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.api.problems import TYPE_BASE, install, refuse_duplicate_keys
from app.db.models import Afo, Patient
from tests.service_helpers import PATIENT, make_clinic
from tests.unit.service.test_api import assert_problem
from tests.unit.service.test_hardening_inputs import SIMULATE, _count

JSON = {"Content-Type": "application/json"}


def assert_validation(r: Any, errors: list[tuple[str, str]]) -> dict[str, Any]:
    """A 422 validation problem whose errors are exactly ``errors`` ((field, message), body
    fields), its detail their "field: message" joined."""
    problem = assert_problem(r, 422)
    assert problem["type"] == TYPE_BASE + "validation"
    assert problem["title"] == "Unprocessable Content"
    got = [(e["field"], e["message"]) for e in problem["errors"]]
    assert got == errors, problem
    assert {e["source"] for e in problem["errors"]} == {"body"}
    assert problem["detail"] == "; ".join(f"{f}: {m}" for f, m in errors)
    return problem


def _refused_as_patient_bodies(
    client: TestClient, db: Session, raw: bytes, message: str
) -> dict[str, str]:
    """``raw`` sent as a new patient and as a patient's change is refused with ``message`` on
    the field ``body``, and no patient is added; the clinician's JSON headers."""
    clinic = make_clinic(client, db, "Clinic E")
    before = _count(db, Patient)
    h = {**clinic.clinician, **JSON}
    assert_validation(client.post("/api/v1/patients", content=raw, headers=h),
                      [("body", message)])
    assert _count(db, Patient) == before
    r = client.patch(f"/api/v1/patients/{clinic.patient_id}", content=raw, headers=h)
    assert_validation(r, [("body", message)])
    return h


# -- bytes that are not UTF-8 ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("raw", "message"),
    [(b'{"name": "\xff"}', "not valid UTF-8 at byte 10 (0xFF): invalid start byte"),
     (b'{"mrn": "\xe2\x82"}', "not valid UTF-8 at byte 9 (0xE2): invalid continuation byte"),
     (b'{"mrn": "caf\xe9"}', "not valid UTF-8 at byte 12 (0xE9): invalid continuation byte"),
     (b'{"mrn": "caf\xc3', "not valid UTF-8 at byte 12 (0xC3): unexpected end of data"),
     # the offset counts bytes, the column characters (the u-umlaut is two bytes, one column)
     (b'{"mrn": "M\xc3\xbcller",\n "display_name": "\xc3("}',
      "not valid UTF-8 at byte 37 (0xC3): invalid continuation byte (line 2, column 19)"),
     # after a byte order mark: still the offset in the body as sent
     (b'\xef\xbb\xbf{"mrn": "\xff"}', "not valid UTF-8 at byte 12 (0xFF): invalid start byte")],
)
def test_a_body_that_is_not_utf8_names_the_first_bad_byte_on_the_field_body(
    client: TestClient, db: Session, raw: bytes, message: str
) -> None:
    h = _refused_as_patient_bodies(client, db, raw, message)
    r = client.post("/api/v1/simulate", content=b'{"sex": "\xff"}', headers=h)
    assert_validation(r, [("body", "not valid UTF-8 at byte 9 (0xFF): invalid start byte")])


# -- nested deeper than the JSON parser follows ------------------------------------------------

DEEP = ("nested too deeply at byte {}: an array or object opens there at depth 101, and the "
        "body is nested deeper than the JSON parser can follow")


@pytest.mark.parametrize(
    ("raw", "message"),
    [(b"[" * 100_000, DEEP.format(100)),
     (b'{"a":' * 100_000, DEEP.format(500)),
     (b'{"a": ' * 50_000 + b"1" + b"}" * 50_000, DEEP.format(600)),
     # brackets in strings are not counted; a body of several lines gets the line and column
     (b'{"mrn": "[{[{",\n "x": ' + b"[" * 5_000,
      DEEP.format(121).replace("121:", "121 (line 2, column 106):")),
     # the byte offset in the body as sent: after a byte order mark, in UTF-16
     (b"\xef\xbb\xbf" + b"[" * 5_000, DEEP.format(103)),
     ('{"mrn": "\u00e9", "x": '.encode("utf-16-le") + "[".encode("utf-16-le") * 5_000,
      DEEP.format(2 * (18 + 99)))],
)
def test_a_body_nested_deeper_than_the_parser_follows_names_the_byte_on_the_field_body(
    client: TestClient, db: Session, raw: bytes, message: str
) -> None:
    """Python's JSON parser gives up on such a body with a RecursionError (it was Starlette's
    bare 400 'There was an error parsing the body'); nothing is written."""
    h = _refused_as_patient_bodies(client, db, raw, message)
    assert_validation(client.post("/api/v1/simulate", content=raw, headers=h),
                      [("body", message)])


def test_a_body_nested_deeply_but_within_the_parser_is_read_as_any_other(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Clinic S")
    r = client.post("/api/v1/patients", content=b"[" * 300 + b"]" * 300,
                    headers={**clinic.clinician, **JSON})
    assert_validation(r, [("body", "Input should be a valid dictionary or object to extract "
                                   "fields from")])


# -- a key named twice -------------------------------------------------------------------------

DUPLICATE = "duplicate key: named {} times in one object (a key may appear once)"


def test_a_key_named_twice_is_refused_not_the_last_one_kept(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Clinic D")
    h = {**clinic.clinician, **JSON}
    before = _count(db, Patient)
    body = json.dumps({**PATIENT, "mrn": "MRN-D1"})
    raw = body.replace('"mrn": "MRN-D1"', '"mrn": "A1", "mrn": "B2"')
    assert_validation(client.post("/api/v1/patients", content=raw, headers=h),
                      [("mrn", DUPLICATE.format(2))])
    # every duplicated key once, in the order of the body, with its count
    raw = raw.replace('"sex": "female"', '"sex": "female", "sex": "male", "sex": "female"')
    assert_validation(client.post("/api/v1/patients", content=raw, headers=h),
                      [("mrn", DUPLICATE.format(2)), ("sex", DUPLICATE.format(3))])
    assert _count(db, Patient) == before
    r = client.patch(f"/api/v1/patients/{clinic.patient_id}",
                     content='{"mass_kg": 70, "mass_kg": 90}', headers=h)
    assert_validation(r, [("mass_kg", DUPLICATE.format(2))])
    assert client.get(f"/api/v1/patients/{clinic.patient_id}",
                      headers=h).json()["mass_kg"] == PATIENT["mass_kg"]
    afos = _count(db, Afo)
    r = client.post(f"/api/v1/patients/{clinic.patient_id}/afos", headers=h,
                    content='{"label": "a", "stiffness_nm_per_deg": 1, "label": "b"}')
    assert_validation(r, [("label", DUPLICATE.format(2))])
    assert _count(db, Afo) == afos


def test_a_key_named_twice_in_a_nested_object_is_located_by_its_path(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Clinic N")
    h = {**clinic.clinician, **JSON}
    state = '{"theta_deg": [0, 0, 0, 0, 0, 0], "theta_deg": [1, 1, 1, 1, 1, 1]}'
    raw = json.dumps(SIMULATE)[:-1] + f', "initial_state": {state}}}'
    assert_validation(client.post("/api/v1/simulate", content=raw, headers=h),
                      [("initial_state.theta_deg", DUPLICATE.format(2))])
    r = client.post(f"/api/v1/patients/{clinic.patient_id}/whatif", headers=h,
                    content='{"objective": "blend", "weights": {"walking_speed": 1, '
                            '"walking_speed": 0}}')
    assert_validation(r, [("weights.walking_speed", DUPLICATE.format(2))])


def test_duplicate_keys_are_looked_for_in_every_object_of_the_body() -> None:
    app = FastAPI(dependencies=[Depends(refuse_duplicate_keys)])
    install(app, retry_after_s=5)

    @app.post("/echo")
    def echo(body: list[dict[str, Any]]) -> list[dict[str, Any]]:
        return body

    client = TestClient(app)
    # the same key in two objects is no duplicate
    r = client.post("/echo", content='[{"x": 1}, {"x": 2, "y": {"x": 3}}]', headers=JSON)
    assert r.status_code == 200 and r.json() == [{"x": 1}, {"x": 2, "y": {"x": 3}}]
    r = client.post("/echo", content='[{"x": 1}, {"y": {"x": 3, "x": 4}, "z": 0, "z": 1}]',
                    headers=JSON)
    assert_validation(r, [("1.y.x", DUPLICATE.format(2)), ("1.z", DUPLICATE.format(2))])
    # nested as deep as the JSON parser goes, and found there
    deep = '{"a": ' * 500 + '{"k": 1, "k": 2}' + "}" * 500
    r = client.post("/echo", content=f"[{deep}]", headers=JSON)
    assert_validation(r, [(".".join(["0", *["a"] * 500, "k"]), DUPLICATE.format(2))])


def test_bodies_that_are_not_json_are_not_read_for_duplicate_keys(
    client: TestClient, db: Session
) -> None:
    clinic = make_clinic(client, db, "Clinic F")
    raw = '{"mass_kg": 70, "mass_kg": 90}'
    r = client.patch(f"/api/v1/patients/{clinic.patient_id}", content=raw,
                     headers={**clinic.clinician, "Content-Type": "text/plain"})
    assert_problem(r, 415, "Content-Type")
    r = client.patch(f"/api/v1/patients/{clinic.patient_id}", content=raw,
                     headers={**clinic.clinician, "Content-Type": "application/merge-patch+json"})
    assert_validation(r, [("mass_kg", DUPLICATE.format(2))])
    # a form route (the token endpoint) reads a form, whatever the body is sent as
    r = client.post("/api/v1/auth/token", content='{"username": "a", "username": "b"}',
                    headers=JSON)
    assert "duplicate key" not in r.text


# -- characters a reader cannot see in text fields ---------------------------------------------

TEXT_RULE = ("text may not hold bidirectional controls or other invisible format characters "
             "(a zero-width joiner or non-joiner only between letters)")


def invisible(code: str, name: str, at: int) -> str:
    return (f"Value error, contains the invisible character {code} ({name}) at position {at}; "
            f"{TEXT_RULE}")


@pytest.mark.parametrize(
    ("text", "message"),
    [("Ada \u202eelpmaxE", invisible("U+202E", "RIGHT-TO-LEFT OVERRIDE", 4)),
     ("\u202aAda Example", invisible("U+202A", "LEFT-TO-RIGHT EMBEDDING", 0)),
     ("Ada \u2067Example\u2069", invisible("U+2067", "RIGHT-TO-LEFT ISOLATE", 4)),
     ("Ada\u2069", invisible("U+2069", "POP DIRECTIONAL ISOLATE", 3)),
     ("Ada\u200f Example", invisible("U+200F", "RIGHT-TO-LEFT MARK", 3)),
     ("Ada\u061c Example", invisible("U+061C", "ARABIC LETTER MARK", 3)),
     ("A\u200bda", invisible("U+200B", "ZERO WIDTH SPACE", 1)),
     ("\ufeffAda", invisible("U+FEFF", "ZERO WIDTH NO-BREAK SPACE", 0)),
     ("Ada\u00adExample", invisible("U+00AD", "SOFT HYPHEN", 3)),
     ("Ada\U000e0041", invisible("U+E0041", "TAG LATIN CAPITAL LETTER A", 3)),
     ("Ada\u2028Example", invisible("U+2028", "LINE SEPARATOR", 3)),
     # a joiner is kept only between letters
     ("Ada\u200d Example", invisible("U+200D", "ZERO WIDTH JOINER", 3)),
     ("\u200cAda", invisible("U+200C", "ZERO WIDTH NON-JOINER", 0)),
     ("Ada 2\u200d3", invisible("U+200D", "ZERO WIDTH JOINER", 5)),
     # so a Malayalam chillu spelt with a final joiner (Unicode 5.1 encodes it as one letter)
     ("\u0d28\u0d4d\u200d", invisible("U+200D", "ZERO WIDTH JOINER", 2))],
)
def test_bidi_controls_and_invisible_characters_in_text_fields_are_refused(
    client: TestClient, db: Session, text: str, message: str
) -> None:
    clinic = make_clinic(client, db, "Clinic B")
    h = clinic.clinician
    patients, afos = _count(db, Patient), _count(db, Afo)
    r = client.post("/api/v1/patients", json={**PATIENT, "mrn": "MRN-B2", "display_name": text},
                    headers=h)
    assert_validation(r, [("display_name", message)])
    r = client.patch(f"/api/v1/patients/{clinic.patient_id}", json={"display_name": text},
                     headers=h)
    assert_validation(r, [("display_name", message)])
    r = client.post(f"/api/v1/patients/{clinic.patient_id}/afos", headers=h,
                    json={"label": text, "stiffness_nm_per_deg": 1.0, "source": text})
    assert_validation(r, [("label", message), ("source", message)])
    assert (_count(db, Patient), _count(db, Afo)) == (patients, afos)
    assert client.get(f"/api/v1/patients/{clinic.patient_id}",
                      headers=h).json()["display_name"] == PATIENT["display_name"]


@pytest.mark.parametrize(
    "name",
    ["Mehr\u200cdad",  # Persian: a non-joiner between letters
     "\u0915\u094d\u200d\u0937\u093e",  # Devanagari KA VIRAMA ZWJ SSA AA: after a combining mark
     "\u5c71\u7530\u3000\u592a\u90ce",  # Japanese: an ideographic space between the names
     "Jean\u00a0Dupont",  # a no-break space
     "\u05e9\u05e8\u05d4 Cohen"],  # Hebrew beside Latin: bidi by the letters, no control
)
def test_names_keep_joiners_between_letters_and_spaces_of_any_kind(
    client: TestClient, db: Session, name: str
) -> None:
    clinic = make_clinic(client, db, "Clinic K")
    h = clinic.clinician
    r = client.post("/api/v1/patients", json={**PATIENT, "mrn": "MRN-K2", "display_name": name},
                    headers=h)
    assert r.status_code == 201, r.text
    assert client.get(f"/api/v1/patients/{r.json()['id']}", headers=h).json()[
        "display_name"] == name
    r = client.post(f"/api/v1/patients/{clinic.patient_id}/afos", headers=h,
                    json={"label": name, "stiffness_nm_per_deg": 1.0})
    assert r.status_code == 201 and r.json()["label"] == name


def test_identifiers_keep_the_stricter_rule(client: TestClient, db: Session) -> None:
    clinic = make_clinic(client, db, "Clinic I")
    rule = "an identifier may not hold zero-width, format or non-ASCII space characters"
    for mrn, code, name, at in [("MR\u200cN-9", "U+200C", "ZERO WIDTH NON-JOINER", 2),
                                ("MRN\u00a09", "U+00A0", "NO-BREAK SPACE", 3)]:
        r = client.post("/api/v1/patients", json={**PATIENT, "mrn": mrn}, headers=clinic.clinician)
        assert_validation(r, [("mrn", f"Value error, contains the invisible character {code} "
                                      f"({name}) at position {at}; {rule}")])
