"""FHIR R4 read endpoints for EHR integrations (JSON, ``application/fhir+json``).

``GET /fhir/r4/Patient/{id}``, ``GET /fhir/r4/Device/{id}`` and
``GET /fhir/r4/Observation?patient=..[&code=..]``: a ``searchset`` Bundle with one Observation
per gait metric per analysed session (session mean; the SD as a component), the recording
Device and one Provenance per session (``search.mode = include``).

Codes: LOINC where it has a term for exactly the measurement (:data:`LOINC_CODES`, each cited in
docs/api.md), the local CodeSystem :data:`CODE_SYSTEM` (documented in docs/api.md) otherwise.
Today LOINC has none: the LOINC terms found for walking speed, gait symmetry and the like are
other measurements (24-hour activity statistics, a timed 4-metre walk test, a wearable's
percentage of asymmetric steps), and none for step length or swing time was found, so every
metric is coded locally. Category ``activity`` from HL7's observation-category CodeSystem; UCUM
units.
"""

from __future__ import annotations

import re
import uuid
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta, timezone
from typing import Annotated, Any
from urllib.parse import quote, urlencode

from fastapi import APIRouter, Query, Request
from fastapi.responses import JSONResponse

from app.api.problems import ApiError
from app.api.reads import FhirRead
from app.db import repository as repo
from app.db.models import Device, GaitSession, Patient, SessionSummary

FHIR_JSON = "application/fhir+json"
CODE_SYSTEM = "https://afogait.example/fhir/CodeSystem/gait-metrics"
UCUM = "http://unitsofmeasure.org"
LOINC = "http://loinc.org"
CATEGORY = {
    "coding": [
        {
            "system": "http://terminology.hl7.org/CodeSystem/observation-category",
            "code": "activity",
            "display": "Activity",
        }
    ]
}

METRICS: dict[str, tuple[str, str, str]] = {
    # code: (summary gait key, display, UCUM unit)
    "walking-speed": ("walking_speed_m_s", "Walking speed (session mean)", "m/s"),
    "step-length-left": ("step_length_left_m", "Step length, left (session mean)", "m"),
    "step-length-right": ("step_length_right_m", "Step length, right (session mean)", "m"),
    "swing-time-left": ("swing_time_left_s", "Swing time, left (session mean)", "s"),
    "swing-time-right": ("swing_time_right_s", "Swing time, right (session mean)", "s"),
    "si-step-length": ("si_step_length_pct", "Symmetry index of step length (Eq. 3-1)", "%"),
    "si-swing-time": ("si_swing_time_pct", "Symmetry index of swing time (Eq. 3-1)", "%"),
}

METHODS = {
    "measured": "measured by the AFO's IMU (an event interval every feasible model solution meets)",
    "constrained": "PPCLMP model output pinned by the AFO IMU's constraints",
    "model": "PPCLMP model estimate, not observed by the AFO's IMU (the other leg's toe-off is "
             "not seen)",
}
"""Observation.method text per summary ``basis`` (app.analysis.session.summary_basis)."""

LOINC_CODES: dict[str, tuple[str, str]] = {}
"""Metric code -> (LOINC code, LOINC display), only where LOINC has a term for this very
measurement (a per-session mean over gait cycles measured by an IMU); such a metric is coded
with LOINC first and the local code second. Empty: docs/api.md lists the LOINC terms checked
and why none fits."""

ISSUE_TYPES = {
    400: "invalid",
    401: "login",
    403: "forbidden",
    404: "not-found",
    405: "not-supported",
    406: "not-supported",
    409: "conflict",
    410: "deleted",
    413: "too-costly",
    415: "not-supported",
    422: "invalid",
    429: "throttled",
    500: "exception",
    503: "transient",
}
"""HTTP status -> OperationOutcome.issue.code (http://hl7.org/fhir/issue-type) of an error."""


class FhirError(ApiError):
    """An :class:`ApiError` of the FHIR facade with the FHIR issue type when the status alone
    does not say it (e.g. ``not-supported`` for a 400 about a modifier the server lacks)."""

    def __init__(
        self, status: int, detail: str, *, param: str | None, issue_code: str | None = None
    ) -> None:
        super().__init__(
            status,
            detail,
            errors=[{"message": detail, "field": param}] if param else None,
        )
        self.issue_code = issue_code


