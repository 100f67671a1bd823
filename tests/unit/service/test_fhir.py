"""FHIR R4 mapping, validated with fhir.resources' R4B models."""

from __future__ import annotations

import uuid
from datetime import UTC, datetime, timedelta
from pathlib import Path

from fastapi.testclient import TestClient
from fhir.resources.R4B.bundle import Bundle
from fhir.resources.R4B.device import Device as FhirDevice
from fhir.resources.R4B.observation import Observation
from fhir.resources.R4B.patient import Patient as FhirPatient
from fhir.resources.R4B.provenance import Provenance
from sqlalchemy.orm import Session

from app.db.models import Device, GaitSession, Patient, SessionSummary
from app.fhir import (
    CODE_SYSTEM,
    LOINC,
    LOINC_CODES,
    METRICS,
    _codes,
    device_resource,
    metric_coding,
    observation_resources,
    patient_resource,
    provenance_resource,
)

NOW = datetime(2026, 3, 1, 10, 30, tzinfo=UTC)
ORG, PID, DID = uuid.uuid4(), uuid.uuid4(), uuid.uuid4()

# the shape of app.analysis.session.summarize_cycles' output (a test input for the mapping)
SUMMARY = {
    "n_cycles": 5,
    "n_feasible": 4,
    "gait": {
        "walking_speed_m_s": {"mean": 0.91, "sd": 0.05, "n": 4},
        "step_length_left_m": {"mean": 0.52, "sd": 0.02, "n": 4},
        "step_length_right_m": {"mean": 0.47, "sd": None, "n": 1},
        "swing_time_left_s": {"mean": 0.41, "sd": 0.01, "n": 4},
        "si_step_length_pct": {"mean": 10.1, "sd": 2.0, "n": 4},
        "energy_j": {"mean": 30.0, "sd": 1.0, "n": 4},
    },
    "basis": {"walking_speed_m_s": "constrained", "step_length_left_m": "constrained",
              "step_length_right_m": "model", "swing_time_left_s": "measured"},
}


def _rows() -> tuple[GaitSession, SessionSummary]:
    session = GaitSession(
        id=uuid.uuid4(),
        organisation_id=ORG,
        patient_id=PID,
        device_id=DID,
        afo_id=uuid.uuid4(),
        sha256="ab" * 32,
        size_bytes=10,
        content_type="text/csv",
        source_name="walk.csv",
        storage_key="k",
        meta={},
        recorded_at=None,
        uploaded_at=NOW,
    )
    summary = SessionSummary(
        id=uuid.uuid4(),
        organisation_id=ORG,
        analysis_id=uuid.uuid4(),
        session_id=session.id,
        summary=SUMMARY,
        created_at=NOW,
    )
    return session, summary


def test_patient_and_device_are_valid_r4b() -> None:
    patient = Patient(
        id=PID,
        organisation_id=ORG,
        mrn="MRN-1",
        display_name="Ada",
        stature_m=1.7,
        mass_kg=60.0,
        sex="female",
        afo_side="left",
        updated_at=NOW,
    )
    resource = FhirPatient.model_validate(patient_resource(patient))
    assert resource.gender == "female" and resource.identifier[0].value == "MRN-1"
    device = Device(
        id=DID,
        organisation_id=ORG,
        patient_id=PID,
        afo_id=uuid.uuid4(),
        serial="IMU-1",
        token_hash="x",
        revoked_at=None,
    )
    fhir_device = FhirDevice.model_validate(device_resource(device, "leaf spring"))
    assert fhir_device.serialNumber == "IMU-1" and fhir_device.status == "active"


def test_observations_carry_the_session_means_with_units_and_provenance() -> None:
    session, summary = _rows()
    observations = observation_resources(session=session, summary=summary, codes=None)
    by_code = {o["code"]["coding"][0]["code"]: o for o in observations}
    # one per mapped metric that has a mean; energy is not mapped
    assert set(by_code) == {
        "walking-speed",
        "step-length-left",
        "step-length-right",
        "swing-time-left",
        "si-step-length",
    }
    for obs in observations:
        model = Observation.model_validate(obs)
        assert model.status == "final"
        assert model.subject.reference == f"Patient/{PID}"
        assert model.device.reference == f"Device/{DID}"
        assert model.code.coding[0].system == CODE_SYSTEM
    speed = Observation.model_validate(by_code["walking-speed"])
    assert float(speed.valueQuantity.value) == 0.91
    assert speed.valueQuantity.code == "m/s"
    assert float(speed.component[0].valueQuantity.value) == 0.05
    assert "component" not in by_code["step-length-right"]  # no SD from one cycle
    assert by_code["si-step-length"]["valueQuantity"]["unit"] == "%"
    # how each value was obtained: measured, pinned by the IMU's constraints, or estimated
    assert by_code["swing-time-left"]["method"]["text"].startswith("measured by the AFO's IMU")
    assert by_code["walking-speed"]["method"]["text"].startswith("PPCLMP model output pinned")
    assert "not observed" in by_code["step-length-right"]["method"]["text"]
    assert "method" not in by_code["si-step-length"]  # no basis stored for it
    provenance = Provenance.model_validate(
        provenance_resource(
            session=session, summary=summary, targets=observations, model_version="ppclmp-test"
        )
    )
    assert len(provenance.target) == len(observations)
    only_speed = observation_resources(session=session, summary=summary, codes={"walking-speed"})
    assert [o["code"]["coding"][0]["code"] for o in only_speed] == ["walking-speed"]
    assert set(METRICS) >= set(by_code)
    # no recording date: effectiveDateTime is the upload's, and each observation says so
    assert speed.effectiveDateTime == NOW
    assert any("effectiveDateTime is the time the session was uploaded" in n["text"]
               for n in by_code["walking-speed"]["note"])
    session.recorded_at = NOW - timedelta(days=2)
    dated = observation_resources(session=session, summary=summary, codes={"walking-speed"})
    assert dated[0]["effectiveDateTime"] == session.recorded_at.isoformat()
    assert not any("uploaded" in n["text"] for n in dated[0]["note"])


