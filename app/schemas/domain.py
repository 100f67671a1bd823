"""Create / update / read models of the clinical domain."""

from __future__ import annotations

import uuid
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import Field, field_validator

from app.model.anthropometry import BODY_MASS_RANGE_KG, STATURE_RANGE_M
from app.schemas.common import Identifier, InputModel, Number, ReadModel

Sex = Literal["female", "male"]
AfoSide = Literal["left", "right"]
# the model's ranges (app.model.anthropometry): a body outside them is refused at the request,
# not first by the what-if, the analysis or the simulation that cannot run it
Stature = Annotated[
    Number,
    Field(ge=STATURE_RANGE_M[0], le=STATURE_RANGE_M[1], description="standing height, m"),
]
Mass = Annotated[
    Number,
    Field(ge=BODY_MASS_RANGE_KG[0], le=BODY_MASS_RANGE_KG[1], description="body mass, kg"),
]
Length = Annotated[Number, Field(gt=0.0, lt=1.5)]


class PatientCreate(InputModel):
    mrn: Annotated[Identifier, Field(min_length=1, max_length=64)]
    display_name: Annotated[str, Field(min_length=1, max_length=200)]
    stature_m: Stature
    mass_kg: Mass
    sex: Sex
    afo_side: AfoSide
    upper_leg_m: Length | None = None
    lower_leg_m: Length | None = None
    ankle_height_m: Length | None = None
    foot_length_m: Length | None = None


class PatientUpdate(InputModel):
    display_name: Annotated[str, Field(min_length=1, max_length=200)] | None = None
    stature_m: Stature | None = None
    mass_kg: Mass | None = None
    sex: Sex | None = None
    afo_side: AfoSide | None = None
    upper_leg_m: Length | None = None
    lower_leg_m: Length | None = None
    ankle_height_m: Length | None = None
    foot_length_m: Length | None = None
    mrn: Any = Field(default=None, exclude=True,
                     description="Cannot be changed (the MRN identifies the patient); a body "
                                 "that sends it is refused with 422 on `mrn`.")

    @field_validator("mrn", mode="before")
    @classmethod
    def _mrn_is_fixed(cls, value: Any) -> Any:
        # runs only when the body sends it: say why, not "Extra inputs are not permitted"
        raise ValueError("cannot be changed: the MRN identifies the patient (register a new "
                         "patient for another MRN)")

    @field_validator("display_name", "stature_m", "mass_kg", "sex", "afo_side", mode="after")
    @classmethod
    def _required_stay_set(cls, value: Any) -> Any:
        # runs only for fields the body sets; the error is then located at the field
        if value is None:
            raise ValueError("cannot be null (a required field of the patient)")
        return value


class PatientRead(ReadModel):
    id: uuid.UUID
    mrn: str
    display_name: str
    stature_m: float
    mass_kg: float
    sex: Sex
    afo_side: AfoSide
    upper_leg_m: float | None
    lower_leg_m: float | None
    ankle_height_m: float | None
    foot_length_m: float | None
    created_at: datetime
    updated_at: datetime


class LatestSession(ReadModel):
    """The patient's newest session, for the patient list: its analysis status and, once
    analysed, the headline figures (session means)."""

    id: uuid.UUID
    uploaded_at: datetime
    recorded_at: datetime | None
    analysis_id: uuid.UUID | None
    analysis_status: Literal["queued", "running", "succeeded", "failed"] | None
    progress: float | None
    si_step_length_pct: float | None = None
    si_swing_time_pct: float | None = None
    walking_speed_m_s: float | None = None


class PatientListItem(PatientRead):
    latest_session: LatestSession | None = None


K_AFO_MAX_NM_PER_DEG = 20.0
"""The largest AFO stiffness the model runs (app.model.cycle.K_AFO_RANGE_NM_PER_DEG, which a
unit test holds this to): an AFO or a simulation above it could only fail later, in the worker."""
AfoStiffness = Annotated[Number, Field(ge=0.0, le=K_AFO_MAX_NM_PER_DEG)]