def operation_outcome(
    *, status: int, detail: str, errors: list[dict[str, Any]] | None, issue_code: str | None
) -> dict[str, Any]:
    """The OperationOutcome of an error: one issue per located error (``expression`` and the
    R4 ``location`` ``http.<parameter>`` naming the parameter or field), or one issue."""
    code = issue_code or ISSUE_TYPES.get(status, "exception" if status >= 500 else "processing")
    located = [e for e in errors or [] if e.get("field")]

    def issue(diagnostics: str, field: str | None) -> dict[str, Any]:
        out: dict[str, Any] = {"severity": "error", "code": code, "diagnostics": diagnostics}
        if field:
            out["expression"] = [field]
            out["location"] = [f"http.{field}"]
        return out

    if len(located) <= 1:
        issues = [issue(detail, located[0]["field"] if located else None)]
    else:
        issues = [issue(f"{e['field']}: {e.get('message') or detail}", e["field"]) for e in located]
    return {"resourceType": "OperationOutcome", "issue": issues}


def outcome_response(
    *,
    status: int,
    detail: str,
    errors: list[dict[str, Any]] | None = None,
    headers: dict[str, str] | None = None,
    issue_code: str | None = None,
) -> JSONResponse:
    """An error under ``/fhir/`` (app.api.problems renders every error there with this)."""
    body = operation_outcome(status=status, detail=detail, errors=errors, issue_code=issue_code)
    return JSONResponse(body, status_code=status, headers=headers, media_type=FHIR_JSON)


_OUTCOME_SCHEMA = {
    "type": "object",
    "required": ["resourceType", "issue"],
    "properties": {
        "resourceType": {"const": "OperationOutcome"},
        "issue": {
            "type": "array",
            "items": {
                "type": "object",
                "required": ["severity", "code"],
                "properties": {
                    "severity": {"type": "string"},
                    "code": {"type": "string"},
                    "diagnostics": {"type": "string"},
                    "expression": {"type": "array", "items": {"type": "string"}},
                    "location": {"type": "array", "items": {"type": "string"}},
                },
            },
        },
    },
}
_ERRORS: dict[int | str, dict[str, Any]] = {
    status: {
        "description": f"{text} (an OperationOutcome)",
        "content": {FHIR_JSON: {"schema": _OUTCOME_SCHEMA}},
    }
    for status, text in (
        (400, "invalid search parameter"),
        (401, "not authenticated"),
        (403, "not permitted"),
        (404, "no such resource (or another organisation's)"),
        (406, "the requested _format is not supported"),
        (422, "invalid or missing parameter"),
    )
}

router = APIRouter(prefix="/fhir/r4", tags=["fhir"], responses=_ERRORS)


def metric_coding(code: str) -> list[dict[str, str]]:
    """The Observation.code codings of one metric: LOINC (when mapped), then the local code."""
    display = METRICS[code][1]
    local = {"system": CODE_SYSTEM, "code": code, "display": display}
    if code in LOINC_CODES:
        loinc, loinc_display = LOINC_CODES[code]
        return [{"system": LOINC, "code": loinc, "display": loinc_display}, local]
    return [local]


def fhir_response(resource: dict[str, Any], status: int = 200) -> JSONResponse:
    return JSONResponse(resource, status_code=status, media_type=FHIR_JSON)


def _ref(kind: str, id: uuid.UUID | str) -> dict[str, str]:
    return {"reference": f"{kind}/{id}"}


def patient_resource(patient: Patient) -> dict[str, Any]:
    resource: dict[str, Any] = {
        "resourceType": "Patient",
        "id": str(patient.id),
        "meta": {"lastUpdated": patient.updated_at.isoformat()},
        "identifier": [
            {
                "use": "usual",
                "system": f"urn:afogait:organisation:{patient.organisation_id}:mrn",
                "value": patient.mrn,
            }
        ],
        "name": [{"text": patient.display_name}],
        "gender": patient.sex,
        "active": True,
    }
    return resource