def test_bundle_of_the_search_is_valid(client: TestClient, db: Session) -> None:
    from tests.service_helpers import make_clinic

    clinic = make_clinic(client, db, "Clinic F")
    r = client.get(
        "/fhir/r4/Observation", params={"patient": clinic.patient_id}, headers=clinic.ehr
    )
    assert r.status_code == 200 and r.headers["content-type"] == "application/fhir+json"
    bundle = Bundle.model_validate(r.json())
    assert bundle.type == "searchset" and bundle.total == 0
    r = client.get(
        "/fhir/r4/Observation",
        params={"patient": clinic.patient_id, "code": "bogus"},
        headers=clinic.ehr,
    )
    assert r.status_code == 400 and r.json()["resourceType"] == "OperationOutcome"
    assert r.json()["issue"][0]["expression"] == ["code"]
    r = client.get("/fhir/r4/Observation", params={"patient": "nope"}, headers=clinic.ehr)
    assert r.status_code == 400 and r.json()["issue"][0]["expression"] == ["patient"]
    assert r.headers["content-type"] == "application/fhir+json"


DOCS = Path(__file__).resolve().parents[3] / "docs" / "api.md"


def test_codes_are_loinc_only_where_mapped_and_documented() -> None:
    """Every metric is coded in the local CodeSystem, and with LOINC (first) only where
    LOINC_CODES maps it; every local code is in docs/api.md's table, every LOINC code used is
    cited there, and the LOINC terms checked and not used are named with the reason."""
    docs = DOCS.read_text()
    assert set(LOINC_CODES) <= set(METRICS)
    for code in METRICS:
        coding = metric_coding(code)
        assert coding[-1] == {"system": CODE_SYSTEM, "code": code, "display": METRICS[code][1]}
        if code in LOINC_CODES:
            assert coding[0] == {
                "system": LOINC,
                "code": LOINC_CODES[code][0],
                "display": LOINC_CODES[code][1],
            }
            assert LOINC_CODES[code][0] in docs
        else:
            assert len(coding) == 1
        assert f"`{code}`" in docs
    for rejected in ("41956-4", "83172-7", "112432-0"):
        assert rejected in docs and rejected not in {c for c, _ in LOINC_CODES.values()}


def test_a_loinc_mapped_metric_carries_both_codings_and_is_searchable(monkeypatch) -> None:
    import app.fhir

    # a made-up mapping (not a real LOINC code): the mechanism, not a claim about LOINC
    monkeypatch.setattr(app.fhir, "LOINC_CODES", {"walking-speed": ("00000-0", "Test term")})
    session, summary = _rows()
    speed = observation_resources(session=session, summary=summary, codes={"walking-speed"})[0]
    model = Observation.model_validate(speed)
    assert [(c.system, c.code) for c in model.code.coding] == [
        (LOINC, "00000-0"),
        (CODE_SYSTEM, "walking-speed"),
    ]
    assert _codes(f"{LOINC}|00000-0") == {"walking-speed"}
    assert _codes(f"{LOINC}|99999-9") == set()  # a LOINC code we do not use matches nothing
    assert _codes(f"{CODE_SYSTEM}|walking-speed,si-swing-time") == {
        "walking-speed",
        "si-swing-time",
    }
    assert _codes("00000-0") == {"walking-speed"}  # a code without its system: any system
    assert _codes(f"{LOINC}|") == {"walking-speed"}  # every code of the system we use


