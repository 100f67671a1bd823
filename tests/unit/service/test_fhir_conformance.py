"""The FHIR facade's HTTP behaviour against FHIR R4 (http.html, search.html,
operationoutcome.html): errors are OperationOutcomes, the Observation search's parameters
(date, _count, _format, code, unknown ones and ``Prefer: handling=strict``) and the Bundle's
links. Results are seeded as a worker would store them."""

from __future__ import annotations

import uuid
from datetime import UTC, datetime, timedelta
from typing import Any
from urllib.parse import parse_qs, urlsplit

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from fhir.resources.R4B.bundle import Bundle
from fhir.resources.R4B.operationoutcome import OperationOutcome
from sqlalchemy.orm import Session

from app.api.problems import ApiError
from app.db.models import Analysis, AuditEvent, GaitSession, Patient, SessionSummary
from app.fhir import MAX_COUNT, SUPERSEDED, _date_criterion
from tests.service_helpers import Clinic, make_clinic

GAIT = {
    "walking_speed_m_s": {"mean": 0.9, "sd": 0.05, "n": 4},
    "step_length_left_m": {"mean": 0.5, "sd": 0.02, "n": 4},
}
"""Two metrics per session: two Observations each."""


def seed_session(db: Session, clinic: Clinic, at: datetime) -> GaitSession:
    """A session recorded at ``at`` with a succeeded analysis and its summary."""
    patient = db.get(Patient, uuid.UUID(clinic.patient_id))
    assert patient is not None
    session = GaitSession(
        organisation_id=patient.organisation_id,
        patient_id=patient.id,
        device_id=uuid.UUID(clinic.device_id),
        afo_id=uuid.UUID(clinic.afo_id),
        sha256=uuid.uuid4().hex * 2,
        size_bytes=10,
        content_type="text/csv",
        source_name="walk.csv",
        storage_key=f"k-{uuid.uuid4()}",
        meta={},
        recorded_at=at,
    )
    db.add(session)
    db.flush()
    analysis = Analysis(
        organisation_id=patient.organisation_id,
        patient_id=patient.id,
        session_id=session.id,
        kind="session",
        status="succeeded",
        progress=100.0,
        model_version="ppclmp-test",
        finished_at=at + timedelta(minutes=5),
    )
    db.add(analysis)
    db.flush()
    db.add(
        SessionSummary(
            organisation_id=patient.organisation_id,
            analysis_id=analysis.id,
            session_id=session.id,
            summary={"gait": GAIT, "n_cycles": 4, "n_feasible": 4},
        )
    )
    db.commit()
    return session


AT = [
    datetime(2026, 2, 27, 23, 30, tzinfo=UTC),
    datetime(2026, 3, 1, 0, 0, tzinfo=UTC),
    datetime(2026, 3, 15, 12, 0, 30, tzinfo=UTC),
    datetime(2026, 3, 31, 23, 59, 59, tzinfo=UTC),
    datetime(2026, 4, 1, 0, 0, tzinfo=UTC),
]


@pytest.fixture
def clinic(client: TestClient, db: Session) -> Clinic:
    clinic = make_clinic(client, db, "Clinic F")
    for at in AT:
        seed_session(db, clinic, at)
    return clinic


def search(client: TestClient, clinic: Clinic, headers: dict[str, str] | None = None,
           **params: Any) -> Any:
    return client.get(
        "/fhir/r4/Observation",
        params={"patient": clinic.patient_id, **params},
        headers={**clinic.ehr, **(headers or {})},
    )


def matches(r: Any) -> list[dict[str, Any]]:
    assert r.status_code == 200, r.text
    Bundle.model_validate(r.json())
    return [e["resource"] for e in r.json()["entry"] if e["search"]["mode"] == "match"]


def effective(r: Any) -> list[str]:
    return sorted({o["effectiveDateTime"][:19] for o in matches(r)})


def link(r: Any, relation: str) -> str | None:
    return next((x["url"] for x in r.json().get("link", []) if x["relation"] == relation), None)


def assert_outcome(
    r: Any, status: int, code: str, *, expression: str | None = None, says: str = ""
) -> dict[str, Any]:
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == "application/fhir+json"
    body = r.json()
    OperationOutcome.model_validate(body)
    issue = body["issue"][0]
    assert issue["severity"] == "error" and issue["code"] == code, body
    assert says in issue["diagnostics"], body
    if expression is not None:
        assert issue["expression"] == [expression], body
    assert "Traceback" not in r.text and "File \"" not in r.text
    return issue