def device_resource(device: Device, afo_label: str | None) -> dict[str, Any]:
    resource: dict[str, Any] = {
        "resourceType": "Device",
        "id": str(device.id),
        "status": "inactive" if device.revoked_at else "active",
        "serialNumber": device.serial,
        "type": {"text": "IMU on an ankle-foot orthosis"},
        "patient": _ref("Patient", device.patient_id),
    }
    if afo_label:
        resource["deviceName"] = [{"name": afo_label, "type": "user-friendly-name"}]
    return resource


def observation_resources(
    *, session: GaitSession, summary: SessionSummary, codes: set[str] | None
) -> list[dict[str, Any]]:
    gait = summary.summary.get("gait", {})
    basis = summary.summary.get("basis") or {}
    effective = (session.recorded_at or session.uploaded_at).isoformat()
    out = []
    for code, (key, display, unit) in METRICS.items():
        if codes is not None and code not in codes:
            continue
        stats = gait.get(key) or {}
        if stats.get("mean") is None:
            continue
        obs: dict[str, Any] = {
            "resourceType": "Observation",
            "id": f"{summary.id}-{code}",
            "status": "final",
            "category": [CATEGORY],
            "code": {"coding": metric_coding(code), "text": display},
            "subject": _ref("Patient", session.patient_id),
            "effectiveDateTime": effective,
            "issued": summary.created_at.isoformat(),
            "valueQuantity": {
                "value": float(stats["mean"]),
                "unit": unit,
                "system": UCUM,
                "code": unit,
            },
            "device": _ref("Device", session.device_id),
            "note": [
                {
                    "text": f"mean over {stats.get('n')} feasible gait cycles of session "
                    f"{session.id} (analysis {summary.analysis_id})"
                }
            ],
        }
        if basis.get(key) in METHODS:
            obs["method"] = {"text": METHODS[basis[key]]}
        if stats.get("sd") is not None:
            obs["component"] = [
                {
                    "code": {"text": "standard deviation over cycles"},
                    "valueQuantity": {
                        "value": float(stats["sd"]),
                        "unit": unit,
                        "system": UCUM,
                        "code": unit,
                    },
                }
            ]
        out.append(obs)
    return out


def provenance_resource(
    *,
    session: GaitSession,
    summary: SessionSummary,
    targets: list[dict[str, Any]],
    model_version: str,
) -> dict[str, Any]:
    return {
        "resourceType": "Provenance",
        "id": f"{summary.id}-provenance",
        "target": [_ref("Observation", t["id"]) for t in targets],
        "recorded": summary.created_at.isoformat(),
        "activity": {"text": f"afogait gait analysis ({model_version})"},
        "agent": [
            {
                "type": {"text": "performer"},
                "who": _ref("Device", session.device_id),
            },
            {
                "type": {"text": "assembler"},
                "who": {"display": f"afogait {model_version}"},
            },
        ],
        "entity": [
            {
                "role": "source",
                "what": {
                    "identifier": {"system": "urn:afogait:session-sha256", "value": session.sha256},
                    "display": session.source_name,
                },
            }
        ],
    }


def _patient_id(raw: str) -> uuid.UUID:
    value = raw.removeprefix("Patient/")
    try:
        return uuid.UUID(value)
    except ValueError:
        raise FhirError(
            400, f"patient must be a Patient id, got {raw!r}", param="patient"
        ) from None


def _split_unescaped(value: str, sep: str) -> list[str]:
    """``value`` split at each ``sep`` not escaped with a backslash (search.html "Escaping";
    the escapes are kept: :func:`_unescape` removes them)."""
    parts, current, escaped = [], [], False
    for ch in value:
        if escaped:
            current.append("\\" + ch)
            escaped = False
        elif ch == "\\":
            escaped = True
        elif ch == sep:
            parts.append("".join(current))
            current = []
        else:
            current.append(ch)
    if escaped:
        current.append("\\")
    parts.append("".join(current))
    return parts


