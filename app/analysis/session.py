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

import functools
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from app.errors import InputError
from app.model.gait import symmetry_index_pct
from app.progress import ProgressCallback, no_progress
from app.provenance import combined as combined_provenance
from app.provenance import compute_environment

SESSION_UNREADABLE = "the session cannot be analysed"
NO_GAIT_CYCLE = "no complete gait cycle was found in the session"


def cycle_unreadable(index: int) -> str:
    return f"cycle {index} cannot be analysed"


def failed_on_its_file(error: str | None) -> bool:
    """Whether a session analysis failed (its ``error``, as the worker writes it with the
    texts above) on what the file holds: its samples, no gait cycle, a cycle the model refuses.
    Such a failure repeats for the same body and model (the analysis is deterministic); a time
    limit or a lost worker need not."""
    if not error:
        return False
    head = error.split(":", 1)[0]
    return (head == SESSION_UNREADABLE or error == NO_GAIT_CYCLE
            or (head.startswith("cycle ") and head.endswith(" cannot be analysed")))


SI_METRICS: dict[str, tuple[str, str]] = {
    "si_step_length_pct": ("step_length_left_m", "step_length_right_m"),
    "si_swing_time_pct": ("swing_time_left_s", "swing_time_right_s"),
}
"""Symmetry indices (Eq. 3-1) and the left/right metrics they are computed from."""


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


BASIS_NOTES = {
    "measured": "an IMU event interval; every feasible solution meets it within its tolerance",
    "constrained": "a model output the IMU constraints pin (the synthetic round trips recover "
                   "it; docs/inverse.md)",
    "model": "a model output the IMU does not pin: the other leg's toe-off is not observed by "
             "the AFO shank's IMU, so this is the model's estimate (docs/inverse.md)",
}
"""What each ``basis`` kind of the session summary means."""


def summary_basis(included: list[dict], afo_side: str) -> dict[str, str]:
    """What determines each summary metric on this session: ``measured`` (Eq. 3-16/3-17 and
    the IMU's event times: the AFO side's swing and stance, the cycle time, and the last double
    stance when the other leg's heel strike was used), ``constrained`` (model outputs the
    constraints pin: the AFO side's step, the speed, and the other side's step and the step SI
    when the AFO shank's pitch at the other leg's heel strike was used in most cycles) or
    ``model`` (the rest: the other leg's swing and stance, the first double stance, the swing
    SI, energy). :data:`BASIS_NOTES` explains each kind."""
    a = afo_side
    o = "right" if afo_side == "left" else "left"

    def share(constraint: str) -> float:
        used = [c for c in included if constraint in (c.get("constraint_residuals") or {})]
        return len(used) / len(included) if included else 0.0

    other_step = "constrained" if share("shank_pitch_contralateral_hs_deg") >= 0.5 else "model"
    basis = {
        f"swing_time_{a}_s": "measured",
        f"stance_time_{a}_s": "measured",
        "cycle_time_s": "measured",
        "double_stance_2_s": "measured" if share("double_stance_2_s") >= 0.5 else "model",
        f"step_length_{a}_m": "constrained",
        f"step_length_over_stature_{a}": "constrained",
        "walking_speed_m_s": "constrained",
        f"step_length_{o}_m": other_step,
        f"step_length_over_stature_{o}": other_step,
        "si_step_length_pct": other_step,
    }
    metrics = {k for c in included for k in (c.get("gait") or {})}
    return {m: basis.get(m, "model") for m in sorted(metrics)}


def summarize_cycles(cycles: list[dict], afo_side: str | None = None) -> dict:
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
    lengths vary). With ``afo_side``, ``basis`` says per metric whether the IMU measured it, its
    constraints pin it or it is the model's estimate (:func:`summary_basis`). Where the cycles
    carry ``provenance``, ``provenance`` lists the distinct model versions and environments
    that computed them (more than one only if a deployment mixed builds).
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
        si = (symmetry_index_pct(float(right), float(left))
              if left is not None and right is not None else math.nan)
        si_of_means[si_key] = si if math.isfinite(si) else None  # undefined: no sum > 0
    summary = {
        "n_cycles": len(cycles),
        "n_feasible": len(included),
        "n_excluded": len(excluded),
        "excluded_indices": [c.get("index") for c in excluded],
        "exclusion_rule": "cycles without a feasible solution (Eq. 3-16..3-21) are excluded",
        "gait": gait,
        "si_of_means": si_of_means,
    }
    if afo_side is not None:
        summary["basis"] = summary_basis(included, afo_side)
        summary["basis_notes"] = dict(BASIS_NOTES)
    stamped = [c["provenance"] for c in cycles if isinstance(c.get("provenance"), dict)]
    if stamped:  # which science build(s) and machine(s) computed the cycles
        summary["provenance"] = combined_provenance(stamped)
    return summary