# ------------------------------------------------------------------------------- errors
def test_every_error_under_fhir_is_an_operation_outcome(
    client: TestClient, db: Session, monkeypatch: pytest.MonkeyPatch
) -> None:
    clinic = make_clinic(client, db, "Clinic F")
    other = make_clinic(client, db, "Clinic G")
    pid = clinic.patient_id
    # 401 keeps WWW-Authenticate
    r = client.get(f"/fhir/r4/Patient/{pid}")
    assert_outcome(r, 401, "login", says="missing or invalid bearer token")
    assert r.headers["WWW-Authenticate"] == "Bearer"
    assert_outcome(
        client.get(f"/fhir/r4/Patient/{pid}", headers={"Authorization": "Bearer nope"}),
        401, "login", says="invalid or expired access token",
    )  # fmt: skip
    # 403: a device may not read FHIR
    assert_outcome(
        client.get(f"/fhir/r4/Patient/{pid}", headers=clinic.device), 403, "forbidden",
        says="fhir.read",
    )  # fmt: skip
    # 404: unknown and other organisations' ids alike; an unknown FHIR route
    for url in (f"/fhir/r4/Patient/{other.patient_id}", f"/fhir/r4/Device/{uuid.uuid4()}"):
        assert_outcome(client.get(url, headers=clinic.ehr), 404, "not-found", says="not found")
    assert_outcome(client.get("/fhir/r4/Encounter", headers=clinic.ehr), 404, "not-found")
    # 405
    assert_outcome(
        client.post("/fhir/r4/Observation", headers=clinic.ehr), 405, "not-supported"
    )
    # 404 too: a path id that is not one of ours (a valid FHIR id, but no UUID) names no
    # resource (http.html), not an invalid request; it is read after the token is checked
    for kind, bad in (("Patient", "abc"), ("Device", "abc"), ("Patient", f"{pid}0"),
                      ("Patient", pid.replace("-", "")), ("Observation", "abc"),
                      ("Observation", f"{uuid.uuid4()}-walking-speed"),
                      ("Observation", f"{uuid.uuid4()}-no-such-metric"),
                      ("Provenance", "abc-provenance"), ("Provenance", str(uuid.uuid4()))):
        assert_outcome(client.get(f"/fhir/r4/{kind}/{bad}", headers=clinic.ehr), 404,
                       "not-found", says="not found")
    assert_outcome(client.get("/fhir/r4/Patient/abc"), 401, "login")
    # 422: a missing patient
    assert_outcome(
        client.get("/fhir/r4/Observation", headers=clinic.ehr), 422, "invalid",
        expression="patient",
    )  # fmt: skip
    # 400 naming the parameter
    issue = assert_outcome(
        client.get("/fhir/r4/Observation", params={"patient": "nope"}, headers=clinic.ehr),
        400, "invalid", expression="patient", says="patient must be a Patient id",
    )  # fmt: skip
    assert issue["location"] == ["http.patient"]

    # 429 keeps Retry-After; 500 has no stack trace
    def throttled(*_: Any, **__: Any) -> None:
        raise ApiError(429, "too many requests", headers={"Retry-After": "7"})

    monkeypatch.setattr("app.fhir.patient_resource", throttled)
    r = client.get(f"/fhir/r4/Patient/{pid}", headers=clinic.ehr)
    assert_outcome(r, 429, "throttled", says="too many requests")
    assert r.headers["Retry-After"] == "7"

    def broken(*_: Any, **__: Any) -> None:
        raise RuntimeError("secret internals")

    monkeypatch.setattr("app.fhir.patient_resource", broken)
    with TestClient(client.app, raise_server_exceptions=False) as quiet:
        r = quiet.get(f"/fhir/r4/Patient/{pid}", headers=clinic.ehr)
    assert_outcome(r, 500, "exception", says="internal error")
    assert "secret internals" not in r.text


def test_api_errors_stay_problem_details(client: TestClient, db: Session) -> None:
    clinic = make_clinic(client, db, "Clinic F")
    r = client.get(f"/api/v1/patients/{uuid.uuid4()}", headers=clinic.clinician)
    assert r.status_code == 404
    assert r.headers["content-type"] == "application/problem+json"
    assert r.json()["instance"].startswith("/api/v1/patients/")
    r = client.get("/api/v1/patients")
    assert r.headers["content-type"] == "application/problem+json"
    assert r.headers["WWW-Authenticate"] == "Bearer" and r.json()["status"] == 401


def test_fhir_errors_are_documented_as_operation_outcomes(client: TestClient) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    for path in ("/fhir/r4/Patient/{patient_id}", "/fhir/r4/Observation"):
        responses = paths[path]["get"]["responses"]
        for status in ("400", "401", "403", "404", "406", "422"):
            assert list(responses[status]["content"]) == ["application/fhir+json"], (path, status)


# ------------------------------------------------------------------------------- date
@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ("2026-03", [1, 2, 3]),  # the whole month
        ("eq2026-03", [1, 2, 3]),
        ("ne2026-03", [0, 4]),
        ("2026", [0, 1, 2, 3, 4]),
        ("2026-03-15", [2]),
        ("2026-03-15T12:00Z", [2]),  # the minute
        ("2026-03-15T12:00:30Z", [2]),  # the second
        ("2026-03-15T12:00:31Z", []),
        ("2026-03-15T13:00+01:00", [2]),  # an offset
        ("gt2026-03", [4]),
        ("sa2026-03", [4]),
        ("ge2026-03", [1, 2, 3, 4]),
        ("lt2026-03", [0]),
        ("eb2026-03", [0]),
        ("le2026-03-15", [0, 1, 2]),
        ("ge2026-03-01,lt2026-02-28", [0, 1, 2, 3, 4]),  # a comma: any
    ],
)
def test_date_searches_the_effective_time_at_the_value_s_precision(
    client: TestClient, clinic: Clinic, value: str, expected: list[int]
) -> None:
    r = search(client, clinic, date=value)
    assert effective(r) == [AT[i].isoformat()[:19] for i in expected], value
    assert r.json()["total"] == 2 * len(expected)
    assert parse_qs(urlsplit(link(r, "self")).query)["date"] == [value]


def test_repeated_date_parameters_must_all_match(client: TestClient, clinic: Clinic) -> None:
    r = client.get(
        "/fhir/r4/Observation",
        params=[("patient", clinic.patient_id), ("date", "ge2026-03-01"), ("date", "lt2026-03-31")],
        headers=clinic.ehr,
    )
    assert effective(r) == [AT[1].isoformat()[:19], AT[2].isoformat()[:19]]
    # the includes follow the matches: one Provenance per matched session, the device once
    kinds = [e["resource"]["resourceType"] for e in r.json()["entry"]
             if e["search"]["mode"] == "include"]
    assert kinds == ["Provenance", "Provenance", "Device"]


@pytest.mark.parametrize(
    "value",
    ["yesterday", "", "2026-13", "2026-02-30", "2026-03-01T25:00Z", "xx2026", "2026-3",
     "2026-03-01T10", "2026-03-01T10:00+15:00", "ge", "2026-03,"],
)
def test_a_malformed_date_is_400_naming_date(
    client: TestClient, clinic: Clinic, value: str
) -> None:
    assert_outcome(search(client, clinic, date=value), 400, "invalid", expression="date")