def _unescape(value: str, param: str) -> str:
    out, i = [], 0
    while i < len(value):
        if value[i] == "\\":
            if i + 1 >= len(value) or value[i + 1] not in ",|$\\":
                raise FhirError(
                    400, f"{param}: invalid escape in {value!r} (only \\, \\| \\$ \\\\)",
                    param=param,
                )  # fmt: skip
            out.append(value[i + 1])
            i += 2
        else:
            out.append(value[i])
            i += 1
    return "".join(out)


def _codes(raw: str) -> set[str]:
    """The metric codes one ``code`` value (a comma-separated OR of tokens) matches. A token
    is ``code`` (any system), ``system|code``, ``system|`` (any code of the system) or
    ``|code`` (a code without a system: ours all have one, so none)."""
    by_loinc = {loinc: metric for metric, (loinc, _) in LOINC_CODES.items()}
    codes: set[str] = set()
    for token in _split_unescaped(raw, ","):
        pieces = _split_unescaped(token, "|")
        if not token.strip() or len(pieces) > 2 or all(not p.strip() for p in pieces):
            raise FhirError(
                400,
                f"code: malformed token {token!r} in {raw!r}; expected [system|]code, "
                "comma-separated",
                param="code",
            )
        if len(pieces) == 1:
            system, code = None, _unescape(pieces[0].strip(), "code")
        else:
            system, code = (_unescape(p.strip(), "code") for p in pieces)
        if system == "":
            continue  # a code without a system: every code of ours has one
        if system == LOINC:
            if not code:
                codes.update(by_loinc.values())
            elif code in by_loinc:
                codes.add(by_loinc[code])
            continue  # (a LOINC code we do not use: nothing of ours matches)
        if system is not None and system != CODE_SYSTEM:
            continue  # another system: nothing of ours matches
        if system == CODE_SYSTEM and not code:
            codes.update(METRICS)
            continue
        if system is None and code in by_loinc:
            codes.add(by_loinc[code])
            continue
        if code not in METRICS:
            raise FhirError(
                400, f"unknown code {token!r}; known: {', '.join(METRICS)}", param="code"
            )
        codes.add(code)
    return codes


# ------------------------------------------------------------------------------- date search
DATE_PREFIXES = ("eq", "ne", "gt", "lt", "ge", "le", "sa", "eb")
_DATE = re.compile(
    r"(?P<prefix>[a-z]{2})?(?P<year>[0-9]{4})(?:-(?P<month>[0-9]{2})(?:-(?P<day>[0-9]{2})"
    r"(?:T(?P<hour>[0-9]{2}):(?P<minute>[0-9]{2})(?::(?P<second>[0-9]{2})(?:\.(?P<fraction>[0-9]+))?)?"
    r"(?P<tz>Z|[+-][0-9]{2}:[0-9]{2})?)?)?)?",
    re.ASCII,
)
_MAX_INSTANT = datetime.max.replace(tzinfo=UTC)


@dataclass(frozen=True)
class DateCriterion:
    """One ``date`` value: a prefix and the half-open range ``[low, high)`` its precision
    implies (search.html, "date": ``2026-03`` is all of March)."""

    prefix: str
    low: datetime
    high: datetime

    def matches(self, t: datetime) -> bool:
        """Whether the instant ``t`` (an Observation's effectiveDateTime, a point) matches."""
        inside = self.low <= t < self.high
        return {
            "eq": inside,
            "ne": not inside,
            "gt": t >= self.high,
            "sa": t >= self.high,
            "lt": t < self.low,
            "eb": t < self.low,
            "ge": t >= self.low,
            "le": t < self.high,
        }[self.prefix]


