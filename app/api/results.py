"""Shaping stored results into the documents the API returns."""

from __future__ import annotations

from typing import Any

from app.db.models import GaitSession, SessionSummary

TREND_METRICS = (
    "walking_speed_m_s",
    "step_length_left_m",
    "step_length_right_m",
    "swing_time_left_s",
    "swing_time_right_s",
    "si_step_length_pct",
    "si_swing_time_pct",
)


def trend_point(*, session: GaitSession, summary: SessionSummary) -> dict[str, Any]:
    gait = summary.summary.get("gait", {})
    date = session.recorded_at or session.uploaded_at
    point: dict[str, Any] = {
        "session_id": str(session.id),
        "analysis_id": str(summary.analysis_id),
        "date": date.isoformat(),
        "n_cycles": summary.summary.get("n_cycles"),
        "n_feasible": summary.summary.get("n_feasible"),
    }
    for metric in TREND_METRICS:
        stats = gait.get(metric) or {}
        point[metric] = stats.get("mean")
        point[f"{metric}_sd"] = stats.get("sd")
    point["si_of_means"] = summary.summary.get("si_of_means")
    return point