def test_the_approximate_prefix_is_not_supported(client: TestClient, clinic: Clinic) -> None:
    assert_outcome(search(client, clinic, date="ap2026-03"), 400, "not-supported",
                   expression="date", says="'ap'")


def test_date_ranges() -> None:
    c = _date_criterion("2026-02")
    assert (c.low, c.high) == (datetime(2026, 2, 1, tzinfo=UTC), datetime(2026, 3, 1, tzinfo=UTC))
    c = _date_criterion("2026-12")
    assert c.high == datetime(2027, 1, 1, tzinfo=UTC)
    c = _date_criterion("2026-03-01T10:00:00.5Z")
    assert c.high - c.low == timedelta(milliseconds=100)
    assert _date_criterion("9999").high.year == 9999  # the end of time, not an overflow


# ------------------------------------------------------------------------------- _count
def test_count_pages_with_next_links_and_total_stays_the_full_count(
    client: TestClient, clinic: Clinic
) -> None:
    r = search(client, clinic, _count="3")
    first = matches(r)
    assert len(first) == 3 and r.json()["total"] == 10
    assert parse_qs(urlsplit(link(r, "self")).query)["_count"] == ["3"]
    assert link(r, "previous") is None
    seen = [o["id"] for o in first]
    url = link(r, "next")
    pages = 1
    while url:
        r = client.get(url, headers=clinic.ehr)
        page = matches(r)
        assert r.json()["total"] == 10 and 1 <= len(page) <= 3
        assert link(r, "self") == url and link(r, "previous")
        seen += [o["id"] for o in page]
        url = link(r, "next")
        pages += 1
    assert pages == 4 and len(seen) == len(set(seen)) == 10
    # without _count: everything, no next link (as before)
    r = search(client, clinic)
    assert len(matches(r)) == 10 and link(r, "next") is None
    # the page position alone pages nothing; a bad one is 400
    r = search(client, clinic, _offset="4")
    assert len(matches(r)) == 10 and "_offset" not in link(r, "self")
    assert_outcome(search(client, clinic, _count="2", _offset="x"), 400, "invalid",
                   expression="_offset")


def test_count_includes_only_the_page_s_provenance_and_devices(
    client: TestClient, clinic: Clinic
) -> None:
    r = search(client, clinic, _count="1")
    includes = [e["resource"] for e in r.json()["entry"] if e["search"]["mode"] == "include"]
    assert [i["resourceType"] for i in includes] == ["Provenance", "Device"]


def test_count_above_the_maximum_is_the_maximum(client: TestClient, clinic: Clinic) -> None:
    r = search(client, clinic, _count=str(MAX_COUNT * 10))
    assert len(matches(r)) == 10
    assert parse_qs(urlsplit(link(r, "self")).query)["_count"] == [str(MAX_COUNT)]


def test_a_count_of_any_length_above_the_maximum_is_the_maximum(
    client: TestClient, clinic: Clinic
) -> None:
    for value in ("99999999999999", "9" * 5000):  # (Python refuses int() of 4,301 digits)
        r = search(client, clinic, _count=value)
        assert len(matches(r)) == 10
        assert parse_qs(urlsplit(link(r, "self")).query)["_count"] == [str(MAX_COUNT)]
    assert_outcome(search(client, clinic, _count="2", _offset="9" * 5000), 400, "invalid",
                   expression="_offset", says="_offset must be at most")


@pytest.mark.parametrize("query", [{"_count": "0"}, {"_summary": "count"},
                                   {"_summary": "count", "_count": "3"}])
def test_count_zero_and_summary_count_give_the_total_only(
    client: TestClient, clinic: Clinic, query: dict[str, str]
) -> None:
    """search.html: ``_summary=count`` (and ``_count=0``) return the number of matches, no
    entries, no paging links; the Bundle is tagged SUBSETTED."""
    r = search(client, clinic, **query)
    assert r.status_code == 200, r.text
    body = r.json()
    Bundle.model_validate(body)
    assert body["total"] == 10 and "entry" not in body
    assert [x["relation"] for x in body["link"]] == ["self"]
    assert body["meta"]["tag"][0]["code"] == "SUBSETTED"
    r = search(client, clinic, code="walking-speed", date="ge2026-03-01", **query)
    assert r.json()["total"] == 4 and "entry" not in r.json()
    assert len(matches(search(client, clinic, _summary="false"))) == 10


@pytest.mark.parametrize("value", ["yes", "TRUE", "", "count,true"])
def test_an_unknown_summary_is_400_naming_it(
    client: TestClient, clinic: Clinic, value: str
) -> None:
    assert_outcome(search(client, clinic, _summary=value), 400, "invalid", expression="_summary",
                   says="_summary must be one of true, text, data, count, false")


@pytest.mark.parametrize("kind", ["Observation", "Provenance", "Device", "Patient"])
def test_the_summary_element_lists_are_r4s(kind: str) -> None:
    """The elements ``_summary=true`` keeps are those the FHIR definitions mark summary, as
    fhir.resources' models (generated from them) carry the flag."""
    import importlib

    from app.fhir import RESOURCE_SUMMARY_ELEMENTS, SUMMARY_ELEMENTS

    model = getattr(importlib.import_module(f"fhir.resources.R4B.{kind.lower()}"), kind)
    flagged = {name for name, f in model.model_fields.items()
               if (f.json_schema_extra or {}).get("summary_element_property")}
    assert flagged - RESOURCE_SUMMARY_ELEMENTS == SUMMARY_ELEMENTS[kind]
    assert {"id", "meta", "implicitRules"} <= flagged