def _date_criterion(value: str) -> DateCriterion:
    """One date value (without a time zone the day, or the time, is UTC's)."""

    def bad(why: str) -> FhirError:
        return FhirError(400, f"date: {why}, got {value!r}", param="date")

    m = _DATE.fullmatch(value)
    if m is None:
        raise bad(
            "expected [prefix]YYYY[-MM[-DD[Thh:mm[:ss[.fff]][Z|+hh:mm]]]] with a prefix of "
            + ", ".join(DATE_PREFIXES)
        )
    prefix = m["prefix"] or "eq"
    if prefix == "ap":
        raise FhirError(
            400, f"date: the prefix 'ap' is not supported, got {value!r}", param="date",
            issue_code="not-supported",
        )  # fmt: skip
    if prefix not in DATE_PREFIXES:
        raise bad(f"unknown prefix {prefix!r} (one of {', '.join(DATE_PREFIXES)})")
    tz = UTC
    if m["tz"] and m["tz"] != "Z":
        sign = 1 if m["tz"][0] == "+" else -1
        hours, minutes = int(m["tz"][1:3]), int(m["tz"][4:6])
        if hours > 14 or minutes > 59 or (hours == 14 and minutes):
            raise bad("a time zone offset is at most 14:00")
        tz = timezone(sign * timedelta(hours=hours, minutes=minutes))
    try:
        year = int(m["year"])
        if m["month"] is None:
            low = datetime(year, 1, 1, tzinfo=tz)
            step = lambda: datetime(year + 1, 1, 1, tzinfo=tz)  # noqa: E731
        elif m["day"] is None:
            month = int(m["month"])
            low = datetime(year, month, 1, tzinfo=tz)
            step = lambda: (  # noqa: E731
                datetime(year + 1, 1, 1, tzinfo=tz)
                if month == 12
                else datetime(year, month + 1, 1, tzinfo=tz)
            )
        else:
            day = datetime(year, int(m["month"]), int(m["day"]), tzinfo=tz)
            if m["hour"] is None:
                low, width = day, timedelta(days=1)
            else:
                low = day.replace(hour=int(m["hour"]), minute=int(m["minute"]))
                width = timedelta(minutes=1)
                if m["second"] is not None:
                    low = low.replace(second=int(m["second"]))
                    width = timedelta(seconds=1)
                    if m["fraction"]:
                        digits = m["fraction"][:6]
                        low = low.replace(microsecond=int(digits.ljust(6, "0")))
                        width = timedelta(microseconds=10 ** max(0, 6 - len(m["fraction"])))
            step = lambda: low + width  # noqa: E731
    except ValueError:
        raise bad("not a valid date or time") from None
    try:
        high = step()
    except (ValueError, OverflowError):
        high = _MAX_INSTANT
    return DateCriterion(prefix=prefix, low=low, high=high)


def _date_criteria(values: list[str]) -> list[list[DateCriterion]]:
    """Each ``date`` parameter (all must match) as its comma-separated values (any may)."""
    out = []
    for raw in values:
        if not raw:
            raise FhirError(400, "date: empty value", param="date")
        out.append([_date_criterion(v) for v in raw.split(",")])
    return out


# ------------------------------------------------------------------------- result parameters
MAX_COUNT = 1000
"""Largest page (``_count``): a larger ``_count`` gives pages of this size (the self link
says so)."""
MAX_OFFSET = 1_000_000_000
JSON_FORMATS = frozenset(
    {"json", "application/json", "application/fhir+json", "application/json+fhir"}
)
"""``_format`` values answered (all JSON); xml, turtle and anything else get 406."""
SEARCH_PARAMETERS = frozenset({"patient", "code", "date", "_count", "_offset", "_format"})
"""The Observation search's parameters; others are ignored, or 400 with
``Prefer: handling=strict``. ``_offset`` is this server's page position (the ``next`` link)."""


def _single(request: Request, name: str) -> str | None:
    values = request.query_params.getlist(name)
    if len(set(values)) > 1:
        raise FhirError(400, f"{name} is given more than once", param=name)
    return values[0] if values else None


def _integer(raw: str | None, name: str, *, low: int, high: int | None = None) -> int | None:
    if raw is None:
        return None
    if not re.fullmatch(r"[0-9]{1,12}", raw, re.ASCII) or int(raw) < low:
        kind = "a positive integer" if low == 1 else "a non-negative integer"
        raise FhirError(400, f"{name} must be {kind}, got {raw!r}", param=name)
    value = int(raw)
    return min(value, high) if high is not None else value


def _media_type(value: str) -> str:
    # an unencoded '+' arrives as a space: "application/fhir json" means application/fhir+json
    return value.split(";", 1)[0].strip().lower().replace(" ", "+")


_JSON_RANGES = JSON_FORMATS | {"*/*", "application/*"}


