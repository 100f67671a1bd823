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

import uuid
from typing import Any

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


def _codes(raw: str | None) -> set[str] | None:
    if raw is None:
        return None
    codes = set()
    for token in raw.split(","):
        system, sep, code = token.strip().rpartition("|")
        if sep and system == LOINC:
            by_loinc = {loinc: metric for metric, (loinc, _) in LOINC_CODES.items()}
            if code in by_loinc:
                codes.add(by_loinc[code])
            continue  # a LOINC code we do not use: nothing of ours matches
        if sep and system not in ("", CODE_SYSTEM):
            continue  # another system: nothing of ours matches
        if code not in METRICS:
            raise FhirError(
                400, f"unknown code {token!r}; known: {', '.join(METRICS)}", param="code"
            )
        codes.add(code)
    return codes


@router.get("/Patient/{patient_id}", response_class=JSONResponse)
def read_patient(patient_id: uuid.UUID, ctx: FhirRead) -> JSONResponse:
    return fhir_response(patient_resource(ctx.patient(patient_id, audit_as="fhir:Patient")))


@router.get("/Device/{device_id}", response_class=JSONResponse)
def read_device(device_id: uuid.UUID, ctx: FhirRead) -> JSONResponse:
    device = ctx.get(repo.get_device, "device", device_id=device_id)
    afo = repo.get_afo(db=ctx.db, principal=ctx.principal, afo_id=device.afo_id)
    ctx.audit("fhir:Device", resource_id=device.id, patient_id=device.patient_id)
    return fhir_response(device_resource(device, afo.label if afo else None))


@router.get("/Observation", response_class=JSONResponse)
def search_observations(
    request: Request,
    ctx: FhirRead,
    patient: str = Query(description="Patient id (or Patient/{id})"),
    code: str | None = Query(default=None, description="comma-separated [system|]code"),
) -> JSONResponse:
    db, reader = ctx.db, ctx.principal
    pid = _patient_id(patient)
    codes = _codes(code)
    found = repo.get_patient(db=db, principal=reader, patient_id=pid)
    entries: list[dict[str, Any]] = []
    includes: list[dict[str, Any]] = []
    if found is not None:
        devices: dict[uuid.UUID, dict[str, Any]] = {}
        for session, summary in repo.patient_summaries(db=db, principal=reader, patient_id=pid):
            observations = observation_resources(session=session, summary=summary, codes=codes)
            if not observations:
                continue
            entries.extend(observations)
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
        ctx.audit("fhir:Observation", patient_id=pid)

    base = str(request.base_url).rstrip("/") + "/fhir/r4"

    def entry(resource: dict[str, Any], mode: str) -> dict[str, Any]:
        return {
            "fullUrl": f"{base}/{resource['resourceType']}/{resource['id']}",
            "resource": resource,
            "search": {"mode": mode},
        }

    bundle = {
        "resourceType": "Bundle",
        "type": "searchset",
        "total": len(entries),
        "entry": [entry(r, "match") for r in entries] + [entry(r, "include") for r in includes],
    }
    return fhir_response(bundle)
