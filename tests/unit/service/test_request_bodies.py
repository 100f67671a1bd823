"""JSON request bodies refused as documents (bytes not in their encoding, a key named twice) and
text fields refused for characters a reader cannot see: each a 422 validation problem naming
the field and where in it, and nothing written; and bodies over the size limit (413)."""

from __future__ import annotations

import json
from typing import Any

import pytest
from fastapi import Depends, FastAPI
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.api.problems import TYPE_BASE, install, refuse_duplicate_keys
from app.db.models import Afo, Patient
from app.imu.io import MAX_COLUMN_PROBLEMS
from app.settings import Settings
from tests.service_helpers import PATIENT, imu_csv, make_clinic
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


def test_duplicate_keys_past_the_first_20_are_counted_in_one_error() -> None:
    app = FastAPI(dependencies=[Depends(refuse_duplicate_keys)])
    install(app, retry_after_s=5)

    @app.post("/echo")
    def echo(body: list[dict[str, Any]]) -> list[dict[str, Any]]:
        return body  # pragma: no cover - every body here is refused

    client = TestClient(app)
    assert MAX_COLUMN_PROBLEMS == 20
    # in the body's order, not the parser's (which finishes an inner object first)
    raw = ('[{"a": 0, "a": {"b": 1, "b": 2}}, '
           + ", ".join(['{"c": 1, "c": 1, "c": 1}'] * 23) + "]")
    expected = [("0.a", DUPLICATE.format(2)), ("0.a.b", DUPLICATE.format(2))] + [
        (f"{i}.c", DUPLICATE.format(3)) for i in range(1, 19)]
    r = client.post("/echo", content=raw, headers=JSON)
    assert_validation(r, [*expected, ("body", "and 5 more duplicate keys (the first 20 of 25 "
                                              "are listed)")])
    # exactly 20: no count
    raw = "[" + ", ".join(['{"c": 1, "c": 1}'] * 20) + "]"
    assert_validation(client.post("/echo", content=raw, headers=JSON),
                      [(f"{i}.c", DUPLICATE.format(2)) for i in range(20)])


def test_a_body_of_many_duplicate_keys_gets_an_answer_of_20_before_authentication(
    client: TestClient, settings: Settings
) -> None:
    """The body limit's worth of objects that each name a key twice (75,000; it was one error
    each, a 43 MB answer to 2.8 MB): 21 errors, a few kB, without a token."""
    one = b'{"a": 1, "a": 2}'
    n = (settings.max_body_bytes - 2) // (len(one) + 1)
    raw = b"[" + b",".join([one] * n) + b"]"
    assert len(raw) <= settings.max_body_bytes
    r = client.post("/api/v1/patients", content=raw, headers=JSON)
    listed = [(f"{i}.a", DUPLICATE.format(2)) for i in range(20)]
    assert_validation(r, [*listed, ("body", f"and {n - 20} more duplicate keys (the first 20 "
                                            f"of {n} are listed)")])
    assert len(r.content) < 5_000


DEEP_DUPLICATE_WINDOW = range(850, 1_000)
"""Arrays nested in a body with a duplicate key, across the depths where FastAPI's parse still
reads the body and the duplicate check's own parse (a few frames deeper in the stack) no longer
does (958-960 in the service's test client; the window moves with the stack's depth)."""


def test_a_duplicate_key_beside_deep_nesting_is_never_let_through(client: TestClient) -> None:
    """Each depth is refused before authentication: the duplicate key, or the body as nested too
    deeply (byte 129: the 100th bracket of the array, level 101); never a 401, which was the
    duplicate check silently giving up on a body the route then read."""
    seen = set()
    for depth in DEEP_DUPLICATE_WINDOW:
        raw = b'{"mrn": "a", "mrn": "b", "x": ' + b"[" * depth + b"]" * depth + b"}"
        r = client.post("/api/v1/patients", content=raw, headers=JSON)
        problem = assert_problem(r, 422)
        got = [(e["field"], e["message"]) for e in problem["errors"]]
        assert got in ([("mrn", DUPLICATE.format(2))], [("body", DEEP.format(129))]), (depth, got)
        seen.add(got[0][0])
    assert seen == {"mrn", "body"}  # the range spans where the parsers part


# -- a body larger than the limit --------------------------------------------------------------