class AfoCreate(InputModel):
    label: Annotated[str, Field(min_length=1, max_length=200)]
    stiffness_nm_per_deg: AfoStiffness
    source: Annotated[str, Field(max_length=200)] | None = None


class AfoRead(ReadModel):
    id: uuid.UUID
    patient_id: uuid.UUID
    label: str
    stiffness_nm_per_deg: float
    source: str | None
    created_at: datetime


class DeviceCreate(InputModel):
    serial: Annotated[Identifier, Field(min_length=1, max_length=100)]
    afo_id: uuid.UUID


class DeviceRead(ReadModel):
    id: uuid.UUID
    patient_id: uuid.UUID
    afo_id: uuid.UUID
    serial: str
    created_at: datetime
    revoked_at: datetime | None
    last_seen_at: datetime | None


class DeviceCreated(DeviceRead):
    token: str = Field(description="the device's bearer token; shown only once")


class UploadAccepted(ReadModel):
    session_id: uuid.UUID
    analysis_id: uuid.UUID
    status: str
    duplicate: bool = False


class JobRead(ReadModel):
    """What every background job shows while it is polled (the analysis row)."""

    id: uuid.UUID
    status: Literal["queued", "running", "succeeded", "failed"]
    progress: float
    stage: str | None
    error: str | None
    model_version: str
    parameters: dict[str, Any]
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    timings: dict[str, Any]


class AnalysisRead(JobRead):
    kind: Literal["session", "whatif", "simulate"]
    patient_id: uuid.UUID | None
    session_id: uuid.UUID | None
    n_tasks: int | None
    attempts: int


class SessionRead(ReadModel):
    id: uuid.UUID
    patient_id: uuid.UUID
    device_id: uuid.UUID
    afo_id: uuid.UUID
    sha256: str
    size_bytes: int
    content_type: str
    source_name: str
    meta: dict[str, Any]
    recorded_at: datetime | None
    uploaded_at: datetime


class AnalysisState(ReadModel):
    """Where an analysis stands, for a list of sessions."""

    id: uuid.UUID
    status: Literal["queued", "running", "succeeded", "failed"]
    progress: float
    error: str | None
    created_at: datetime


class SessionListItem(SessionRead):
    latest_analysis: AnalysisState | None = Field(
        default=None, description="the session's latest analysis (a re-analysis may be queued, "
        "running or failed while the results and trends are still those of an earlier one)")
    analysed_for_another_body: str | None = Field(
        default=None, description="as in GET /api/v1/sessions/{id}: what differs between the "
        "body and AFO side its results were computed for and the record now, or null")


class SessionDetail(SessionRead):
    latest_analysis: AnalysisRead | None
    summary: dict[str, Any] | None
    analysed_for_another_body: str | None = Field(
        default=None,
        description="what differs between the body and AFO side the latest succeeded analysis "
        "ran for and the patient's record now (e.g. 'stature_m 1.78 then, 1.6 now'), or null; "
        "POST /api/v1/sessions/{id}/analyses analyses the session again for the record",
    )
    reanalysis_reason: str | None = Field(
        default=None,
        description="what analysing the session again now would change (the reason POST "
        "/api/v1/sessions/{id}/analyses would give), or null when it would repeat the latest "
        "analysis (its results, or its failure on the file) or one is queued or running",
    )