# --------------------------------------------------------------------------------------------
# Subject and session preparation
# --------------------------------------------------------------------------------------------

MEASURED_LINK_KEYS: tuple[str, ...] = (
    "upper_leg_m",
    "lower_leg_m",
    "ankle_height_m",
    "heel_length_m",
    "forefoot_m",
    "midfoot_m",
    "foot_length_m",
    "upper_leg_kg",
    "lower_leg_kg",
    "foot_kg",
    "upper_body_kg",
)
"""Optional measured link lengths and masses a ``subject`` may carry (Table 3-4 form; any
subset: the lengths left out come from the Table 2-1 ratios, ``Anthropometry.from_measured``)."""

AFO_SIDES: tuple[str, ...] = ("left", "right")
EVENT_KEYS: tuple[str, ...] = ("t_toe_off_s", "t_heel_strike_s", "t_next_toe_off_s")
"""Session times of a cycle's IMU events, passed through to its analysis entry."""
CYCLE_DIAGNOSTICS: tuple[str, ...] = ("min_swing_toe_clearance_m", "heel_height_before_strike_m")
"""The forward pass's diagnostics a cycle's analysis entry keeps (``diagnostics``): how far the
swing toe clears the ground (negative: below it, the model's known limitation, docs/model.md 6)
and each foot's heel height just before its strike ([left, right], null for a strike the pass
did not reach). The rest of ``simulate``'s diagnostics (transition residuals, per-sample forces)
describe the integration, not the gait, and stay out of the stored result."""


def subject_anthropometry(subject: dict) -> Any:
    """The model's :class:`~app.model.anthropometry.Anthropometry` of a ``subject`` dict.

    ``subject`` = ``{stature_m, mass_kg, sex}`` plus optionally any of
    :data:`MEASURED_LINK_KEYS`; with measured values the Table 3-4 form
    (``Anthropometry.from_measured``, the values not measured completed from the Table 2-1
    ratios) is used, else the Table 2-1 ratios. A bad value is an :class:`InputError` naming
    the subject's field (``mass_kg``, not the model's ``body_mass_kg``).
    """
    from app.model.anthropometry import Anthropometry, anthropometry_from_stature

    for key in ("stature_m", "mass_kg", "sex"):
        if key not in subject:
            raise InputError("the subject needs stature_m, mass_kg and sex", field=key)
    unknown = sorted(set(subject) - {"stature_m", "mass_kg", "sex", *MEASURED_LINK_KEYS})
    if unknown:
        raise InputError(f"unknown subject fields {unknown}", field=unknown[0])
    try:
        stature, mass = float(subject["stature_m"]), float(subject["mass_kg"])
    except (TypeError, ValueError) as exc:
        raise InputError("stature_m and mass_kg must be numbers", field="stature_m") from exc
    measured: dict[str, float] = {}
    for key in MEASURED_LINK_KEYS:
        if subject.get(key) is None:
            continue
        try:
            measured[key] = float(subject[key])
        except (TypeError, ValueError):
            raise InputError(f"{subject[key]!r} is not a number", field=key) from None
    if not measured:
        return anthropometry_from_stature(stature, mass, str(subject["sex"]))
    try:
        return Anthropometry.from_measured(
            stature_m=stature, body_mass_kg=mass, sex=str(subject["sex"]), **measured
        )
    except InputError as exc:  # the subject's names, not the model's arguments
        raise InputError(
            problems=[
                replace(p, field="mass_kg") if p.field == "body_mass_kg" else p
                for p in exc.problems
            ]
        ) from None


def _check_afo_side(afo_side: str) -> str:
    if afo_side not in AFO_SIDES:
        raise InputError(f"must be one of {AFO_SIDES}", field="afo_side")
    return afo_side