def test_values_carry_the_measurement_s_resolution_not_binary_noise() -> None:
    """A FHIR decimal's precision is significant: a mean of 0.45999999999999996 m is 0.46 (mm
    resolution), times to the ms, speed to the mm/s, SIs to 0.1 percentage points."""
    session, summary = _rows()
    summary.summary = {"gait": {
        "step_length_left_m": {"mean": 0.45999999999999996, "sd": 0.012345678, "n": 4},
        "swing_time_left_s": {"mean": 0.41234567, "sd": None, "n": 4},
        "walking_speed_m_s": {"mean": 0.9104999, "sd": 0.05, "n": 4},
        "si_step_length_pct": {"mean": 12.3456, "sd": 2.04, "n": 4},
    }}
    got = {o["code"]["coding"][0]["code"]:
           (o["valueQuantity"]["value"],
            o.get("component", [{}])[0].get("valueQuantity", {}).get("value"))
           for o in observation_resources(session=session, summary=summary, codes=None)}
    assert got == {"step-length-left": (0.46, 0.012), "swing-time-left": (0.412, None),
                   "walking-speed": (0.91, 0.05), "si-step-length": (12.3, 2.0)}


def test_a_reanalysed_session_amends_its_observations_and_links_both_ways(
    client: TestClient, db: Session
) -> None:
    """After a session is analysed again (a corrected body), the search returns the new
    analysis's Observations as ``amended`` (modified after being final), each noting the one it
    replaces, and their Provenance names the replaced ones as revised entities; the replaced
    Observation stays readable, ``final``, with a note naming its replacement."""
    import sqlalchemy as sa

    from app.db.models import Analysis
    from tests.service_helpers import make_clinic
    from tests.unit.service.test_whatif_parameters import _analysed_session

    clinic = make_clinic(client, db, "Clinic FR")
    session_id = _analysed_session(client, db, clinic)
    first = db.scalar(sa.select(SessionSummary).where(
        SessionSummary.session_id == uuid.UUID(session_id)))
    assert first is not None
    first.summary = SUMMARY
    r = client.patch(f"/api/v1/patients/{clinic.patient_id}", json={"mass_kg": 72.0},
                     headers=clinic.clinician)
    assert r.status_code == 200, r.text
    r = client.post(f"/api/v1/sessions/{session_id}/analyses", headers=clinic.clinician)
    assert r.status_code == 202, r.text
    second = db.get(Analysis, uuid.UUID(r.json()["analysis_id"]))
    assert second is not None
    second.status, second.progress, second.finished_at = "succeeded", 100.0, datetime.now(UTC)
    newer = {**SUMMARY, "gait": {**SUMMARY["gait"],
                                 "walking_speed_m_s": {"mean": 0.95, "sd": 0.04, "n": 4}}}
    db.add(SessionSummary(organisation_id=second.organisation_id, analysis_id=second.id,
                          session_id=second.session_id, summary=newer))
    db.commit()
    replacement = db.scalar(sa.select(SessionSummary).where(
        SessionSummary.analysis_id == second.id))
    assert replacement is not None

    r = client.get("/fhir/r4/Observation", params={"patient": clinic.patient_id,
                                                   "code": "walking-speed"}, headers=clinic.ehr)
    bundle = Bundle.model_validate(r.json())
    (match,) = [e.resource for e in bundle.entry if e.search.mode == "match"]
    assert match.id == f"{replacement.id}-walking-speed"
    assert match.status == "amended" and float(match.valueQuantity.value) == 0.95
    assert (f"replaces Observation/{first.id}-walking-speed of the session's earlier analysis "
            f"{first.analysis_id}") in [n.text for n in match.note][-1]
    (provenance,) = [e.resource for e in bundle.entry if e.resource.__resource_type__ ==
                     "Provenance"]
    # the search's Provenance revises what it targets: the one metric searched
    assert [e.what.reference for e in provenance.entity if e.role == "revision"] == [
        f"Observation/{first.id}-walking-speed"]
    revised = [f"Observation/{first.id}-{code}" for code in METRICS
               if (SUMMARY["gait"].get(METRICS[code][0]) or {}).get("mean") is not None]

    old = Observation.model_validate(client.get(
        f"/fhir/r4/Observation/{first.id}-walking-speed", headers=clinic.ehr).json())
    assert old.status == "final" and float(old.valueQuantity.value) == 0.91
    assert [(t.system, t.code) for t in old.meta.tag] == [("urn:afogait:fhir:tag", "superseded")]
    summary_view = client.get(f"/fhir/r4/Observation/{first.id}-walking-speed",
                              params={"_summary": "true"}, headers=clinic.ehr).json()
    assert "superseded" in [t["code"] for t in summary_view["meta"]["tag"]]  # kept in views
    assert old.note[-1].text.startswith(
        f"replaced by Observation/{replacement.id}-walking-speed: the session was analysed again")
    read = Provenance.model_validate(client.get(
        f"/fhir/r4/Provenance/{replacement.id}-provenance", headers=clinic.ehr).json())
    assert [e.what.reference for e in read.entity if e.role == "revision"] == revised