class WhatifCreate(InputModel):
    stiffnesses_nm_per_deg: Annotated[list[Number], Field(min_length=1, max_length=100)] | None = (
        Field(default=None, description="AFO stiffnesses to predict; default 0 to 8.2 in 9 steps")
    )
    objective: Literal["si_step_length", "si_swing_time", "walking_speed", "blend"] = (
        "si_step_length"
    )
    weights: dict[str, Number] | None = Field(
        default=None, description="blend weights (si_step_length, si_swing_time, walking_speed)"
    )
    session_id: uuid.UUID | None = Field(
        default=None,
        description="session whose fitted lumped parameters drive the prediction (default: "
        "the latest session with feasible cycles; the model defaults when there is none)",
    )
    lumped_parameters_basis: Literal["session", "population_defaults"] = Field(
        default="session",
        description="session: the fitted lumped parameters of session_id (or of the latest "
        "session with feasible cycles); population_defaults: the model's default lumped "
        "parameters scaled to the patient's mass and leg length (dynamic similarity), asked "
        "for explicitly (e.g. for a session without feasible cycles, whose "
        "AFO stiffness still joins the default sweep)",
    )
    adaptation: Literal["none", "minimal"] | None = Field(
        default=None,
        description="none: the lumped parameters held fixed (seed Fig. 5-1); minimal: at each "
        "stiffness the periodic gait whose lumped parameters change least, with the change "
        "reported per point. Default: minimal when the parameters are a session's fitted ones "
        "(they have no periodic gait of their own, docs/model.md 5.7), none for the model "
        "defaults",
    )


class AnalysisCreated(ReadModel):
    analysis_id: uuid.UUID
    status: str


class ReanalysisCreated(AnalysisCreated):
    """A queued new analysis of a stored session, and why it was needed (what differs from
    its latest analysis: the body, the AFO side, the model; or that one failed)."""

    session_id: uuid.UUID
    reason: str


class WhatifCreated(AnalysisCreated):
    """A queued what-if, with where its lumped parameters come from, so a caller that did not
    name a session learns at once which session's fit (or the defaults) it runs on."""

    lumped_parameters_source: str


JointAngle = Annotated[Number, Field(ge=-180.0, le=180.0)]
JointRate = Annotated[Number, Field(ge=-5000.0, le=5000.0)]


class InitialStateIn(InputModel):
    """Six joint angles (deg) and rates (deg/s) in seed order (theta_11 .. theta_23)."""

    theta_deg: Annotated[list[JointAngle], Field(min_length=6, max_length=6)]
    thetadot_deg_s: Annotated[list[JointRate], Field(min_length=6, max_length=6)]


class SimulateRequest(InputModel):
    stature_m: Stature
    mass_kg: Mass
    sex: Sex
    k_afo_nm_per_deg: AfoStiffness = 0.0
    afo_side: Literal["left", "right", "none"] = "none"
    start_side: Literal["left", "right"] = "right"
    params: Annotated[
        dict[Annotated[str, Field(max_length=16)], Number],
        Field(max_length=10, description="lumped parameters (Table 3-1 names); a missing "
              "one keeps the model's calibrated default, scaled to the body's mass and leg "
              "length (dynamic similarity)"),
    ] | None = None
    output_dt_s: Annotated[Number, Field(ge=0.001, le=0.1)] = 0.005
    initial_state: InitialStateIn | None = Field(
        default=None,
        description="given: one forward pass from this state, answered at once (200, the "
        "simulate document); absent: the periodic-state search runs as a job (202)",
    )


class SimulationJobRead(JobRead):
    """A simulation job: poll ``GET /api/v1/simulations/{id}`` until ``status`` is
    ``succeeded`` (``result`` is then the ``afogait simulate --json`` document) or
    ``failed`` (``error`` says why)."""

    result: dict[str, Any] | None = Field(
        default=None, description="the simulate document, once succeeded"
    )


class OrganisationRead(ReadModel):
    id: uuid.UUID
    name: str


class MeRead(ReadModel):
    kind: Literal["user", "client"]
    id: uuid.UUID
    email: str | None = None
    name: str | None = None
    role: str | None = None
    scopes: list[str] = Field(default_factory=list)
    organisation: OrganisationRead


class TokenResponse(ReadModel):
    access_token: str
    token_type: Literal["bearer"] = "bearer"
    expires_in: int
    scope: str