def _entries(r: Any) -> list[dict[str, Any]]:
    assert r.status_code == 200, r.text
    Bundle.model_validate(r.json())
    return [e["resource"] for e in r.json()["entry"]]


def test_summary_true_returns_the_summary_elements_tagged_subsetted(
    client: TestClient, clinic: Clinic
) -> None:
    """search.html#summary, ``_summary=true``: every resource of the page (matches and
    includes) keeps only its summary elements (and its mandatory ones: Provenance.agent, so
    that the Bundle still validates) and is tagged SUBSETTED; the matches and the total are
    those of the full search, and the self link keeps the parameter."""
    full = search(client, clinic, _count="4")
    r = search(client, clinic, _count="4", _summary="true")
    assert r.json()["total"] == full.json()["total"] == 10
    assert "_summary=true" in link(r, "self")
    summary, whole = _entries(r), _entries(full)
    assert [x["id"] for x in summary] == [x["id"] for x in whole]
    for small, big in zip(summary, whole, strict=True):
        assert small["meta"]["tag"] == [{"system": "http://terminology.hl7.org/CodeSystem/"
                                         "v3-ObservationValue", "code": "SUBSETTED",
                                         "display": "Resource encoded in summary mode"}]
        kept = set(small) - {"meta"}
        if small["resourceType"] == "Observation":
            assert kept == {"resourceType", "id", "status", "code", "subject",
                            "effectiveDateTime", "issued", "valueQuantity"} | (
                                {"component"} if "component" in big else set())
            assert small["valueQuantity"] == big["valueQuantity"]
        elif small["resourceType"] == "Provenance":
            assert kept == {"resourceType", "id", "target", "recorded", "agent"}
        else:
            assert kept == {"resourceType", "id", "status"}
        assert all(small[k] == big[k] for k in kept)


def test_summary_text_returns_id_meta_and_the_mandatory_elements(
    client: TestClient, clinic: Clinic
) -> None:
    r = search(client, clinic, _count="2", _summary="text")
    for x in _entries(r):
        kept = set(x) - {"meta"}
        assert x["meta"]["tag"][0]["code"] == "SUBSETTED"
        assert kept == {"Observation": {"resourceType", "id", "status", "code"},
                        "Provenance": {"resourceType", "id", "target", "recorded", "agent"},
                        "Device": {"resourceType", "id"}}[x["resourceType"]]


def test_a_read_answers_summary_as_the_search_does(client: TestClient, clinic: Clinic) -> None:
    """``_summary`` on a read (http.html "read" takes the search's result parameters): each
    resource a search's entry points at, read with ``_summary=true``, is the entry of the
    ``_summary=true`` search; ``_summary=count`` is a search's, 400 on a read. The Patient's
    elements are all summary elements, so it comes back whole and untagged."""
    for entry in search(client, clinic, _count="2", _summary="true").json()["entry"]:
        r = client.get(entry["fullUrl"], params={"_summary": "true"}, headers=clinic.ehr)
        assert r.status_code == 200, r.text
        assert r.json() == entry["resource"]
        assert r.json()["meta"]["tag"][0]["code"] == "SUBSETTED"
        assert_outcome(client.get(entry["fullUrl"], params={"_summary": "count"},
                                  headers=clinic.ehr),
                       400, "invalid", expression="_summary", says="applies to searches")
    url = f"/fhir/r4/Patient/{clinic.patient_id}"
    whole = client.get(url, headers=clinic.ehr).json()
    assert client.get(url, params={"_summary": "true"}, headers=clinic.ehr).json() == whole
    text = client.get(url, params={"_summary": "text"}, headers=clinic.ehr).json()
    assert set(text) == {"resourceType", "id", "meta"}
    assert text["meta"]["lastUpdated"] == whole["meta"]["lastUpdated"]
    assert text["meta"]["tag"][0]["code"] == "SUBSETTED"
    assert_outcome(client.get(url, params={"_summary": "yes"}, headers=clinic.ehr), 400,
                   "invalid", expression="_summary", says="_summary must be one of")


def test_the_patient_search_answers_summary(client: TestClient, clinic: Clinic) -> None:
    from tests.service_helpers import PATIENT

    def get(summary: str) -> dict[str, Any]:
        r = client.get("/fhir/r4/Patient", params={"identifier": PATIENT["mrn"],
                                                    "_summary": summary}, headers=clinic.ehr)
        assert r.status_code == 200, r.text
        Bundle.model_validate(r.json())
        assert f"_summary={summary}" in link(r, "self")
        return r.json()

    count = get("count")
    assert count["total"] == 1 and "entry" not in count
    assert count["meta"]["tag"][0]["code"] == "SUBSETTED"
    assert set(get("text")["entry"][0]["resource"]) == {"resourceType", "id", "meta"}
    assert get("true")["entry"] == get("false")["entry"]


def test_summary_data_and_false_return_the_whole_resources(
    client: TestClient, clinic: Clinic
) -> None:
    """The facade writes no narrative, so ``_summary=data`` (all but the text) removes
    nothing and tags nothing: the same resources as ``false`` and as no ``_summary``."""
    whole = _entries(search(client, clinic))
    assert _entries(search(client, clinic, _summary="data")) == whole
    assert _entries(search(client, clinic, _summary="false")) == whole
    assert all("text" not in x and "tag" not in x.get("meta", {}) for x in whole)