def check_format(request: Request) -> str | None:
    """``_format`` (or, without it, the Accept header) asks for JSON, or 406. Returns the
    ``_format`` given, for the self link."""
    raw = _single(request, "_format")
    if raw is not None:
        if _media_type(raw) not in JSON_FORMATS:
            raise FhirError(
                406,
                f"_format {raw!r} is not supported; this server answers JSON only "
                "(json, application/json, application/fhir+json)",
                param="_format",
                issue_code="not-supported",
            )
        return raw
    accept = request.headers.get("accept")
    if accept:
        ranges = []
        for item in accept.split(","):
            media, *params = (p.strip() for p in item.split(";"))
            q = next((p[2:] for p in params if p.lower().startswith("q=")), "1")
            if q.strip() not in ("0", "0.0", "0.00", "0.000"):
                ranges.append(media.lower())
        if ranges and not any(r in _JSON_RANGES for r in ranges):
            raise FhirError(
                406,
                f"Accept {accept!r} is not supported; this server answers "
                "application/fhir+json only",
                param="Accept",
                issue_code="not-supported",
            )
    return None


def _strict(request: Request) -> bool:
    """``Prefer: handling=strict`` (http.html / search.html "Handling Errors")."""
    handling = None
    for pref in request.headers.get("prefer", "").replace(";", ",").split(","):
        key, _, value = pref.strip().partition("=")
        if key.strip().lower() == "handling":
            handling = value.strip().strip('"').lower()
    return handling == "strict"


def _unknown_parameters(request: Request) -> None:
    """Modifiers are not supported (400: ignoring ``code:not`` would answer the opposite);
    unknown parameters are ignored unless the client asked for strict handling."""
    unknown = []
    for name in dict.fromkeys(request.query_params.keys()):
        base, colon, modifier = name.partition(":")
        if colon and base in SEARCH_PARAMETERS:
            raise FhirError(
                400,
                f"the modifier {modifier!r} of {base!r} is not supported ({name})",
                param=name,
                issue_code="not-supported",
            )
        if name not in SEARCH_PARAMETERS:
            unknown.append(name)
    if unknown and _strict(request):
        raise FhirError(
            400,
            f"unknown search parameter {unknown[0]!r} (Prefer: handling=strict); supported: "
            + ", ".join(sorted(SEARCH_PARAMETERS - {"_offset"})),
            param=unknown[0],
            issue_code="not-supported",
        )


@router.get("/Patient/{patient_id}", response_class=JSONResponse)
def read_patient(request: Request, patient_id: uuid.UUID, ctx: FhirRead) -> JSONResponse:
    check_format(request)
    return fhir_response(patient_resource(ctx.patient(patient_id, audit_as="fhir:Patient")))


@router.get("/Device/{device_id}", response_class=JSONResponse)
def read_device(request: Request, device_id: uuid.UUID, ctx: FhirRead) -> JSONResponse:
    check_format(request)
    device = ctx.get(repo.get_device, "device", device_id=device_id)
    afo = repo.get_afo(db=ctx.db, principal=ctx.principal, afo_id=device.afo_id)
    ctx.audit("fhir:Device", resource_id=device.id, patient_id=device.patient_id)
    return fhir_response(device_resource(device, afo.label if afo else None))