@dataclass
class PreparedSession:
    """A parsed session cut into AFO-side cycles (``app.imu``), JSON-serialisable."""

    source_name: str
    afo_side: str
    cycles: list[dict]
    """``CycleConstraints.to_dict()`` of every accepted cycle."""
    rejected: list[dict] = field(default_factory=list)
    metadata: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "source_name": self.source_name,
            "afo_side": self.afo_side,
            "n_cycles": len(self.cycles),
            "cycles": self.cycles,
            "rejected": self.rejected,
            "metadata": self.metadata,
        }


def _plain(value: Any) -> Any:
    """JSON-friendly copy (dataclasses, numpy scalars and arrays)."""
    if hasattr(value, "to_dict"):
        return _plain(value.to_dict())
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist"):
        return value.tolist()
    return value


def pre_toe_off_reading(t_s: Any, pitch_deg: Any, pitch_rate_deg_s: Any,
                        t_next_toe_off_s: float, dt_s: float) -> dict[str, float] | None:
    """The shank's pitch and rate ``dt_s`` before a detected toe-off, from the session's pitch
    estimate (linear interpolation), rounded as the events' readings (0.001 deg, 0.01 deg/s):
    ``{dt_s, shank_pitch_deg, shank_pitch_rate_deg_s}``; None for a reading
    :class:`~app.model.inverse.CycleTargets` would refuse (not finite, beyond +/-120 deg or
    +/-2000 deg/s), so that such a cycle keeps the seed's t2 instead of failing."""
    at = t_next_toe_off_s - dt_s
    pitch = float(np.interp(at, t_s, pitch_deg))
    rate = float(np.interp(at, t_s, pitch_rate_deg_s))
    if not (abs(pitch) <= 120.0 and abs(rate) <= 2000.0):  # NaN fails both
        return None
    return {"dt_s": dt_s, "shank_pitch_deg": round(pitch, 3),
            "shank_pitch_rate_deg_s": round(rate, 2)}


def prepare_session(
    raw: bytes, *, source_name: str, content_type: str | None = None, afo_side: str,
    contralateral: bool = True, stored: bool = False,
) -> PreparedSession:
    """Parse and validate a raw IMU session and extract its per-cycle constraints
    (Fig. 3-2: events t0, t1, t2; Eq. 3-2, 3-3; shank pitch and rate at the events).

    With ``contralateral`` (the default; a departure from the seed, docs/inverse.md
    "Contralateral heel strike") every cycle also gets ``contralateral`` =
    ``{t_heel_strike_s, shank_pitch_deg, shank_pitch_mid_support_deg, quality}``: the other
    leg's heel strike inside the AFO stance as the AFO shank's gyroscope sees it, the AFO
    shank's pitch then and halfway there from the AFO heel strike (``app.imu.contralateral``;
    None when not found), which :class:`app.model.inverse.CycleTargets` turns into a seventh
    constraint on the last double stance, an eighth and a ninth on the pitch.

    ``stored``: ``raw`` is a file the service accepted earlier (the worker's analysis), read
    with :data:`app.imu.io.STORED_LIMITS` (a rule added since must not fail it).

    Raises :class:`~app.errors.InputError` (from ``app.imu``) on bad input.
    """
    from app.imu.contralateral import session_contralateral_events
    from app.imu.io import DEFAULT_LIMITS, STORED_LIMITS, load_session
    from app.imu.pipeline import extract_cycles
    from app.model.inverse import MID_SUPPORT_FRACTION, PRE_TOE_OFF_S

    _check_afo_side(afo_side)
    session = load_session(raw, source_name=source_name, content_type=content_type,
                           limits=STORED_LIMITS if stored else DEFAULT_LIMITS)
    extraction = extract_cycles(session, afo_side=afo_side)
    cycles = [_plain(c) for c in extraction.cycles]
    if contralateral:
        pitch = getattr(extraction, "pitch", None)
        events = session_contralateral_events(
            session, cycles, pitch_deg=None if pitch is None else pitch.pitch_deg,
            mid_support_fraction=MID_SUPPORT_FRACTION)
        for c, ev in zip(cycles, events, strict=True):
            c["contralateral"] = ev.to_dict()
    pitch_estimate = getattr(extraction, "pitch", None)
    if PRE_TOE_OFF_S is not None and pitch_estimate is not None:
        # the shank a little before each detected next toe-off (the t2 readings of
        # InverseOptions.toe_off_reading="before_toe_off"), rounded as the events' readings
        for c in cycles:
            reading = pre_toe_off_reading(session.t_s, pitch_estimate.pitch_deg,
                                          pitch_estimate.pitch_rate_deg_s,
                                          float(c["t_next_toe_off_s"]), PRE_TOE_OFF_S)
            if reading is not None:
                c["pre_toe_off"] = reading
    metadata: dict[str, Any] = {}
    for key in ("sample_rate_hz", "duration_s", "n_samples", "metadata"):
        value = getattr(session, key, None)
        if value is not None:
            metadata[key] = _plain(value)
    return PreparedSession(
        source_name=source_name,
        afo_side=afo_side,
        cycles=cycles,
        rejected=[_plain(r) for r in getattr(extraction, "rejected", [])],
        metadata=metadata,
    )