@pytest.mark.parametrize("kind", ["Observation", "Provenance", "Device", "Patient"])
def test_the_element_lists_are_r4s(kind: str) -> None:
    """What ``_elements`` may name: every top-level element of the R4 resource, by its JSON
    name (fhir.resources' fields), and the choice elements by their base name."""
    import importlib

    from app.fhir import CHOICE_ELEMENTS, ELEMENTS

    model = getattr(importlib.import_module(f"fhir.resources.R4B.{kind.lower()}"), kind)
    fields = {f.alias or name for name, f in model.model_fields.items()}
    assert ELEMENTS[kind] == {n for n in fields - {"fhir_comments", "resourceType"}
                              if not n.startswith("_")}
    # the choice elements are fhir.resources' one-of-many groups (value[x], effective[x], ...)
    groups = {group for f in model.model_fields.values()
              if (group := (f.json_schema_extra or {}).get("one_of_many"))}
    assert CHOICE_ELEMENTS[kind] == groups
    for base in groups:
        variants = {n for n in ELEMENTS[kind] if n.startswith(base) and n[len(base)].isupper()}
        assert variants == {(f.alias or name) for name, f in model.model_fields.items()
                            if (f.json_schema_extra or {}).get("one_of_many") == base}


def test_elements_returns_the_named_elements_of_the_matches_with_the_mandatory_ones(
    client: TestClient, clinic: Clinic
) -> None:
    """search.html#elements: each match keeps the elements named (a choice element by its
    base name: ``value`` is the valueQuantity) and its id, meta and mandatory status and code,
    tagged SUBSETTED; the includes (Provenance, Device) come whole, the total and the matches
    are the full search's, and the self link keeps the parameter."""
    full = search(client, clinic, _count="4")
    r = search(client, clinic, _count="4", _elements="value,effectiveDateTime,value")
    assert r.json()["total"] == full.json()["total"] == 10
    assert "_elements=value%2CeffectiveDateTime" in link(r, "self")  # repeats dropped
    subset, whole = _entries(r), _entries(full)
    assert [x["id"] for x in subset] == [x["id"] for x in whole]
    for small, big in zip(subset, whole, strict=True):
        if small["resourceType"] != "Observation":
            assert small == big  # an include: whole, untagged
            continue
        assert small["meta"]["tag"][-1]["code"] == "SUBSETTED"
        assert set(small) == {"resourceType", "id", "meta", "status", "code", "valueQuantity",
                              "effectiveDateTime"}
        assert all(small[k] == big[k] for k in set(small) - {"meta"})
    named = _entries(search(client, clinic, _count="2", _elements="valueQuantity,subject"))
    assert {k for x in named if x["resourceType"] == "Observation" for k in x} == {
        "resourceType", "id", "meta", "status", "code", "valueQuantity", "subject"}


def test_a_read_answers_elements_as_the_search_does(client: TestClient, clinic: Clinic) -> None:
    entry = search(client, clinic, _count="1", _elements="subject").json()["entry"][0]
    r = client.get(entry["fullUrl"], params={"_elements": "subject"}, headers=clinic.ehr)
    assert r.status_code == 200, r.text
    assert r.json() == entry["resource"]
    url = f"/fhir/r4/Patient/{clinic.patient_id}"
    whole = client.get(url, headers=clinic.ehr).json()
    patient = client.get(url, params={"_elements": "identifier"}, headers=clinic.ehr).json()
    assert patient["identifier"] == whole["identifier"]
    assert set(patient) == {"resourceType", "id", "meta", "identifier"}
    assert patient["meta"]["tag"][-1]["code"] == "SUBSETTED"
    everything = ",".join(sorted(set(whole) - {"resourceType"}))
    assert client.get(url, params={"_elements": everything}, headers=clinic.ehr).json() == whole


@pytest.mark.parametrize(
    ("value", "says"),
    [("stauts", "'stauts' is not an element of Observation (R4; top-level element names, "
                "e.g. status, code, valueQuantity, effectiveDateTime)"),
     ("birthDate", "'birthDate' is not an element of Observation"),  # a Patient's
     ("status,,code", "an empty element name"),
     ("Observation.status", "'Observation.status' is not an element of Observation"),
     ("", "an empty element name")],
)
def test_an_unknown_or_empty_element_is_400_naming_elements(
    client: TestClient, clinic: Clinic, value: str, says: str
) -> None:
    assert_outcome(search(client, clinic, _elements=value), 400, "invalid",
                   expression="_elements", says=says)


def test_elements_and_summary_together_are_400_and_a_read_checks_before_it_looks(
    client: TestClient, clinic: Clinic
) -> None:
    assert_outcome(search(client, clinic, _elements="status", _summary="true"), 400,
                   "invalid", expression="_elements", says="cannot be combined")
    missing = f"/fhir/r4/Patient/{uuid.uuid4()}"
    assert_outcome(client.get(missing, params={"_elements": "nonsense"}, headers=clinic.ehr),
                   400, "invalid", expression="_elements", says="not an element of Patient")
    r = client.get("/fhir/r4/Patient", params={"identifier": "x", "_elements": "gender",
                                                "_summary": "count"}, headers=clinic.ehr)
    assert_outcome(r, 400, "invalid", expression="_elements", says="cannot be combined")
    r = client.get("/fhir/r4/Patient", params={"identifier": "x", "_elements": "status"},
                   headers=clinic.ehr)
    assert_outcome(r, 400, "invalid", expression="_elements",
                   says="'status' is not an element of Patient (R4; top-level element names, "
                        "e.g. identifier, name, gender)")


def test_a_choice_base_name_keeps_only_that_choice_element() -> None:
    from app.fhir import elements_subset

    resource = {"resourceType": "Observation", "id": "o", "status": "final", "code": {},
                "valueQuantity": {"value": 1}, "valueFoo": 2, "values": 3}
    assert set(elements_subset(resource, frozenset({"value"}))) == {
        "resourceType", "id", "meta", "status", "code", "valueQuantity"}


@pytest.mark.parametrize("value", ["abc", "-1", "1.5", "", " 3", "+3"])
def test_an_invalid_count_is_400_naming_count(
    client: TestClient, clinic: Clinic, value: str
) -> None:
    assert_outcome(search(client, clinic, _count=value), 400, "invalid", expression="_count",
                   says="_count")


