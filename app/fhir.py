"""FHIR R4 read endpoints for EHR integrations (JSON, ``application/fhir+json``).

``GET /fhir/r4/metadata`` (the CapabilityStatement, without authentication),
``GET /fhir/r4/Patient/{id}``, ``/Device/{id}``, ``/Observation/{id}``, ``/Provenance/{id}``
and ``GET /fhir/r4/Observation?patient=..[&code=..]``: a ``searchset`` Bundle with one
Observation per gait metric per analysed session (session mean; the SD as a component), the
recording Device and one Provenance per session (``search.mode = include``). Every ``fullUrl``
and reference the Bundle gives can be read. An id that is not one of ours (not a UUID, or not
``<summary id>-<metric code>``) is an unknown resource: 404, as for another organisation's.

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
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta, timezone
from typing import Annotated, Any
from urllib.parse import quote, urlencode

from fastapi import APIRouter, Query, Request
from fastapi.responses import JSONResponse

from app import __version__
from app.api.problems import ApiError
from app.api.reads import FhirRead, ReadContext
from app.api.service import not_found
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

UPLOAD_TIME_NOTE = ("the recording carried no start time: effectiveDateTime is the time the "
                    "session was uploaded, not when the patient walked")
"""Observation.note for a session without a recording date (its effectiveDateTime is the
upload's)."""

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


DECIMALS = {"m": 3, "s": 3, "m/s": 3, "%": 1}
"""Decimal places of a value by unit (mm, ms, mm/s, 0.1 percentage points): a FHIR decimal's
precision is significant (datatypes.html#decimal), so a session mean of 0.45999999999999996 m
would claim 17 digits; the REST API keeps the stored value unrounded."""


def _decimal(value: Any, unit: str) -> float:
    return round(float(value), DECIMALS[unit])


def metric_coding(code: str) -> list[dict[str, str]]:
    """The Observation.code codings of one metric: LOINC (when mapped), then the local code."""
    display = METRICS[code][1]
    local = {"system": CODE_SYSTEM, "code": code, "display": display}
    if code in LOINC_CODES:
        loinc, loinc_display = LOINC_CODES[code]
        return [{"system": LOINC, "code": loinc, "display": loinc_display}, local]
    return [local]


def base_url(request: Request) -> str:
    """This server's FHIR base (``http://host/fhir/r4``), which fullUrls and links start with."""
    return str(request.base_url).rstrip("/") + "/fhir/r4"


def search_entry(base: str, resource: dict[str, Any], mode: str) -> dict[str, Any]:
    """A searchset Bundle's entry: the resource, its fullUrl (readable) and its search mode
    (``match`` or ``include``)."""
    return {
        "fullUrl": f"{base}/{resource['resourceType']}/{resource['id']}",
        "resource": resource,
        "search": {"mode": mode},
    }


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
                "system": mrn_system(patient.organisation_id),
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


@dataclass(frozen=True)
class Revisions:
    """Where a session summary stands among the session's analyses: the summary of the
    analysis it replaced (the session was analysed again, e.g. for a corrected body) and the
    one that replaced it (None for each when there is none)."""

    replaces: SessionSummary | None = None
    replaced_by: SessionSummary | None = None

    @staticmethod
    def of(summary: SessionSummary,
           history: dict[uuid.UUID, list[SessionSummary]]) -> Revisions:
        """``summary``'s place among its session's summaries in ``history``
        (:func:`repo.summary_history`: oldest first)."""
        ids = [s.id for s in history.get(summary.session_id, [])]
        if summary.id not in ids:  # pragma: no cover - history is read with the summary
            return Revisions()
        k = ids.index(summary.id)
        mine = history[summary.session_id]
        return Revisions(replaces=mine[k - 1] if k > 0 else None,
                         replaced_by=mine[k + 1] if k + 1 < len(mine) else None)


SUPERSEDED = {
    "system": "urn:afogait:fhir:tag",
    "code": "superseded",
    "display": "replaced by a later analysis of the same session",
}
"""The meta tag of an Observation whose session was analysed again (its replacement is named
in its note): it stays readable and ``final`` as it was issued, and searches no longer return it."""


def _has_metric(summary: SessionSummary, code: str) -> bool:
    key = METRICS[code][0]
    return (summary.summary.get("gait", {}).get(key) or {}).get("mean") is not None


def _revision_notes(code: str, revisions: Revisions) -> list[dict[str, str]]:
    """Observation.note entries linking an Observation to the one of the same metric it
    replaces and the one replacing it."""
    notes = []
    earlier, later = revisions.replaces, revisions.replaced_by
    if earlier is not None and _has_metric(earlier, code):
        notes.append({"text": f"replaces Observation/{earlier.id}-{code} of the session's "
                              f"earlier analysis {earlier.analysis_id} (the session was "
                              f"analysed again)"})
    if later is not None:
        what = (f"by Observation/{later.id}-{code}" if _has_metric(later, code)
                else "(the new analysis has no value of this metric)")
        notes.append({"text": f"replaced {what}: the session was analysed again (analysis "
                              f"{later.analysis_id}); searches return the newest analysis"})
    return notes


def observation_resources(
    *, session: GaitSession, summary: SessionSummary, codes: set[str] | None,
    revisions: Revisions = Revisions(),  # frozen: one shared default is safe
) -> list[dict[str, Any]]:
    """One Observation per metric of the session summary (``codes``: only those), as
    ``amended`` when it replaces an earlier analysis's of that metric (observation-status:
    modified after being final), tagged :data:`SUPERSEDED` when a later analysis replaced it,
    with notes that link the replaced and the replacing ones."""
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
            "status": ("amended" if revisions.replaces is not None
                       and _has_metric(revisions.replaces, code) else "final"),
            "category": [CATEGORY],
            "code": {"coding": metric_coding(code), "text": display},
            "subject": _ref("Patient", session.patient_id),
            "effectiveDateTime": effective,
            "issued": summary.created_at.isoformat(),
            "valueQuantity": {
                "value": _decimal(stats["mean"], unit),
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
        if session.recorded_at is None:  # say which time effectiveDateTime is
            obs["note"].append({"text": UPLOAD_TIME_NOTE})
        obs["note"].extend(_revision_notes(code, revisions))
        if revisions.replaced_by is not None:  # in meta: kept by every _summary / _elements view
            obs["meta"] = {"tag": [SUPERSEDED]}
        if basis.get(key) in METHODS:
            obs["method"] = {"text": METHODS[basis[key]]}
        if stats.get("sd") is not None:
            obs["component"] = [
                {
                    "code": {"text": "standard deviation over cycles"},
                    "valueQuantity": {
                        "value": _decimal(stats["sd"], unit),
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
    revisions: Revisions = Revisions(),  # frozen: one shared default is safe
) -> dict[str, Any]:
    """The Provenance of a session summary's Observations: the device that recorded the
    session and afogait's build that analysed it; the stored file as its source and, when it
    replaces an earlier analysis's Observations, those as the ones it revises."""
    earlier = revisions.replaces
    codes = [_observation_key(t["id"])[1] for t in targets]
    revised = [] if earlier is None else [
        {"role": "revision", "what": _ref("Observation", f"{earlier.id}-{code}")}
        for code in codes if _has_metric(earlier, code)]
    return {
        "resourceType": "Provenance",
        "id": f"{summary.id}{PROVENANCE_SUFFIX}",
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
            },
            *revised,
        ],
    }


PROVENANCE_SUFFIX = "-provenance"
"""A Provenance's id is its session summary's id and this suffix (one per analysed session)."""


SEARCH_PARAMETER_DOCS = (
    ("patient", "reference", "required; <id> or Patient/<id>"),
    ("code", "token", f"[system|]code, comma-separated: any; codes of {CODE_SYSTEM}"),
    ("date", "date", "effectiveDateTime (recording, else upload time); prefixes eq ne gt lt "
     "ge le sa eb"),
)
"""The Observation search's parameters as the CapabilityStatement lists them (the result
parameters _count, _summary, _elements, _format are FHIR's own)."""


PATIENT_SEARCH_PARAMETER_DOCS = (
    ("identifier", "token", "required; [system|]MRN, the MRN ignoring case (system "
     "urn:afogait:organisation:<organisation id>:mrn)"),
)
"""The Patient search's parameters as the CapabilityStatement lists them."""


def _search_params(docs: tuple[tuple[str, str, str], ...]) -> list[dict[str, str]]:
    return [{"name": name, "type": kind, "documentation": text} for name, kind, text in docs]


def capability_resource(base: str) -> dict[str, Any]:
    """This server's CapabilityStatement (R4 capabilitystatement.html; kind ``instance``)."""
    read = [{"code": "read"}]
    return {
        "resourceType": "CapabilityStatement",
        "status": "active",
        "date": "2026-12-25",
        "publisher": "afogait",
        "kind": "instance",
        "software": {"name": "afogait", "version": __version__},
        "implementation": {
            "description": "afogait gait analyses of ankle-foot orthosis wearers (read only)",
            "url": base,
        },
        "fhirVersion": "4.0.1",
        "format": ["application/fhir+json", "json"],
        "rest": [
            {
                "mode": "server",
                "documentation": "Results of afogait's analyses of IMU walking sessions: one "
                "Observation per gait metric per analysed session (docs/api.md).",
                "security": {
                    "service": [
                        {
                            "coding": [
                                {
                                    "system": "http://terminology.hl7.org/CodeSystem/"
                                    "restful-security-service",
                                    "code": "OAuth",
                                }
                            ]
                        }
                    ],
                    "description": "OAuth 2.0 bearer token: client_credentials grant at "
                    "/api/v1/auth/token with scope fhir.read (an EHR client), or a "
                    "clinician's token. Each organisation reads its own patients only.",
                },
                "resource": [
                    {
                        "type": "Patient",
                        "interaction": [*read, {"code": "search-type"}],
                        "searchParam": _search_params(PATIENT_SEARCH_PARAMETER_DOCS),
                    },
                    {"type": "Device", "interaction": read},
                    {
                        "type": "Observation",
                        "interaction": [*read, {"code": "search-type"}],
                        "searchParam": _search_params(SEARCH_PARAMETER_DOCS),
                    },
                    {"type": "Provenance", "interaction": read},
                ],
            }
        ],
    }


def _uuid_or_404(raw: str, what: str) -> uuid.UUID:
    """The UUID of a resource id, or 404 naming ``what``: an id that is no UUID names no
    resource of ours (http.html: a read of an unknown resource is 404), like another
    organisation's id."""
    if len(raw) != 36:  # the canonical form only (uuid.UUID also reads 32 hex digits, braces)
        raise not_found(what)
    try:
        return uuid.UUID(raw)
    except ValueError:
        raise not_found(what) from None


def _observation_key(observation_id: str) -> tuple[uuid.UUID, str]:
    """``<summary id>-<metric code>`` (:func:`observation_resources`' ids), or 404."""
    summary_id, code = _uuid_or_404(observation_id[:36], "Observation"), observation_id[37:]
    if observation_id[36:37] != "-" or code not in METRICS:
        raise not_found("Observation")
    return summary_id, code


def _analysed_session(
    ctx: ReadContext, summary_id: uuid.UUID, what: str
) -> tuple[GaitSession, SessionSummary]:
    """The caller's session summary ``summary_id`` and its session, or 404 naming ``what``."""
    summary = repo.get_session_summary(db=ctx.db, principal=ctx.principal, summary_id=summary_id)
    if summary is None:
        raise not_found(what)
    session = repo.get_session(db=ctx.db, principal=ctx.principal, session_id=summary.session_id)
    if session is None:
        raise not_found(what)
    return session, summary


def _revisions(ctx: ReadContext, session: GaitSession, summary: SessionSummary) -> Revisions:
    return Revisions.of(summary, repo.summary_history(db=ctx.db, principal=ctx.principal,
                                                      session_ids=[session.id]))


def _model_version(ctx: ReadContext, summary: SessionSummary) -> str:
    analysis = repo.get_analysis(db=ctx.db, principal=ctx.principal,
                                 analysis_id=summary.analysis_id)  # fmt: skip
    return analysis.model_version if analysis else "unknown"


SHOWN_CHARACTERS = 60
"""A value a message repeats is cut to this many characters (a 20,000-character ``code``
came back whole)."""


def _shown(value: str) -> str:
    """``value`` for a message: its repr, cut to :data:`SHOWN_CHARACTERS` with its length."""
    if len(value) <= SHOWN_CHARACTERS:
        return repr(value)
    return f"{value[:SHOWN_CHARACTERS]!r}... ({len(value)} characters)"


def _patient_id(raw: str) -> uuid.UUID:
    value = raw.removeprefix("Patient/")
    try:
        return uuid.UUID(value)
    except ValueError:
        raise FhirError(
            400, f"patient must be a Patient id, got {_shown(raw)}", param="patient"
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
                    400, f"{param}: invalid escape in {_shown(value)} (only \\, \\| \\$ \\\\)",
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
                f"code: malformed token {_shown(token)} in {_shown(raw)}; expected [system|]code, "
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
                400, f"unknown code {_shown(token)}; known: {', '.join(METRICS)}", param="code"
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
        return FhirError(400, f"date: {why}, got {_shown(value)}", param="date")

    m = _DATE.fullmatch(value)
    if m is None:
        raise bad(
            "expected [prefix]YYYY[-MM[-DD[Thh:mm[:ss[.fff]][Z|+hh:mm]]]] with a prefix of "
            + ", ".join(DATE_PREFIXES)
        )
    prefix = m["prefix"] or "eq"
    if prefix == "ap":
        raise FhirError(
            400, f"date: the prefix 'ap' is not supported, got {_shown(value)}", param="date",
            issue_code="not-supported",
        )  # fmt: skip
    if prefix not in DATE_PREFIXES:
        raise bad(f"unknown prefix {_shown(prefix)} (one of {', '.join(DATE_PREFIXES)})")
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
SEARCH_PARAMETERS = frozenset(
    {"patient", "code", "date", "_count", "_offset", "_format", "_summary", "_elements"}
)
"""The Observation search's parameters; others are ignored, or 400 with
``Prefer: handling=strict``. ``_offset`` is this server's page position (the ``next`` link)."""


def _single(request: Request, name: str) -> str | None:
    values = request.query_params.getlist(name)
    if len(set(values)) > 1:
        raise FhirError(400, f"{name} is given more than once", param=name)
    return values[0] if values else None


_HUGE = 10**18
"""What a run of more than 18 digits counts as (above every cap; Python refuses to convert
more than 4,300 digits)."""


def _integer(raw: str | None, name: str, *, low: int, high: int | None = None) -> int | None:
    """A non-negative decimal integer of any length, at least ``low``; above ``high``, ``high``."""
    if raw is None:
        return None
    if not re.fullmatch(r"[0-9]+", raw, re.ASCII) or (len(raw) <= 18 and int(raw) < low):
        kind = {0: "a non-negative integer", 1: "a positive integer"}[low]
        raise FhirError(400, f"{name} must be {kind}, got {_shown(raw)}", param=name)
    value = int(raw) if len(raw) <= 18 else _HUGE
    return min(value, high) if high is not None else value


def _media_type(value: str) -> str:
    # an unencoded '+' arrives as a space: "application/fhir json" means application/fhir+json
    return value.split(";", 1)[0].strip().lower().replace(" ", "+")


_JSON_RANGES = JSON_FORMATS | {"*/*", "application/*"}
FHIR_VERSIONS = frozenset({"4.0", "4.0.1"})
"""The ``fhirVersion`` media-type parameter values answered (R4); an Accept that asks only for
another version (``application/fhir+json; fhirVersion=3.0``) is 406."""


def check_format(request: Request) -> str | None:
    """``_format`` (or, without it, the Accept header) asks for JSON, or 406. Returns the
    ``_format`` given, for the self link."""
    raw = _single(request, "_format")
    if raw is not None:
        if _media_type(raw) not in JSON_FORMATS:
            raise FhirError(
                406,
                f"_format {_shown(raw)} is not supported; this server answers JSON only "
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
            version = next((p.split("=", 1)[1].strip().strip('"') for p in params
                            if p.lower().replace(" ", "").startswith("fhirversion=")), None)
            if version is not None and version not in FHIR_VERSIONS:
                continue  # another FHIR version (http.html "FHIR version parameter")
            if q.strip() not in ("0", "0.0", "0.00", "0.000"):
                ranges.append(media.lower())
        if not ranges or not any(r in _JSON_RANGES for r in ranges):
            raise FhirError(
                406,
                f"Accept {_shown(accept)} is not supported; this server answers "
                "application/fhir+json only",
                param="Accept",
                issue_code="not-supported",
            )
    return None


SUBSETTED = {
    "system": "http://terminology.hl7.org/CodeSystem/v3-ObservationValue",
    "code": "SUBSETTED",
    "display": "Resource encoded in summary mode",
}


SUMMARY_MODES = ("true", "text", "data", "count", "false")
"""search.html#summary's ``_summary`` values, all answered by the searches (a read: all but
``count``)."""

RESOURCE_SUMMARY_ELEMENTS = frozenset({"resourceType", "id", "meta", "implicitRules"})
"""Resource's elements marked summary in R4, kept in every summary."""

SUMMARY_ELEMENTS: dict[str, frozenset[str]] = {
    "Observation": frozenset({
        "identifier", "basedOn", "partOf", "status", "code", "subject", "focus", "encounter",
        "effectiveDateTime", "effectivePeriod", "effectiveTiming", "effectiveInstant", "issued",
        "performer", "valueQuantity", "valueCodeableConcept", "valueString", "valueBoolean",
        "valueInteger", "valueRange", "valueRatio", "valueSampledData", "valueTime",
        "valueDateTime", "valuePeriod", "hasMember", "derivedFrom", "component",
    }),
    "Provenance": frozenset({"target", "recorded"}),
    "Device": frozenset({"udiCarrier", "status", "safety"}),
    "Patient": frozenset({
        "identifier", "active", "name", "telecom", "gender", "birthDate", "deceasedBoolean",
        "deceasedDateTime", "address", "managingOrganization", "link",
    }),
}
"""Top-level elements marked summary in R4 for the resources the search returns (value[x]
and effective[x] by their JSON names; tests/unit/service/test_fhir_conformance.py checks the
lists against fhir.resources' R4B models). Nested elements are returned whole: the ones this
facade writes (Observation.component's code and valueQuantity, references) are summary
elements or inside one."""

MANDATORY_ELEMENTS: dict[str, frozenset[str]] = {
    "Observation": frozenset({"status", "code"}),
    "Provenance": frozenset({"target", "recorded", "agent"}),
    "Device": frozenset(),
    "Patient": frozenset(),
}
"""Top-level elements of minimum cardinality 1 in R4 (``_summary=text`` keeps them)."""


ELEMENTS: dict[str, frozenset[str]] = {
    "Observation": frozenset({
        "basedOn", "bodySite", "category", "code", "component", "contained",
        "dataAbsentReason", "derivedFrom", "device", "effectiveDateTime",
        "effectiveInstant", "effectivePeriod", "effectiveTiming", "encounter", "extension",
        "focus", "hasMember", "id", "identifier", "implicitRules", "interpretation",
        "issued", "language", "meta", "method", "modifierExtension", "note", "partOf",
        "performer", "referenceRange", "specimen", "status", "subject", "text",
        "valueBoolean", "valueCodeableConcept", "valueDateTime", "valueInteger",
        "valuePeriod", "valueQuantity", "valueRange", "valueRatio", "valueSampledData",
        "valueString", "valueTime",
    }),
    "Provenance": frozenset({
        "activity", "agent", "contained", "entity", "extension", "id", "implicitRules",
        "language", "location", "meta", "modifierExtension", "occurredDateTime",
        "occurredPeriod", "policy", "reason", "recorded", "signature", "target", "text",
    }),
    "Device": frozenset({
        "contact", "contained", "definition", "deviceName", "distinctIdentifier",
        "expirationDate", "extension", "id", "identifier", "implicitRules", "language",
        "location", "lotNumber", "manufactureDate", "manufacturer", "meta", "modelNumber",
        "modifierExtension", "note", "owner", "parent", "partNumber", "patient", "property",
        "safety", "serialNumber", "specialization", "status", "statusReason", "text",
        "type", "udiCarrier", "url", "version",
    }),
    "Patient": frozenset({
        "active", "address", "birthDate", "communication", "contact", "contained",
        "deceasedBoolean", "deceasedDateTime", "extension", "gender", "generalPractitioner",
        "id", "identifier", "implicitRules", "language", "link", "managingOrganization",
        "maritalStatus", "meta", "modifierExtension", "multipleBirthBoolean",
        "multipleBirthInteger", "name", "photo", "telecom", "text",
    }),
}
"""Every top-level element of the resources this facade returns, in R4, by its JSON name
(tests/unit/service/test_fhir_conformance.py checks the lists against fhir.resources' R4B
models): what ``_elements`` may name, with the choice elements' base names
(:data:`CHOICE_ELEMENTS`)."""

CHOICE_ELEMENTS: dict[str, frozenset[str]] = {
    "Observation": frozenset({"effective", "value"}),
    "Provenance": frozenset({"occurred"}),
    "Device": frozenset(),
    "Patient": frozenset({"deceased", "multipleBirth"}),
}
"""The choice elements (``value[x]``, ...) by the base name R4 gives them: ``_elements=value``
asks for whichever ``value[x]`` the resource has (``valueQuantity`` names that one alone)."""

ELEMENT_EXAMPLES = {
    "Observation": "status, code, valueQuantity, effectiveDateTime",
    "Provenance": "target, recorded, agent",
    "Device": "serialNumber, status, patient",
    "Patient": "identifier, name, gender",
}
"""Element names an ``_elements`` refusal suggests, per resource type."""

ALWAYS_RETURNED = frozenset({"resourceType", "id", "meta"})
"""What a subset of a resource keeps whatever is asked (with its mandatory elements)."""


def elements_subset(resource: dict[str, Any], elements: frozenset[str]) -> dict[str, Any]:
    """``resource`` as ``_elements`` returns it (search.html#elements): the named top-level
    elements (a choice element's base name keeps its one value[x]), and always the id, meta
    and the mandatory elements (the spec: servers SHOULD return them whether asked or not);
    tagged ``SUBSETTED`` when an element was left out."""
    kind = resource["resourceType"]

    def asked(key: str) -> bool:
        return key in elements or (key in ELEMENTS[kind] and any(
            key.startswith(base) and key[len(base):len(base) + 1].isupper()
            for base in CHOICE_ELEMENTS[kind] & elements))

    keep = {k for k in resource if asked(k)} | ALWAYS_RETURNED | MANDATORY_ELEMENTS[kind]
    return _subset(resource, keep)


def _subset(resource: dict[str, Any], keep: frozenset[str] | set[str]) -> dict[str, Any]:
    """The elements of ``resource`` in ``keep``, tagged ``SUBSETTED`` if any was dropped."""
    subset = {k: v for k, v in resource.items() if k in keep}
    if len(subset) < len(resource):
        meta = dict(subset.get("meta") or {})
        meta["tag"] = [*meta.get("tag", []), SUBSETTED]
        subset["meta"] = meta
    return subset


def summarised(resource: dict[str, Any], mode: str) -> dict[str, Any]:
    """``resource`` as ``_summary=mode`` returns it (search.html#summary): ``true`` its
    summary elements, ``text`` its id, meta, text and top-level mandatory elements, ``data``
    all but the text; ``false`` (and ``count``, which returns no resources) all of it. A
    resource that lost an element is tagged ``SUBSETTED`` in its meta.

    ``true`` keeps the top-level mandatory elements too (Provenance.agent is mandatory but not
    a summary element): the spec says the subset SHOULD be the summary elements alone, and a
    resource without a mandatory element fails a client's validation (fhir.resources', say)."""
    kind = resource["resourceType"]
    if mode == "true":
        keep = RESOURCE_SUMMARY_ELEMENTS | SUMMARY_ELEMENTS[kind] | MANDATORY_ELEMENTS[kind]
    elif mode == "text":
        keep = RESOURCE_SUMMARY_ELEMENTS | {"text"} | MANDATORY_ELEMENTS[kind]
    elif mode == "data":
        keep = frozenset(resource) - {"text"}
    else:
        return resource
    return _subset(resource, keep)


def searchset(
    base: str,
    *,
    total: int,
    links: list[dict[str, str]],
    matches: list[dict[str, Any]],
    includes: list[dict[str, Any]] | None = None,
    summary_mode: str | None = None,
    elements: Sequence[str] | None = None,
    count_only: bool = False,
) -> dict[str, Any]:
    """A searchset Bundle of a search's page: its ``matches`` and ``includes`` as ``_summary``
    asks (:func:`summarised`), or its matches as ``_elements`` asks (:func:`elements_subset`;
    the includes whole: R4's ``_elements`` names the searched type's elements);
    ``count_only`` (``_summary=count``, ``_count=0``) the total alone, the Bundle tagged
    SUBSETTED (search.html)."""
    bundle: dict[str, Any] = {"resourceType": "Bundle", "type": "searchset", "total": total,
                              "link": links}
    if count_only:
        bundle["meta"] = {"tag": [SUBSETTED]}
        return bundle
    mode = summary_mode or "false"

    def match(resource: dict[str, Any]) -> dict[str, Any]:
        if elements is not None:
            return elements_subset(resource, frozenset(elements))
        return summarised(resource, mode)

    bundle["entry"] = [search_entry(base, match(r), "match") for r in matches] + [
        search_entry(base, summarised(r, mode), "include") for r in includes or []
    ]
    return bundle


def read_view(request: Request, kind: str) -> Callable[[dict[str, Any]], dict[str, Any]]:
    """How a read returns its ``kind`` resource: as its ``_summary`` (``count`` is a
    search's: 400; absent: all of it) or its ``_elements`` asks. Checked before the read
    looks anything up, so a bad parameter is 400 whether or not the resource exists."""
    mode = _summary_mode(_single(request, "_summary"))
    elements = _elements(request, kind, mode)
    if elements is not None:
        chosen = frozenset(elements)
        return lambda resource: elements_subset(resource, chosen)
    if mode == "count":
        raise FhirError(400, "_summary=count applies to searches, not to a read",
                        param="_summary")
    return lambda resource: summarised(resource, mode or "false")


_ELEMENT_NAME = re.compile(r"[a-z][A-Za-z0-9]*")


def _elements(request: Request, kind: str, summary_mode: str | None) -> tuple[str, ...] | None:
    """``_elements`` (search.html#elements): the top-level element names of ``kind`` asked
    for, in the order given without repeats, or None when absent. 400 naming the parameter for
    an empty or unknown name (not an element of ``kind`` in R4: :data:`ELEMENTS`,
    :data:`CHOICE_ELEMENTS`) and with ``_summary`` (the two ask for different subsets)."""
    raw = _single(request, "_elements")
    if raw is None:
        return None
    if summary_mode is not None:
        raise FhirError(400, "_summary and _elements cannot be combined; give one of them",
                        param="_elements")
    names = tuple(dict.fromkeys(name.strip() for name in raw.split(",")))
    for name in names:
        if not name:
            raise FhirError(400, f"_elements: an empty element name in {_shown(raw)}; give "
                            "comma-separated element names", param="_elements")
        if not (_ELEMENT_NAME.fullmatch(name)
                and (name in ELEMENTS[kind] or name in CHOICE_ELEMENTS[kind])):
            raise FhirError(
                400, f"_elements: {_shown(name)} is not an element of {kind} (R4; top-level "
                f"element names, e.g. {ELEMENT_EXAMPLES[kind]})", param="_elements",
            )  # fmt: skip
    return names


def _summary_mode(raw: str | None) -> str | None:
    """``_summary``: ``count`` (the total only), ``true`` / ``text`` / ``data`` (the element
    subsets of :func:`summarised`) or ``false`` (everything, the default)."""
    if raw is None or raw in SUMMARY_MODES:
        return raw
    raise FhirError(
        400, f"_summary must be one of {', '.join(SUMMARY_MODES)}, got {_shown(raw)}",
        param="_summary",
    )  # fmt: skip


def _strict(request: Request) -> bool:
    """``Prefer: handling=strict`` (http.html / search.html "Handling Errors")."""
    handling = None
    for pref in request.headers.get("prefer", "").replace(";", ",").split(","):
        key, _, value = pref.strip().partition("=")
        if key.strip().lower() == "handling":
            handling = value.strip().strip('"').lower()
    return handling == "strict"


def _unknown_parameters(request: Request, known: frozenset[str] = SEARCH_PARAMETERS) -> None:
    """Modifiers are not supported (400: ignoring ``code:not`` would answer the opposite);
    unknown parameters (not in ``known``, the search's own) are ignored unless the client
    asked for strict handling."""
    unknown = []
    for name in dict.fromkeys(request.query_params.keys()):
        base, colon, modifier = name.partition(":")
        if colon and base in known:
            raise FhirError(
                400,
                f"the modifier {_shown(modifier)} of {_shown(base)} is not supported ({name})",
                param=name,
                issue_code="not-supported",
            )
        if name not in known:
            unknown.append(name)
    if unknown and _strict(request):
        raise FhirError(
            400,
            f"unknown search parameter {_shown(unknown[0])} (Prefer: handling=strict); supported: "
            + ", ".join(sorted(known - {"_offset"})),
            param=unknown[0],
            issue_code="not-supported",
        )


@router.get("/metadata", response_class=JSONResponse)
def capability_statement(request: Request) -> JSONResponse:
    """The CapabilityStatement (http.html "capabilities"): what this server answers. Read
    without a token, as FHIR clients fetch it before they authenticate."""
    check_format(request)
    return fhir_response(capability_resource(base_url(request)))


PATIENT_SEARCH_PARAMETERS = frozenset({"identifier", "_format", "_summary", "_elements"})
"""The Patient search's parameters (by MRN only: an EHR finds afogait's id for its patient)."""


def mrn_system(organisation_id: uuid.UUID | str) -> str:
    """The identifier system of an organisation's MRNs (:func:`patient_resource`)."""
    return f"urn:afogait:organisation:{organisation_id}:mrn"


def _identifier_values(raw: str, system: str) -> list[str]:
    """The MRNs one ``identifier`` value (comma-separated tokens, any of which may match)
    asks for: ``value`` (any system), ``system|value`` (the caller's MRN system, else
    nothing of ours), ``|value`` (no system: ours all have one, so nothing)."""
    values = []
    for token in _split_unescaped(raw, ","):
        pieces = _split_unescaped(token, "|")
        if len(pieces) > 2 or not pieces[-1].strip():
            raise FhirError(
                400, f"identifier: malformed token {_shown(token)}; expected [system|]value, "
                "comma-separated", param="identifier",
            )  # fmt: skip
        value = _unescape(pieces[-1].strip(), "identifier")
        if len(pieces) == 2 and _unescape(pieces[0].strip(), "identifier") != system:
            continue  # another system (or none): nothing of ours matches
        values.append(value)
    return values


@router.get("/Patient", response_class=JSONResponse)
def search_patients(
    request: Request,
    ctx: FhirRead,
    identifier: Annotated[
        str, Query(description="[system|]MRN (comma-separated: any); the MRN ignoring case")
    ],
    format_: Annotated[
        str | None,
        Query(alias="_format", description="json, application/json or application/fhir+json"),
    ] = None,
    summary_: Annotated[
        str | None,
        Query(alias="_summary", description="count: the total only; true, text, data: "
              "element subsets (as the Observation search); false: everything"),
    ] = None,
    elements_: Annotated[
        str | None,
        Query(alias="_elements", description="comma-separated top-level elements of the "
              "matched Patients to return (with id and meta; tagged SUBSETTED); not with "
              "_summary"),
    ] = None,
) -> JSONResponse:
    """A ``searchset`` Bundle of the caller's patients with the MRN (at most one per MRN: an
    organisation's MRNs are unique ignoring case), so an EHR finds afogait's id for its own
    patient. ``identifier`` is required: the server lists no patients without one."""
    applied_format = check_format(request)
    _unknown_parameters(request, PATIENT_SEARCH_PARAMETERS)
    summary_mode = _summary_mode(_single(request, "_summary"))
    elements = _elements(request, "Patient", summary_mode)
    raw = _single(request, "identifier") or identifier
    found: dict[uuid.UUID, Patient] = {}
    for mrn in _identifier_values(raw, mrn_system(ctx.principal.organisation_id)):
        patient = repo.patient_with_mrn(
            db=ctx.db, organisation_id=ctx.principal.organisation_id, mrn=mrn
        )
        if patient is not None:
            found.setdefault(patient.id, patient)
    for patient in found.values():
        ctx.audit("fhir:Patient", resource_id=patient.id, patient_id=patient.id)
    base = base_url(request)
    applied = [("identifier", raw)] + ([("_format", applied_format)] if applied_format else [])
    if summary_mode is not None:
        applied.append(("_summary", summary_mode))
    if elements is not None:
        applied.append(("_elements", ",".join(elements)))
    return fhir_response(searchset(
        base, total=len(found),
        links=[{"relation": "self",
                "url": f"{base}/Patient?{urlencode(applied, quote_via=quote)}"}],
        matches=[patient_resource(p) for p in found.values()],
        summary_mode=summary_mode, elements=elements, count_only=summary_mode == "count",
    ))  # fmt: skip


@router.get("/Patient/{patient_id}", response_class=JSONResponse)
def read_patient(request: Request, patient_id: str, ctx: FhirRead) -> JSONResponse:
    check_format(request)
    view = read_view(request, "Patient")
    pid = _uuid_or_404(patient_id, "patient")
    return fhir_response(view(patient_resource(ctx.patient(pid, audit_as="fhir:Patient"))))


@router.get("/Device/{device_id}", response_class=JSONResponse)
def read_device(request: Request, device_id: str, ctx: FhirRead) -> JSONResponse:
    check_format(request)
    view = read_view(request, "Device")
    device = ctx.get(repo.get_device, "device", device_id=_uuid_or_404(device_id, "device"))
    afo = repo.get_afo(db=ctx.db, principal=ctx.principal, afo_id=device.afo_id)
    ctx.audit("fhir:Device", resource_id=device.id, patient_id=device.patient_id)
    return fhir_response(view(device_resource(device, afo.label if afo else None)))


@router.get("/Observation/{observation_id}", response_class=JSONResponse)
def read_observation(request: Request, observation_id: str, ctx: FhirRead) -> JSONResponse:
    """One metric of one analysed session (the ``fullUrl`` of a search's match), also of an
    analysis a later one of the same session has replaced in the search."""
    check_format(request)
    view = read_view(request, "Observation")
    summary_id, code = _observation_key(observation_id)
    session, summary = _analysed_session(ctx, summary_id, "Observation")
    found = observation_resources(session=session, summary=summary, codes={code},
                                  revisions=_revisions(ctx, session, summary))
    if not found:  # the summary has no value of this metric
        raise not_found("Observation")
    ctx.audit("fhir:Observation", resource_id=observation_id, patient_id=session.patient_id)
    return fhir_response(view(found[0]))


@router.get("/Provenance/{provenance_id}", response_class=JSONResponse)
def read_provenance(request: Request, provenance_id: str, ctx: FhirRead) -> JSONResponse:
    """The Provenance of one analysed session's Observations (a search's include)."""
    check_format(request)
    view = read_view(request, "Provenance")
    if not provenance_id.endswith(PROVENANCE_SUFFIX):
        raise not_found("Provenance")
    summary_id = _uuid_or_404(provenance_id.removesuffix(PROVENANCE_SUFFIX), "Provenance")
    session, summary = _analysed_session(ctx, summary_id, "Provenance")
    revisions = _revisions(ctx, session, summary)
    resource = provenance_resource(
        session=session,
        summary=summary,
        targets=observation_resources(session=session, summary=summary, codes=None,
                                      revisions=revisions),
        model_version=_model_version(ctx, summary),
        revisions=revisions,
    )
    ctx.audit("fhir:Provenance", resource_id=provenance_id, patient_id=session.patient_id)
    return fhir_response(view(resource))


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
        str | None,
        Query(alias="_count", description=f"page size, 1 to {MAX_COUNT}; 0: the total only"),
    ] = None,
    summary_: Annotated[
        str | None,
        Query(alias="_summary", description="count: the total only; true: the summary "
              "elements; text: id, meta, text and the mandatory elements; data: all but the "
              "text; false: everything"),
    ] = None,
    elements_: Annotated[
        str | None,
        Query(alias="_elements", description="comma-separated top-level elements of the "
              "matched Observations to return (with id, meta and the mandatory status and "
              "code; tagged SUBSETTED); not with _summary"),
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
    page_size = _integer(_single(request, "_count"), "_count", low=0, high=MAX_COUNT)
    summary_mode = _summary_mode(_single(request, "_summary"))
    elements = _elements(request, "Observation", summary_mode)
    count_only = page_size == 0 or summary_mode == "count"
    start = _integer(_single(request, "_offset"), "_offset", low=0, high=None) or 0
    if start > MAX_OFFSET:
        raise FhirError(400, f"_offset must be at most {MAX_OFFSET}", param="_offset")
    if page_size is None:
        start = 0  # no paging without _count: every match, as the self link says

    found = repo.get_patient(db=db, principal=reader, patient_id=pid)
    matched: list[tuple[GaitSession, SessionSummary, list[dict[str, Any]], Revisions]] = []
    if found is not None:
        rows = repo.patient_summaries(db=db, principal=reader, patient_id=pid)
        history = repo.summary_history(db=db, principal=reader,
                                       session_ids=[s.id for s, _ in rows])
        for session, summary in rows:
            effective = session.recorded_at or session.uploaded_at
            if not all(any(c.matches(effective) for c in any_of) for any_of in dates):
                continue
            revisions = Revisions.of(summary, history)
            observations = observation_resources(session=session, summary=summary, codes=codes,
                                                 revisions=revisions)
            if observations:
                matched.append((session, summary, observations, revisions))
    total = sum(len(obs) for _, _, obs, _ in matched)
    end = total if page_size is None else min(total, start + page_size)
    if count_only:  # search.html "_summary=count" (and _count=0): the total, no entries
        matched, start, end = [], 0, 0

    entries: list[dict[str, Any]] = []
    includes: list[dict[str, Any]] = []
    devices: dict[uuid.UUID, dict[str, Any]] = {}
    position = 0
    for session, summary, observations, revisions in matched:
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
                revisions=revisions,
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

    base = base_url(request)
    applied: list[tuple[str, str]] = [("patient", str(pid))]
    applied += [("code", v) for v in code_values]
    applied += [("date", v) for v in request.query_params.getlist("date")]
    if applied_format is not None:
        applied.append(("_format", applied_format))
    if summary_mode is not None:
        applied.append(("_summary", summary_mode))
    if elements is not None:
        applied.append(("_elements", ",".join(elements)))

    def url(at: int) -> str:
        params = list(applied)
        if page_size is not None:
            params.append(("_count", str(page_size)))
            if at:
                params.append(("_offset", str(at)))
        return f"{base}/Observation?{urlencode(params, quote_via=quote)}"

    links = [{"relation": "self", "url": url(start)}]
    if page_size is not None and not count_only:
        if start > 0:
            links.append({"relation": "previous", "url": url(max(0, start - page_size))})
        if end < total:
            links.append({"relation": "next", "url": url(end)})

    return fhir_response(searchset(base, total=total, links=links, matches=entries,
                                   includes=includes, summary_mode=summary_mode,
                                   elements=elements, count_only=count_only))