@router.get("/Observation", response_class=JSONResponse)
def search_observations(
    request: Request,
    ctx: FhirRead,
    patient: Annotated[str, Query(description="Patient id (or Patient/{id})")],
    code: Annotated[
        list[str] | None,
        Query(description="comma-separated [system|]code (any of them); repeated: all"),
    ] = None,
    date: Annotated[
        list[str] | None,
        Query(
            description="effective time, [eq|ne|gt|lt|ge|le|sa|eb]YYYY[-MM[-DD[Thh:mm[:ss]]]]"
            "[Z|+hh:mm] (comma-separated: any; repeated: all)"
        ),
    ] = None,
    count: Annotated[
        str | None, Query(alias="_count", description=f"page size, 1 to {MAX_COUNT}")
    ] = None,
    offset: Annotated[
        str | None, Query(alias="_offset", description="page position (from the next link)")
    ] = None,
    format_: Annotated[
        str | None,
        Query(alias="_format", description="json, application/json or application/fhir+json"),
    ] = None,
) -> JSONResponse:
    # (the parameters are declared for the OpenAPI document; they are read, repeated ones
    # included, from request.query_params)
    db, reader = ctx.db, ctx.principal
    applied_format = check_format(request)
    _unknown_parameters(request)
    pid = _patient_id(_single(request, "patient") or patient)
    code_values = request.query_params.getlist("code")
    code_sets = [_codes(v) for v in code_values]
    codes: set[str] | None = None
    for one in code_sets:
        codes = one if codes is None else codes & one
    dates = _date_criteria(request.query_params.getlist("date"))
    page_size = _integer(_single(request, "_count"), "_count", low=1, high=MAX_COUNT)
    start = _integer(_single(request, "_offset"), "_offset", low=0, high=None) or 0
    if start > MAX_OFFSET:
        raise FhirError(400, f"_offset must be at most {MAX_OFFSET}", param="_offset")
    if page_size is None:
        start = 0  # no paging without _count: every match, as the self link says

    found = repo.get_patient(db=db, principal=reader, patient_id=pid)
    matched: list[tuple[GaitSession, SessionSummary, list[dict[str, Any]]]] = []
    if found is not None:
        for session, summary in repo.patient_summaries(db=db, principal=reader, patient_id=pid):
            effective = session.recorded_at or session.uploaded_at
            if not all(any(c.matches(effective) for c in any_of) for any_of in dates):
                continue
            observations = observation_resources(session=session, summary=summary, codes=codes)
            if observations:
                matched.append((session, summary, observations))
    total = sum(len(obs) for _, _, obs in matched)
    end = total if page_size is None else min(total, start + page_size)

    entries: list[dict[str, Any]] = []
    includes: list[dict[str, Any]] = []
    devices: dict[uuid.UUID, dict[str, Any]] = {}
    position = 0
    for session, summary, observations in matched:
        on_page = observations[max(0, start - position) : max(0, end - position)]
        position += len(observations)
        if not on_page:
            continue
        entries.extend(on_page)
        analysis = repo.get_analysis(db=db, principal=reader, analysis_id=summary.analysis_id)
        includes.append(
            provenance_resource(
                session=session,
                summary=summary,
                targets=observations,
                model_version=analysis.model_version if analysis else "unknown",
            )
        )
        if session.device_id not in devices:
            device = repo.get_device(db=db, principal=reader, device_id=session.device_id)
            afo = repo.get_afo(db=db, principal=reader, afo_id=session.afo_id)
            if device is not None:
                devices[session.device_id] = device_resource(device, afo.label if afo else None)
    includes.extend(devices.values())
    if found is not None:
        ctx.audit("fhir:Observation", patient_id=pid)

    base = str(request.base_url).rstrip("/") + "/fhir/r4"
    applied: list[tuple[str, str]] = [("patient", str(pid))]
    applied += [("code", v) for v in code_values]
    applied += [("date", v) for v in request.query_params.getlist("date")]
    if applied_format is not None:
        applied.append(("_format", applied_format))

    def url(at: int) -> str:
        params = list(applied)
        if page_size is not None:
            params.append(("_count", str(page_size)))
            if at:
                params.append(("_offset", str(at)))
        return f"{base}/Observation?{urlencode(params, quote_via=quote)}"

    links = [{"relation": "self", "url": url(start)}]
    if page_size is not None:
        if start > 0:
            links.append({"relation": "previous", "url": url(max(0, start - page_size))})
        if end < total:
            links.append({"relation": "next", "url": url(end)})

    def entry(resource: dict[str, Any], mode: str) -> dict[str, Any]:
        return {
            "fullUrl": f"{base}/{resource['resourceType']}/{resource['id']}",
            "resource": resource,
            "search": {"mode": mode},
        }

    bundle = {
        "resourceType": "Bundle",
        "type": "searchset",
        "total": total,
        "link": links,
        "entry": [entry(r, "match") for r in entries] + [entry(r, "include") for r in includes],
    }
    return fhir_response(bundle)