# ------------------------------------------------------------------------------- _format
@pytest.mark.parametrize(
    "value", ["json", "application/json", "application/fhir+json", "application/fhir json"]
)
def test_json_formats_are_answered(client: TestClient, clinic: Clinic, value: str) -> None:
    r = search(client, clinic, _format=value)
    assert r.headers["content-type"] == "application/fhir+json" and len(matches(r)) == 10
    r = client.get(f"/fhir/r4/Patient/{clinic.patient_id}", params={"_format": value},
                   headers=clinic.ehr)
    assert r.status_code == 200 and r.json()["resourceType"] == "Patient"


@pytest.mark.parametrize(
    "value", ["xml", "application/fhir+xml", "text/xml", "ttl", "text/turtle", "html"]
)
def test_other_formats_are_406(client: TestClient, clinic: Clinic, value: str) -> None:
    assert_outcome(search(client, clinic, _format=value), 406, "not-supported",
                   expression="_format", says="_format")
    assert_outcome(
        client.get(f"/fhir/r4/Device/{clinic.device_id}", params={"_format": value},
                   headers=clinic.ehr),
        406, "not-supported", expression="_format",
    )  # fmt: skip


def test_accept_header_asks_for_a_format(client: TestClient, clinic: Clinic) -> None:
    for accept in ("application/fhir+json", "application/fhir+xml, application/json;q=0.5",
                   "*/*", "text/html,application/xhtml+xml,*/*;q=0.8"):
        assert search(client, clinic, headers={"Accept": accept}).status_code == 200, accept
    for accept in ("application/fhir+xml", "application/fhir+json;q=0, application/xml"):
        assert_outcome(search(client, clinic, headers={"Accept": accept}), 406, "not-supported")


# ------------------------------------------------------------------------------- code
@pytest.mark.parametrize(
    "value", ["|||", "", ",", "walking-speed,,si-swing-time", "|", "a|b|c", "walking\\x"]
)
def test_a_malformed_code_is_400(client: TestClient, clinic: Clinic, value: str) -> None:
    assert_outcome(search(client, clinic, code=value), 400, "invalid", expression="code")


def test_code_tokens(client: TestClient, clinic: Clinic) -> None:
    from app.fhir import CODE_SYSTEM

    def codes(value: str) -> set[str]:
        found = matches(search(client, clinic, code=value))
        return {o["code"]["coding"][-1]["code"] for o in found}

    assert codes("walking-speed") == {"walking-speed"}
    assert codes(f"{CODE_SYSTEM}|walking-speed") == {"walking-speed"}
    assert codes(f"{CODE_SYSTEM}|") == {"walking-speed", "step-length-left"}  # the whole system
    assert codes("http://other|walking-speed") == set()
    assert codes("|walking-speed") == set()  # a code without a system: ours all have one
    r = client.get(
        "/fhir/r4/Observation",
        params=[("patient", clinic.patient_id), ("code", "walking-speed,step-length-left"),
                ("code", "step-length-left")],
        headers=clinic.ehr,
    )
    assert {o["code"]["coding"][-1]["code"] for o in matches(r)} == {"step-length-left"}
    assert parse_qs(urlsplit(link(r, "self")).query)["code"] == [
        "walking-speed,step-length-left", "step-length-left"
    ]


# ------------------------------------------------------------------------------- unknown
def test_unknown_parameters_are_ignored_and_left_out_of_the_self_link(
    client: TestClient, clinic: Clinic
) -> None:
    r = search(client, clinic, foo="bar", _sort="date", code="walking-speed")
    assert len(matches(r)) == 5
    self = urlsplit(link(r, "self"))
    assert self.path == "/fhir/r4/Observation"
    assert parse_qs(self.query) == {"patient": [clinic.patient_id], "code": ["walking-speed"]}


def test_strict_handling_refuses_an_unknown_parameter(client: TestClient, clinic: Clinic) -> None:
    strict = {"Prefer": "handling=strict"}
    assert_outcome(search(client, clinic, headers=strict, foo="bar"), 400, "not-supported",
                   expression="foo", says="'foo'")
    assert search(client, clinic, headers=strict, code="walking-speed").status_code == 200
    lenient = {"Prefer": "return=minimal; handling=lenient"}
    assert search(client, clinic, headers=lenient, foo="bar").status_code == 200


def test_a_modifier_is_refused_rather_than_ignored(client: TestClient, clinic: Clinic) -> None:
    r = client.get(
        "/fhir/r4/Observation",
        params={"patient": clinic.patient_id, "code:not": "walking-speed"},
        headers=clinic.ehr,
    )
    assert_outcome(r, 400, "not-supported", expression="code:not")


def test_a_repeated_single_parameter_is_400(client: TestClient, clinic: Clinic) -> None:
    r = client.get(
        "/fhir/r4/Observation",
        params=[("patient", clinic.patient_id), ("_count", "2"), ("_count", "3")],
        headers=clinic.ehr,
    )
    assert_outcome(r, 400, "invalid", expression="_count")


# ------------------------------------------------------------------------------- kept as is
def test_bundle_self_link_audit_and_other_organisations(
    client: TestClient, db: Session, clinic: Clinic
) -> None:
    other = make_clinic(client, db, "Clinic G")
    r = search(client, clinic)
    assert link(r, "self") == f"http://testserver/fhir/r4/Observation?patient={clinic.patient_id}"
    # another organisation's patient: an empty Bundle (as before), with its self link
    r = client.get("/fhir/r4/Observation", params={"patient": clinic.patient_id},
                   headers=other.ehr)
    assert r.status_code == 200 and r.json()["total"] == 0 and r.json()["entry"] == []
    assert link(r, "self")
    # a refused search writes no audit entry; an answered one writes one
    db.expire_all()
    before = db.scalar(sa.select(sa.func.count()).select_from(AuditEvent))
    assert search(client, clinic, _count="x").status_code == 400
    db.expire_all()
    assert db.scalar(sa.select(sa.func.count()).select_from(AuditEvent)) == before
    assert search(client, clinic, _count="2").status_code == 200
    db.expire_all()
    assert db.scalar(sa.select(sa.func.count()).select_from(AuditEvent)) == before + 1


