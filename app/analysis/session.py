"""The IMU session pipeline of the inverse mode (seed Chapter 3, Figs. 3-2 and 3-3).

raw session -> :func:`prepare_session` (``app.imu``: parse, shank pitch, gait events, one
:class:`~app.imu.pipeline.CycleConstraints` per AFO-side cycle) -> :func:`analyze_cycle` per
cycle (``app.model.inverse``: initial conditions and lumped parameters of Eq. 3-15 that meet
Eq. 3-16..3-21, then the forward pass to the gait outputs) -> :func:`summarize_cycles`
(session mean and SD of every gait output over the feasible cycles).

:func:`analyze_session` is what ``afogait analyze`` prints and what the worker runs; the service
may instead fan :func:`analyze_cycle` out over Celery and call :func:`summarize_cycles` on the
results (the anchor solution of :func:`solve_anchor` is what makes the per-cycle results
independent of how the cycles are distributed).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

SI_METRICS: dict[str, tuple[str, str]] = {
    "si_step_length_pct": ("step_length_left_m", "step_length_right_m"),
    "si_swing_time_pct": ("swing_time_left_s", "swing_time_right_s"),
}
"""Symmetry indices (Eq. 3-1) and the left/right metrics they are computed from."""


def symmetry_index_pct(left: float, right: float) -> float:
    """Robinson symmetry index, seed Eq. 3-1: ``SI = 2 |X_R - X_L| / (X_R + X_L) * 100 %``.

    Returns 0 when both sides are 0 (perfectly symmetric, nothing to compare).
    """
    total = left + right
    if total == 0.0:
        return 0.0
    return 200.0 * abs(right - left) / abs(total)


def _mean_sd(values: Sequence[float]) -> dict[str, float | None]:
    n = len(values)
    if n == 0:
        return {"mean": None, "sd": None}
    mean = math.fsum(values) / n
    if n < 2:
        return {"mean": mean, "sd": None}
    var = math.fsum((v - mean) ** 2 for v in values) / (n - 1)
    return {"mean": mean, "sd": math.sqrt(var)}


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _enters_summary(cycle: dict) -> bool:
    return cycle.get("feasible") is True and isinstance(cycle.get("gait"), dict)


def summarize_cycles(cycles: list[dict]) -> dict:
    """Session summary of analysed cycles (the ``summary`` of ``afogait analyze``).

    Exclusion rule: a cycle enters the statistics only if ``feasible`` is true (its solution
    meets Eq. 3-16..3-21 within the tolerances) and it has a ``gait`` dict; every other cycle
    is counted in ``n_excluded`` and listed by index in ``excluded_indices``.

    For every numeric gait output present in the included cycles, ``gait[metric]`` holds the
    mean and the sample SD (``ddof = 1``; ``None`` with fewer than two cycles) over the
    included cycles; a metric missing or non-finite in some cycle is summarised over the
    cycles that have it, and ``gait[metric]["n"]`` says how many. The per-cycle symmetry
    indices are summarised like any other metric; ``si_of_means`` additionally applies
    Eq. 3-1 to the session means of the left and right step lengths and swing times (the
    seed's Fig. 3-6 is per-cycle SI; both are reported because they differ when the step
    lengths vary).
    """
    included = [c for c in cycles if _enters_summary(c)]
    excluded = [c for c in cycles if not _enters_summary(c)]
    metrics: list[str] = []
    for cycle in included:
        for key, value in cycle["gait"].items():
            if key not in metrics and _is_number(value):
                metrics.append(key)
    gait: dict[str, dict[str, float | int | None]] = {}
    for key in metrics:
        values = [float(c["gait"][key]) for c in included if _is_number(c["gait"].get(key))]
        gait[key] = {**_mean_sd(values), "n": len(values)}
    si_of_means: dict[str, float | None] = {}
    for si_key, (left_key, right_key) in SI_METRICS.items():
        left, right = gait.get(left_key, {}).get("mean"), gait.get(right_key, {}).get("mean")
        si_of_means[si_key] = (
            symmetry_index_pct(float(left), float(right))
            if left is not None and right is not None
            else None
        )
    return {
        "n_cycles": len(cycles),
        "n_feasible": len(included),
        "n_excluded": len(excluded),
        "excluded_indices": [c.get("index") for c in excluded],
        "exclusion_rule": "cycles without a feasible solution (Eq. 3-16..3-21) are excluded",
        "gait": gait,
        "si_of_means": si_of_means,
    }
