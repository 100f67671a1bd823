"""Shaping stored results into the documents the API returns."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from app.db.models import Analysis, GaitSession, SessionSummary

TREND_METRICS = (
    "walking_speed_m_s",
    "step_length_left_m",
    "step_length_right_m",
    "swing_time_left_s",
    "swing_time_right_s",
    "si_step_length_pct",
    "si_swing_time_pct",
)


def utc_text(moment: datetime) -> str:
    """A UTC instant as the API's response models write one (``2026-03-01T09:00:00Z``), for the
    documents built here as plain dicts (a naive value is UTC, as the database stores it)."""
    aware = moment if moment.tzinfo is not None else moment.replace(tzinfo=UTC)
    return aware.astimezone(UTC).isoformat().replace("+00:00", "Z")


def trend_point(*, session: GaitSession, summary: SessionSummary) -> dict[str, Any]:
    gait = summary.summary.get("gait", {})
    date = session.recorded_at or session.uploaded_at
    point: dict[str, Any] = {
        "session_id": str(session.id),
        "analysis_id": str(summary.analysis_id),
        "date": utc_text(date),
        # null when the file carried no recording date (`date` is then the upload's)
        "recorded_at": utc_text(session.recorded_at) if session.recorded_at else None,
        "n_cycles": summary.summary.get("n_cycles"),
        "n_feasible": summary.summary.get("n_feasible"),
    }
    for metric in TREND_METRICS:
        stats = gait.get(metric) or {}
        point[metric] = stats.get("mean")
        point[f"{metric}_sd"] = stats.get("sd")
    point["si_of_means"] = summary.summary.get("si_of_means")
    return point


def latest_session(
    session: GaitSession, analysis: Analysis | None, summary: SessionSummary | None
) -> dict[str, Any]:
    """The patient list's ``latest_session``: the newest session, its latest analysis's status
    and the headline session means of its newest succeeded analysis (``summary``; also while a
    re-analysis is queued or running, or after one failed)."""
    gait = (summary.summary.get("gait", {}) if summary is not None else {}) or {}

    def mean(key: str) -> float | None:
        return (gait.get(key) or {}).get("mean")

    return {
        "id": session.id,
        "uploaded_at": session.uploaded_at,
        "recorded_at": session.recorded_at,
        "analysis_id": analysis.id if analysis else None,
        "analysis_status": analysis.status if analysis else None,
        "progress": analysis.progress if analysis else None,
        "si_step_length_pct": mean("si_step_length_pct"),
        "si_swing_time_pct": mean("si_swing_time_pct"),
        "walking_speed_m_s": mean("walking_speed_m_s"),
    }


SIDES = ("left", "right")


def trajectory_sides(stored: dict[str, Any], analysis: Analysis) -> dict[str, str | None]:
    """``start_side`` (whose toe-off starts the cycle) and ``afo_side`` of a stored cycle
    trajectory. The start side is what the forward pass recorded when stored, else read from
    the first phase label (``swing_<side>``, app.model.cycle.phase_names), else the AFO side
    (a session cycle starts at the AFO side's toe-off: the back leg of the Chapter 3 initial
    state, app.model.inverse)."""
    afo_side = (analysis.parameters or {}).get("afo_side")
    start = stored.get("start_side")
    if start not in SIDES:
        phases = (stored.get("trajectory") or {}).get("phase") or []
        first = str(phases[0]) if phases else ""
        start = first.removeprefix("swing_") if first.startswith("swing_") else None
    if start not in SIDES:
        start = afo_side if afo_side in SIDES else None
    return {"start_side": start, "afo_side": afo_side}