# ------------------------------------------------------------------- reads of what a Bundle names
def test_every_full_url_and_reference_of_a_bundle_can_be_read(
    client: TestClient, db: Session, clinic: Clinic
) -> None:
    """An EHR follows the Bundle's fullUrls and the references in its resources (Provenance
    target, Observation subject and device): each answers 200 with the resource the Bundle
    holds, and each read is audited for the patient."""
    bundle = search(client, clinic).json()
    resources = {f"{e['resource']['resourceType']}/{e['resource']['id']}": e["resource"]
                 for e in bundle["entry"]}
    for e in bundle["entry"]:
        r = client.get(e["fullUrl"], headers=clinic.ehr)
        assert r.status_code == 200, (e["fullUrl"], r.text)
        assert r.headers["content-type"] == "application/fhir+json"
        assert r.json() == e["resource"]
    references = {ref["reference"] for res in resources.values()
                  for ref in [*res.get("target", []), res.get("subject"), res.get("device")]
                  if ref}
    assert {ref.split("/")[0] for ref in references} == {"Observation", "Patient", "Device"}
    for ref in references:
        r = client.get(f"/fhir/r4/{ref}", headers=clinic.ehr)
        assert r.status_code == 200, (ref, r.text)
        if ref in resources:
            assert r.json() == resources[ref]
    provenance = next(res for res in resources.values() if res["resourceType"] == "Provenance")
    observation = next(res for res in resources.values() if res["resourceType"] == "Observation")
    db.expire_all()
    for kind, res in (("Provenance", provenance), ("Observation", observation)):
        events = db.scalars(sa.select(AuditEvent).where(
            AuditEvent.resource_type == f"fhir:{kind}", AuditEvent.resource_id == res["id"])).all()
        assert events and all(str(ev.patient_id) == clinic.patient_id for ev in events)
        assert all(ev.action == "read" for ev in events)


def test_another_organisation_reads_none_of_them(
    client: TestClient, db: Session, clinic: Clinic
) -> None:
    other = make_clinic(client, db, "Clinic G")
    bundle = search(client, clinic).json()
    db.expire_all()
    before = db.scalar(sa.select(sa.func.count()).select_from(AuditEvent))
    for e in bundle["entry"]:
        assert_outcome(client.get(e["fullUrl"], headers=other.ehr), 404, "not-found",
                       says="not found")
    db.expire_all()
    assert db.scalar(sa.select(sa.func.count()).select_from(AuditEvent)) == before


def test_an_observation_of_a_metric_the_session_lacks_is_404(
    client: TestClient, clinic: Clinic
) -> None:
    observation = matches(search(client, clinic))[0]
    summary_id = observation["id"][:36]
    assert client.get(f"/fhir/r4/Observation/{summary_id}-walking-speed",
                      headers=clinic.ehr).status_code == 200
    assert_outcome(client.get(f"/fhir/r4/Observation/{summary_id}-swing-time-left",
                              headers=clinic.ehr), 404, "not-found", says="Observation")
    assert_outcome(client.get(f"/fhir/r4/Observation/{summary_id}-walking-speed",
                              params={"_format": "xml"}, headers=clinic.ehr),
                   406, "not-supported", expression="_format")


def test_an_observation_of_a_replaced_analysis_stays_readable(
    client: TestClient, db: Session, clinic: Clinic
) -> None:
    """A session analysed again: the search lists the new analysis's Observations only (as
    amended), and the old ones, which an EHR may have stored, are still read by their ids, as
    they were but for a note naming their replacement."""
    old = {o["id"]: o for o in matches(search(client, clinic))}
    first = next(iter(old.values()))
    summary = db.get(SessionSummary, uuid.UUID(first["id"][:36]))
    assert summary is not None
    later = Analysis(organisation_id=summary.organisation_id,
                     patient_id=uuid.UUID(clinic.patient_id), session_id=summary.session_id,
                     kind="session", status="succeeded", progress=100.0,
                     model_version="ppclmp-test2",
                     finished_at=datetime(2027, 1, 1, tzinfo=UTC))  # fmt: skip
    db.add(later)
    db.flush()
    db.add(SessionSummary(organisation_id=summary.organisation_id, analysis_id=later.id,
                          session_id=summary.session_id,
                          summary={"gait": GAIT, "n_cycles": 4, "n_feasible": 4}))
    db.commit()
    found = matches(search(client, clinic))
    now = {o["id"] for o in found}
    assert len(now) == len(old) and first["id"] not in now
    replacement = db.scalar(sa.select(SessionSummary.id).where(
        SessionSummary.analysis_id == later.id))
    assert {o["status"] for o in found if o["id"].startswith(str(replacement))} == {"amended"}
    r = client.get(f"/fhir/r4/Observation/{first['id']}", headers=clinic.ehr)
    assert r.status_code == 200
    read = r.json()
    *kept, replaced = read["note"]
    assert read.pop("meta") == {"tag": [SUPERSEDED]}  # kept by every _summary/_elements view
    assert {**read, "note": kept} == first
    code = first["id"][37:]
    assert replaced["text"].startswith(f"replaced by Observation/{replacement}-{code}")