# --------------------------------------------------------------------------------------------
# Per-cycle analysis and the session pipeline
# --------------------------------------------------------------------------------------------


def solve_anchor(
    cycles: Sequence[dict],
    *,
    subject: dict,
    k_afo_nm_per_deg: float,
    afo_side: str,
    seed: int = 0,
    options: Any = None,
    model_options: Any = None,
    n_extra_anchors: int = 4,
) -> list[dict]:
    """Warm start shared by every cycle of a session: the solution of the session's median
    cycle (:func:`app.model.inverse.median_targets`) as a
    :class:`~app.model.inverse.WarmStart` dict (JSON; the worker stores it): its variables,
    the t0 pitch and rate it was solved at, its model features and their finite-difference
    derivatives (one batch of 17 runs, shared by every cycle).

    The anchor's own search (:func:`app.model.inverse.anchor_options`) starts from
    :func:`app.model.inverse.prior_vector` (the prior lumped parameters, scaled to the body with
    the box under ``model_options``' default ``constants_scaling="similarity"``), then a batch
    of initial conditions at those parameters and a Sobol batch over the box, and continues
    the best complete candidates to the median targets with their free directions pulled back
    to the prior; when that ends infeasible, the same search runs again from the model's own
    periodic gait for the body and AFO (:func:`app.model.inverse.periodic_prior_vector`) and
    the better of the two is kept; when that is still infeasible and
    ``InverseOptions.wide_anchor_retry`` is set, once more from both with four times the
    candidates (:func:`app.model.inverse.wide_anchor_options`); when all of that ends
    infeasible, through the problem's relaxations (:func:`_anchor_through_relaxations`: the
    first feasible one continued back to the full problem). Every cycle then
    starts from the same anchor, so a cycle's result does not depend on how many workers ran
    the session or in which order (the seed's "previous cycle" warm start would chain the
    cycles and serialise them). Returns ``[]``
    when there are no cycles or nothing completes a cycle. ``model_options``: the forward
    model's :class:`~app.model.parameters.ModelOptions` (default: the shipped model), the same
    for every function of the session's analysis.
    """
    from dataclasses import replace

    from app.model.inverse import (
        CycleTargets,
        InverseOptions,
        ModelEvaluator,
        anchor_options,
        median_targets,
        periodic_prior_vector,
        prior_vector,
        solve_cycle_with,
        warm_start_at,
        wide_anchor_options,
    )

    if not cycles:
        return []
    anthropometry = subject_anthropometry(subject)
    cycle_opts = options or InverseOptions()

    def targets_of(c: Any) -> Any:
        t = (CycleTargets.from_mapping(c, toe_off_reading=cycle_opts.toe_off_reading)
             if not isinstance(c, CycleTargets) else c)
        if cycle_opts.contralateral == "ignore":
            t = t.without_contralateral()
        if cycle_opts.mid_support == "ignore":
            t = t.without_mid_support()
        if cycle_opts.toe_off_reading == "at_toe_off":
            t = t.without_pre_toe_off()
        return t

    anchor_targets = median_targets([targets_of(c) for c in cycles])
    afo_side = _check_afo_side(afo_side)
    evaluator = ModelEvaluator(anthropometry, anchor_targets, k_afo_nm_per_deg=k_afo_nm_per_deg,
                               afo_side=afo_side, model_options=model_options)
    prior = prior_vector(anthropometry, model_options)
    opts = anchor_options(options)
    solution = solve_cycle_with(
        evaluator, anchor_targets, seed=seed, warm_start=[prior], options=opts
    )
    if not solution.feasible:
        # the default parameters' batch can miss the session's branch (measured: 1.90 m at
        # 3.4 N m/deg, swing 0.14 s long); the model's own periodic gait for this body and AFO
        # is a second, independent start (one periodic search, about 2.5 s), tried only then
        periodic = periodic_prior_vector(
            anthropometry, k_afo_nm_per_deg=k_afo_nm_per_deg, afo_side=afo_side,
            model_options=model_options,
        )
        if periodic is not None:
            retry = solve_cycle_with(
                evaluator, anchor_targets, seed=seed, warm_start=[periodic], options=opts
            )
            if _closer_to_feasible(retry, solution):
                solution = retry
        starts = [prior] + ([periodic] if periodic is not None else [])
        for attempt in range(1, cycle_opts.anchor_seed_retries + 1):
            # the candidate batches of the next seeds (measured: on one session the median
            # anchor ended 2 000 bands off with seeds 1 and 2 and 1.8 with seed 0, and the
            # session got 4 / 5 feasible cycles of 34 against 33)
            for start in starts:
                if solution.feasible:
                    break
                retry = solve_cycle_with(evaluator, anchor_targets, seed=seed + attempt,
                                         warm_start=[start], options=opts)
                if _closer_to_feasible(retry, solution):
                    solution = retry
        if not solution.feasible and cycle_opts.wide_anchor_retry:
            # both starts' batches too small for this session's branch: once more with four
            # times the candidates from both starts (wide_anchor_options; tried only then)
            wide = solve_cycle_with(evaluator, anchor_targets, seed=seed, warm_start=starts,
                                    options=wide_anchor_options(options))
            if _closer_to_feasible(wide, solution):
                solution = wide
        if not solution.feasible and cycle_opts.contralateral != "require":
            # a homotopy through the relaxations (as a cycle falls back on them: without the
            # ninth, then the seed's six): the first one feasible from either start is continued
            # to the full problem and kept when it ends nearer feasible. Measured: 1.78 m at
            # 6.9 N m/deg through the IMU pipeline, where the nine constraints stayed 12.7
            # bands off from every start, the eight were met from the prior in 0.8 s and their
            # solution continued to 0.15 bands off (the ninth 1.4 deg); the session's feasible
            # cycles went from 7 to 37 of 41, its unimpaired step, SI and speed into their
            # targets; its unimpaired swing, off before too, went from +0.022 to +0.060 s (with
            # the eight-constraint point itself as the anchor: 40 of 41, +0.052 s; the seed's
            # six: +0.022 s; docs/inverse.md, "The median anchor through its relaxations")
            solution = _anchor_through_relaxations(
                solution, evaluator, anchor_targets, starts, anthropometry=anthropometry,
                k_afo_nm_per_deg=k_afo_nm_per_deg, afo_side=afo_side, seed=seed,
                options=opts, cycle_options=cycle_opts, model_options=model_options)
    if not solution.complete:
        return []
    anchors = [warm_start_at(solution, evaluator, options=cycle_opts)]
    # a few more anchors, at the medians of the stance-time quantile groups (the stance time,
    # through the last double stance, is the constraint the model is most nonlinear in), each
    # continued from the median anchor; a cycle starts from the anchor nearest to it. Also
    # when the median cycle itself is not feasible (it is one cycle: on long-double-stance
    # sessions it can sit where the complete-cycle region ends while its groups' medians do
    # not); the median anchor, feasible or not, stays the first warm start.
    targets = sorted((targets_of(c) for c in cycles),
                     key=lambda t: (t.stance_time_s, t.index))
    n_groups = min(n_extra_anchors, len(targets) // 4)
    for k in range(n_groups):
        group = targets[k * len(targets) // n_groups:(k + 1) * len(targets) // n_groups]
        group_targets = median_targets(group)
        group_eval = ModelEvaluator(anthropometry, group_targets,
                                    k_afo_nm_per_deg=k_afo_nm_per_deg, afo_side=afo_side,
                                    model_options=model_options)
        group_opts = replace(cycle_opts, minimize_energy=False)
        extra = solve_cycle_with(
            group_eval, group_targets, seed=seed, warm_start=[anchors[0]], options=group_opts,
        )
        # as solve_cycle does for a cycle: its relaxations in turn (without the ninth, then the
        # seed's six); the anchor still ships all its features (a warm start need not be
        # feasible)
        relaxed = group_targets.relaxed() if cycle_opts.contralateral != "require" else ()
        for fewer in relaxed:
            if extra.feasible:
                break
            extra = solve_cycle_with(
                ModelEvaluator(anthropometry, fewer, k_afo_nm_per_deg=k_afo_nm_per_deg,
                               afo_side=afo_side, model_options=model_options),
                fewer, seed=seed, warm_start=[anchors[0]], options=group_opts,
            )
        if extra.feasible:
            anchors.append(warm_start_at(extra, group_eval, options=cycle_opts))
    return [a.to_dict() for a in anchors]


def _closer_to_feasible(a: Any, b: Any) -> bool:
    """Whether inverse solution ``a`` is nearer feasible than ``b``, by the solver's own
    measure (``InverseSolution.violation``: 0 feasible, inf for an incomplete cycle)."""
    return bool(a.violation < b.violation)


def _anchor_through_relaxations(
    solution: Any, evaluator: Any, targets: Any, starts: Sequence[Any], *, anthropometry: Any,
    k_afo_nm_per_deg: float, afo_side: str, seed: int, options: Any, cycle_options: Any,
    model_options: Any,
) -> Any:
    """The median anchor's last resort when the full problem ends infeasible from every start
    (:func:`solve_anchor`): each relaxation of ``targets`` in turn
    (:meth:`app.model.inverse.CycleTargets.relaxed`) from each start; the first feasible one
    is continued to the full problem from its own point (a warm start with its features and
    Jacobians under all the constraints), and the continuation replaces ``solution`` when it
    ends nearer feasible by the full problem's measure (it can only improve on its start,
    which the solver scores too). Returns ``solution`` unchanged when no relaxation is
    feasible."""
    from app.model.inverse import ModelEvaluator, solve_cycle_with, warm_start_at

    for fewer in targets.relaxed():
        fewer_eval = ModelEvaluator(anthropometry, fewer, k_afo_nm_per_deg=k_afo_nm_per_deg,
                                    afo_side=afo_side, model_options=model_options)
        for start in starts:
            relaxed = solve_cycle_with(fewer_eval, fewer, seed=seed, warm_start=[start],
                                       options=options)
            if not relaxed.feasible:
                continue
            continued = solve_cycle_with(
                evaluator, targets, seed=seed,
                warm_start=[warm_start_at(relaxed, evaluator, options=cycle_options)],
                options=options)
            return continued if _closer_to_feasible(continued, solution) else solution
    return solution


def analyze_cycle(
    cycle: dict,
    *,
    subject: dict,
    k_afo_nm_per_deg: float,
    afo_side: str,
    seed: int = 0,
    warm_start: Sequence[Any] | None = None,
    include_trajectory: bool = True,
    options: Any = None,
    model_options: Any = None,
) -> dict:
    """One entry of ``afogait analyze``'s ``cycles``: the Chapter 3 inverse problem of one
    cycle (Eq. 3-15..3-21, :func:`app.model.inverse.solve_cycle`) and the forward pass of its
    solution to the gait outputs.

    ``cycle`` is ``CycleConstraints.to_dict()``. The entry holds ``index``, ``feasible``,
    ``initial_conditions`` (the four Eq. 3-15 values and the full six-joint state),
    ``lumped_parameters`` (Table 3-1, seed numbering: side 1 = the AFO side),
    ``model_lumped_parameters`` (the same in ``app.model``'s left/right numbering), ``gait``
    (``simulate``'s metrics; ``None`` if even the best point's cycle is incomplete),
    ``constraint_residuals`` (model minus measurement) with their ``tolerances``, ``measured``,
    ``model_options`` (the forward model's switches the cycle was solved under, as
    ``simulate`` reports them), ``diagnostics`` (the forward pass's :data:`CYCLE_DIAGNOSTICS`;
    ``None`` when the solution has no forward pass) and ``solver`` diagnostics, ``provenance``
    (:func:`app.provenance.compute_environment`: the science build and the machine that solved
    it); plus ``trajectory`` (``simulate`` shape) when asked.
    """
    from app.model.inverse import (
        LUMPED_NAMES,
        CycleTargets,
        InverseOptions,
        simulate_solution,
        solve_cycle,
    )

    anthropometry = subject_anthropometry(subject)
    afo_side = _check_afo_side(afo_side)
    targets = CycleTargets.from_mapping(
        cycle, toe_off_reading=(options or InverseOptions()).toe_off_reading)
    solution = solve_cycle(
        targets,
        anthropometry,
        k_afo_nm_per_deg=k_afo_nm_per_deg,
        afo_side=afo_side,
        seed=seed,
        warm_start=warm_start,
        options=options,
        model_options=model_options,
    )
    simulated = simulate_solution(
        solution, anthropometry, k_afo_nm_per_deg=k_afo_nm_per_deg, afo_side=afo_side
    )
    doc = simulated.to_dict() if simulated is not None else {}
    complete = doc.get("status") == "complete"
    feasible = bool(solution.feasible and complete)
    state = doc.get("initial_state") or {}
    entry: dict[str, Any] = {
        "index": targets.index,
        "feasible": feasible,
        "status": "feasible" if feasible else "infeasible",
        "message": solution.message,
        "initial_conditions": {
            **{k: v for k, v in solution.variables_dict().items() if k not in LUMPED_NAMES},
            "theta_deg": state.get("theta_deg"),
            "thetadot_deg_s": state.get("thetadot_deg_s"),
        },
        "lumped_parameters": solution.lumped_dict(),
        "model_lumped_parameters": solution.extra.get("model_lumped_parameters", {}),
        "lumped_unit": doc.get("lumped_unit"),
        "model_options": doc.get("options"),
        "gait": doc.get("gait") if complete else None,
        "constraint_residuals": solution.residuals_dict(),
        "tolerances": solution.tolerances_dict(),
        "measured": targets.to_dict(),
        **{k: cycle[k] for k in EVENT_KEYS if k in cycle},
        **({"contralateral": cycle["contralateral"]} if "contralateral" in cycle else {}),
        "energy_j": solution.energy_j,
        "events_s": doc.get("events_s"),
        "diagnostics": _cycle_diagnostics(doc.get("diagnostics")),
        "solver": {
            "stage": solution.stage,
            "n_evaluations": solution.n_evaluations,
            "evaluations_by_stage": solution.extra.get("evaluations_by_stage", {}),
            "wall_time_s": solution.wall_time_s,
            "seed": seed,
            "contralateral": solution.extra.get("contralateral"),
            "contralateral_residual_s": solution.extra.get("contralateral_residual_s"),
            "contralateral_pitch_residual_deg": solution.extra.get(
                "contralateral_pitch_residual_deg"),
            "mid_support_pitch": solution.extra.get("mid_support_pitch"),
            "mid_support_pitch_residual_deg": solution.extra.get(
                "mid_support_pitch_residual_deg"),
            "toe_off_reading": solution.extra.get("toe_off_reading"),
        },
        "provenance": dict(compute_environment()),
    }
    if include_trajectory:
        entry["trajectory"] = doc.get("trajectory")
        entry["anthropometry"] = doc.get("anthropometry")
    return entry


def _cycle_diagnostics(diagnostics: dict[str, Any] | None) -> dict[str, Any] | None:
    """The :data:`CYCLE_DIAGNOSTICS` of a forward pass's ``diagnostics`` (None without one)."""
    if not isinstance(diagnostics, dict):
        return None
    return {key: diagnostics.get(key) for key in CYCLE_DIAGNOSTICS}


def process_pool(workers: int) -> Any:
    """The process pool of the cycles here and of the what-if's stiffnesses: forked where the
    platform can (the workers inherit the compiled kernels), else spawned, each worker running
    its batches on one thread (:func:`app.model.kernel.use_one_thread`: with a process per
    core, each process's own threads made a 9-point patient what-if slower on two processes,
    31.8 s, than on one, 22.1 s)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from app.model.kernel import use_one_thread

    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    return ProcessPoolExecutor(max_workers=workers, mp_context=context,
                               initializer=use_one_thread)


def map_in_process_pool(fn: Callable[[Any], Any], items: Sequence[Any], workers: int,
                        on_done: Callable[[int], None]) -> list[Any]:
    """``fn(item)`` for every item in a :func:`process_pool` of ``min(workers, len(items))``,
    the results in the items' order; ``on_done(k)`` after the k-th result arrives (in
    whatever order they finish). ``fn`` and the items must pickle."""
    from concurrent.futures import as_completed

    results: list[Any] = [None] * len(items)
    with process_pool(min(workers, len(items))) as pool:
        futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
        for done, future in enumerate(as_completed(futures), start=1):
            results[futures[future]] = future.result()
            on_done(done)
    return results


def analyze_cycles(
    cycles: Sequence[dict],
    *,
    subject: dict,
    k_afo_nm_per_deg: float,
    afo_side: str,
    workers: int = 1,
    seed: int = 0,
    progress: ProgressCallback | None = None,
    include_trajectories: bool = False,
    options: Any = None,
    model_options: Any = None,
) -> dict:
    """Analyse already-extracted cycles: anchor (:func:`solve_anchor`), every cycle
    (:func:`analyze_cycle`, in a process pool of ``workers``), summary
    (:func:`summarize_cycles`). Returns ``{cycles, summary, anchor}`` with cycles in index
    order (``anchor``: how many anchors the session got and the seconds their solve took).

    The result is the same for any ``workers`` (each cycle depends only on its constraints,
    the anchor and ``seed``).
    """
    report = progress or no_progress
    if workers < 1:
        raise InputError("must be at least 1", field="workers")
    subject_anthropometry(subject)  # fail fast on a bad subject
    report(0.0, "anchor")
    anchor_started = time.perf_counter()
    anchor = solve_anchor(
        cycles,
        subject=subject,
        k_afo_nm_per_deg=k_afo_nm_per_deg,
        afo_side=afo_side,
        seed=seed,
        options=options,
        model_options=model_options,
    )
    anchor_wall_time_s = time.perf_counter() - anchor_started
    kwargs = {
        "subject": subject,
        "k_afo_nm_per_deg": k_afo_nm_per_deg,
        "afo_side": afo_side,
        "seed": seed,
        "warm_start": anchor,
        "include_trajectory": include_trajectories,
        "options": options,
        "model_options": model_options,
    }
    n = len(cycles)
    results: list[dict | None] = [None] * n
    start = 0.1 if n else 1.0
    report(start, f"0/{n} cycles")
    if workers == 1 or n <= 1:
        for i, cycle in enumerate(cycles):
            results[i] = analyze_cycle(cycle, **kwargs)
            report(start + (1 - start) * (i + 1) / n, f"{i + 1}/{n} cycles")
    else:
        results = map_in_process_pool(
            functools.partial(analyze_cycle, **kwargs), cycles, workers,
            lambda done: report(start + (1 - start) * done / n, f"{done}/{n} cycles"))
    entries = [r for r in results if r is not None]
    return {
        "cycles": entries,
        "summary": summarize_cycles(entries, afo_side),
        "anchor": {"n_anchors": len(anchor), "wall_time_s": anchor_wall_time_s},
    }


def analyze_session(
    raw: bytes,
    *,
    source_name: str,
    content_type: str | None = None,
    subject: dict,
    k_afo_nm_per_deg: float,
    afo_side: str,
    workers: int = 1,
    seed: int = 0,
    progress: ProgressCallback | None = None,
    include_trajectories: bool = False,
    options: Any = None,
    model_options: Any = None,
    contralateral: bool = True,
) -> dict:
    """The whole inverse-mode analysis of one raw IMU session (what ``afogait analyze``
    prints and the worker stores): ``{cycles, summary, session}``.

    ``session`` carries the extraction's metadata and rejected stretches. Bad input raises
    :class:`~app.errors.InputError`; an infeasible cycle is reported in its entry, never raised.
    """
    report = progress or no_progress
    report(0.0, "parsing")
    prepared = prepare_session(
        raw, source_name=source_name, content_type=content_type, afo_side=afo_side,
        contralateral=contralateral,
    )
    report(0.05, f"{len(prepared.cycles)} cycles extracted")
    from app.progress import scaled

    analysed = analyze_cycles(
        prepared.cycles,
        subject=subject,
        k_afo_nm_per_deg=k_afo_nm_per_deg,
        afo_side=afo_side,
        workers=workers,
        seed=seed,
        progress=scaled(report, 0.05, 1.0),
        include_trajectories=include_trajectories,
        options=options,
        model_options=model_options,
    )
    session = prepared.to_dict()
    session.pop("cycles")
    analysed.pop("anchor", None)  # the printed document stays {cycles, summary, session}
    return {**analysed, "session": session}


def default_workers() -> int:
    """Worker processes used when none is asked for: the usable CPUs."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:  # not on Linux
        return max(os.cpu_count() or 1, 1)