TOO_LARGE = "the request body is larger than the limit of 1048576 bytes"


def assert_too_large(r: Any) -> None:
    problem = assert_problem(r, 413)
    assert problem["title"] == "Content Too Large"
    assert problem["detail"] == TOO_LARGE
    assert problem["errors"] == [{"message": "over 1048576 bytes", "field": "body",
                                  "source": "body", "row": None, "column": None}]


def test_a_json_body_over_the_limit_is_refused_before_it_is_read(
    client: TestClient, db: Session, settings: Settings
) -> None:
    assert settings.max_body_bytes == 1024 * 1024  # AFOGAIT_MAX_BODY_BYTES
    clinic = make_clinic(client, db, "Clinic L")
    h = {**clinic.clinician, **JSON}
    before = _count(db, Patient)
    body = json.dumps({**PATIENT, "mrn": "MRN-L1"}).encode()
    # whitespace after the document is JSON: the limit counts bytes, whatever they hold
    at_limit = body + b" " * (settings.max_body_bytes - len(body))
    r = client.post("/api/v1/patients", content=at_limit + b" ", headers=h)
    assert_too_large(r)
    # without authentication, and sent in chunks without a Content-Length
    assert_too_large(client.post("/api/v1/patients", content=at_limit + b" ", headers=JSON))
    chunks = iter([at_limit[:1000], at_limit[1000:], b" "])
    r = client.post("/api/v1/patients", content=chunks, headers=JSON)
    assert "content-length" not in r.request.headers
    assert_too_large(r)
    assert_too_large(client.patch(f"/api/v1/patients/{clinic.patient_id}",
                                  content=at_limit + b" ", headers=h))
    assert_too_large(client.post("/api/v1/simulate", content=at_limit + b"  ", headers=h))
    # the token form too
    form = b"grant_type=password&username=a&password=" + b"x" * settings.max_body_bytes
    r = client.post("/api/v1/auth/token", content=form,
                    headers={"Content-Type": "application/x-www-form-urlencoded"})
    assert_too_large(r)
    assert _count(db, Patient) == before
    # at the limit: read as any other
    r = client.post("/api/v1/patients", content=at_limit, headers=h)
    assert r.status_code == 201, r.text
    assert _count(db, Patient) == before + 1


def test_the_largest_bodies_the_api_takes_are_far_under_the_limit(
    client: TestClient, db: Session, settings: Settings
) -> None:
    """A what-if with its 100 stiffnesses and a simulation with every parameter and an initial
    state, indented, each at most a 100th of the limit."""
    clinic = make_clinic(client, db, "Clinic W")
    whatif = {"stiffnesses_nm_per_deg": [round(0.1234567891234567 * k, 16) for k in range(100)],
              "objective": "blend", "lumped_parameters_basis": "population_defaults",
              "weights": {"si_step_length": 0.3333333333333333, "si_swing_time": 0.3333333333333333,
                          "walking_speed": 0.3333333333333333}}
    raw = json.dumps(whatif, indent=4)
    assert len(raw) < settings.max_body_bytes / 100
    r = client.post(f"/api/v1/patients/{clinic.patient_id}/whatif", content=raw,
                    headers={**clinic.clinician, **JSON})
    assert r.status_code == 202, r.text
    simulate = {**SIMULATE, "params": {f"parameter_{i:06d}": 1.234567890123456 for i in range(10)},
                "initial_state": {"theta_deg": [-12.345678901234567] * 6,
                                  "thetadot_deg_s": [123.45678901234567] * 6},
                "afo_side": "right", "start_side": "right", "output_dt_s": 0.005}
    raw = json.dumps(simulate, indent=4)
    assert len(raw) < settings.max_body_bytes / 100
    r = client.post("/api/v1/simulate", content=raw, headers={**clinic.clinician, **JSON})
    assert r.status_code != 413, r.text


def test_uploads_keep_their_own_limit(
    client: TestClient, db: Session, settings: Settings
) -> None:
    clinic = make_clinic(client, db, "Clinic U")
    raw = imu_csv(seconds=240)
    assert settings.max_body_bytes < len(raw) < settings.max_upload_bytes
    r = client.post("/api/v1/device/sessions", content=raw,
                    headers={**clinic.device, "Content-Type": "text/csv"})
    assert r.status_code == 202, r.text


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