# ------------------------------------------------------------------------- CapabilityStatement
def test_the_capability_statement_is_public_valid_and_lists_what_is_served(
    client: TestClient, clinic: Clinic
) -> None:
    from fhir.resources.R4B.capabilitystatement import CapabilityStatement

    r = client.get("/fhir/r4/metadata")  # no token: clients read it before they log in
    assert r.status_code == 200 and r.headers["content-type"] == "application/fhir+json"
    body = r.json()
    CapabilityStatement.model_validate(body)
    assert body["fhirVersion"] == "4.0.1" and body["kind"] == "instance"
    assert body["implementation"]["url"] == "http://testserver/fhir/r4"
    (rest,) = body["rest"]
    served = {res["type"]: {i["code"] for i in res["interaction"]} for res in rest["resource"]}
    assert served == {"Patient": {"read", "search-type"}, "Device": {"read"},
                      "Observation": {"read", "search-type"}, "Provenance": {"read"}}
    (observation,) = [res for res in rest["resource"] if res["type"] == "Observation"]
    from app.fhir import SEARCH_PARAMETERS

    listed = {p["name"] for p in observation["searchParam"]}
    assert listed == {p for p in SEARCH_PARAMETERS if not p.startswith("_")}
    assert rest["security"]["service"][0]["coding"][0]["code"] == "OAuth"
    # every listed interaction answers (read: of a resource the search returns)
    bundle = search(client, clinic).json()
    for e in bundle["entry"]:
        assert e["resource"]["resourceType"] in served
    assert_outcome(client.get("/fhir/r4/metadata", params={"_format": "xml"}), 406,
                   "not-supported", expression="_format")


@pytest.mark.parametrize("param", ["code", "date", "_count", "_summary", "_elements",
                                   "_format"])
def test_a_long_value_is_cut_in_the_diagnostics(
    client: TestClient, clinic: Clinic, param: str
) -> None:
    r = search(client, clinic, **{param: "x" * 20_000})
    assert r.status_code in (400, 406), r.text
    diagnostics = r.json()["issue"][0]["diagnostics"]
    assert "(20000 characters)" in diagnostics and len(diagnostics) < 400, diagnostics


# ------------------------------------------------------------------------ Patient by identifier
def test_an_ehr_finds_its_patient_by_mrn(client: TestClient, db: Session, clinic: Clinic) -> None:
    """``Patient?identifier=[system|]MRN``: the caller's patient with that MRN (ignoring case,
    as MRNs are unique), the same resource the read gives; another organisation's patient
    with the same MRN is not found; the search of a found patient is audited."""
    from tests.service_helpers import PATIENT

    other = make_clinic(client, db, "Clinic G")  # the same MRN in another organisation
    patient = client.get(f"/fhir/r4/Patient/{clinic.patient_id}", headers=clinic.ehr).json()
    system = patient["identifier"][0]["system"]
    mrn = PATIENT["mrn"]

    def found(value: str, headers: dict[str, str] = clinic.ehr) -> list[dict[str, Any]]:
        r = client.get("/fhir/r4/Patient", params={"identifier": value}, headers=headers)
        assert r.status_code == 200, r.text
        assert r.headers["content-type"] == "application/fhir+json"
        Bundle.model_validate(r.json())
        assert r.json()["total"] == len(r.json()["entry"])
        return [e["resource"] for e in r.json()["entry"]]

    assert found(mrn) == [patient]
    assert found(mrn.lower()) == found(mrn.upper()) == [patient]
    assert found(f"{system}|{mrn}") == [patient]
    assert found(f"nope,{mrn}") == [patient]
    assert found(f"http://hospital.example/mrn|{mrn}") == []  # another system
    assert found(f"|{mrn}") == []  # no system: ours all have one
    assert found("NOPE-404") == []
    mine, theirs = found(mrn)[0]["id"], found(mrn, other.ehr)[0]["id"]
    assert mine == clinic.patient_id and theirs == other.patient_id
    r = client.get("/fhir/r4/Patient", params={"identifier": mrn}, headers=clinic.ehr)
    entry = r.json()["entry"][0]
    assert client.get(entry["fullUrl"], headers=clinic.ehr).json() == entry["resource"]
    assert link(r, "self").endswith(f"/fhir/r4/Patient?identifier={mrn}")
    db.expire_all()
    audited = db.scalars(sa.select(AuditEvent).where(
        AuditEvent.route == "GET /fhir/r4/Patient")).all()
    assert audited and {str(e.patient_id) for e in audited} == {clinic.patient_id,
                                                                 other.patient_id}


def test_a_patient_search_needs_an_identifier_and_refuses_a_malformed_one(
    client: TestClient, clinic: Clinic
) -> None:
    assert_outcome(client.get("/fhir/r4/Patient", headers=clinic.ehr), 422, "invalid",
                   expression="identifier")
    for bad in ("a|b|c", "", ",", "x|"):
        assert_outcome(client.get("/fhir/r4/Patient", params={"identifier": bad},
                                  headers=clinic.ehr), 400, "invalid", expression="identifier")
    assert_outcome(client.get("/fhir/r4/Patient", params={"identifier": "x", "name": "y"},
                              headers={**clinic.ehr, "Prefer": "handling=strict"}),
                   400, "not-supported", expression="name")
    assert_outcome(client.get("/fhir/r4/Patient", params={"identifier": "x"}), 401, "login")


@pytest.mark.parametrize(("accept", "status"), [
    ("application/fhir+json; fhirVersion=4.0", 200),
    ("application/fhir+json; fhirVersion=4.0.1", 200),
    ("application/fhir+json; fhirVersion=3.0", 406),
    ("application/fhir+json; fhirVersion=3.0, application/fhir+json; fhirVersion=4.0", 200),
    ("application/fhir+json; q=0", 406),
])
def test_an_accept_for_another_fhir_version_only_is_406(
    client: TestClient, clinic: Clinic, accept: str, status: int
) -> None:
    """http.html, "FHIR version parameter": this server answers R4 (4.0) only."""
    r = search(client, clinic, headers={"Accept": accept})
    if status == 200:
        assert r.status_code == 200, r.text
    else:
        assert_outcome(r, 406, "not-supported", expression="Accept")
