"""AFO-stiffness what-if (seed Section 5.1.1, Fig. 5-1): the periodic gait predicted for each
stiffness, the trade-off curves, and a recommendation under the clinician's objective.

Each stiffness gets its own periodic-state search (:func:`app.model.search.fast_search`),
deterministic, and independent of the other stiffnesses asked for; ``whatif_point`` computes
one stiffness (the worker fans a sweep out over them). Each point carries the spread of the
gait outputs over the periodic states around its gait (``search.periodic_spread``,
:func:`app.model.search.spread_probe`, the same exploration for every point), and the
recommendation says when that spread does not separate the chosen stiffness from another
(``decisive``).

``adaptation``: ``"none"`` (the seed's Fig. 5-1: the lumped parameters fixed, the state
searched) or ``"minimal"`` (:func:`app.model.search.adapted_search`: at each stiffness the
periodic gait whose lumped parameters differ least from the given ones, reported per point
with the change). With the parameters as given, the sweep is then cross-checked for other
periodic gaits at its stiffnesses (:func:`alternative_gaits`), which are disclosed beside the
points, not silently mixed into the curves. Parameters fitted by the inverse mode have no
periodic gait of their own at any stiffness on the synthetic sessions measured (docs/model.md
5.7), so a patient's what-if needs ``"minimal"``; the service uses it whenever the parameters
come from a session.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any, TypeGuard

import numpy as np

from app.errors import InputError
from app.model.anthropometry import Anthropometry
from app.model.cycle import K_AFO_RANGE_NM_PER_DEG, run_forward, validate_common
from app.model.parameters import LumpedParameters, ModelOptions, default_lumped_parameters
from app.model.search import (
    REDUCED_NAMES,
    SEARCH_SCALE,
    SPREAD_MIN_STATES,
    adapted_search,
    search_units,
    seeded_search,
    spread_probe,
)
from app.model.state import foot_pitch_coordinates
from app.progress import ProgressCallback, no_progress, scaled
from app.provenance import compute_environment

OBJECTIVES = ("si_step_length", "si_swing_time", "walking_speed", "blend")
ADAPTATIONS = ("none", "minimal")
DEFAULT_K_AFO_VALUES = tuple(round(0.0 + i * 8.2 / 8, 4) for i in range(9))
"""0 to 8.2 Nm/deg in 9 points: the clinical range the seed cites (Totah et al., 0.02-8.17)."""
MAX_VALUES = 100
DEFAULT_BLEND = {"si_step_length": 1.0, "si_swing_time": 1.0, "walking_speed": 1.0}
NORMAL_SCALE = {"si_step_length": 10.0, "si_swing_time": 9.0, "walking_speed": 1.3}
"""Blend normalisation: the seed's normal SI limits (10 %, 9 %) and a typical speed (m/s)."""


def _check_adaptation(adaptation: str) -> None:
    if adaptation not in ADAPTATIONS:
        raise InputError(f"unknown adaptation {adaptation!r}; allowed: {', '.join(ADAPTATIONS)}",
                         field="adaptation")


MAX_WEIGHT = 1000.0
"""The largest blend weight: only the weights' ratios matter, and 1e308 overflowed the blend
score to infinity, where every stiffness tied and the softest one won."""


def validate_request(
    k_afo_values: Sequence[float] | None, objective: str, afo_side: str,
    weights: dict[str, float] | None = None, adaptation: str = "none",
) -> tuple[list[float], dict[str, float]]:
    """Checked stiffness list (sorted, unique) and blend weights; InputError otherwise."""
    _check_adaptation(adaptation)
    if afo_side not in ("left", "right"):
        raise InputError(f"{afo_side!r} is not one of 'left', 'right' (the what-if needs an AFO "
                         "side)", field="afo_side")
    if objective not in OBJECTIVES:
        raise InputError(f"unknown objective {objective!r}; allowed: {', '.join(OBJECTIVES)}",
                         field="objective")
    values = list(DEFAULT_K_AFO_VALUES if k_afo_values is None else k_afo_values)
    if not values:
        raise InputError("needs at least one stiffness value", field="k_afo_values")
    if len(values) > MAX_VALUES:
        raise InputError(f"{len(values)} values; at most {MAX_VALUES} allowed",
                         field="k_afo_values")
    lo, hi = K_AFO_RANGE_NM_PER_DEG
    out = []
    for v in values:
        try:
            x = float(v)
        except (TypeError, ValueError):
            raise InputError(f"{v!r} is not a number", field="k_afo_values") from None
        if not math.isfinite(x):
            raise InputError(f"{v!r} is not a finite number", field="k_afo_values")
        if x < lo:
            raise InputError(f"negative stiffness {x:g} Nm/deg; allowed [{lo:g}, {hi:g}]",
                             field="k_afo_values")
        if x > hi:
            raise InputError(f"stiffness {x:g} Nm/deg is above {hi:g}; allowed [{lo:g}, {hi:g}]",
                             field="k_afo_values")
        out.append(x)
    w = dict(DEFAULT_BLEND)
    if weights:
        unknown = sorted(set(weights) - set(DEFAULT_BLEND))
        if unknown:
            raise InputError(f"unknown weight(s) {', '.join(unknown)}; allowed: "
                             + ", ".join(DEFAULT_BLEND), field="weights")
        for k, v in weights.items():
            if (not isinstance(v, (int, float)) or isinstance(v, bool)
                    or not (math.isfinite(v) and 0 <= v <= MAX_WEIGHT)):
                raise InputError(f"weight {k} must be a number in [0, {MAX_WEIGHT:g}]",
                                 field="weights")
            w[k] = float(v)
        if sum(w.values()) <= 0:
            raise InputError("at least one weight must be > 0", field="weights")
    return sorted(set(out)), w


def mean_lumped_parameters(cycles: Iterable[dict[str, Any]]) -> tuple[dict[str, float] | None, int]:
    """A session's lumped parameters for a what-if: the mean over its feasible cycles (entries
    of ``analyze_session``'s ``cycles``) of each cycle's ``model_lumped_parameters``, and how
    many cycles that is; None and 0 when no cycle is feasible."""
    fitted = [c["model_lumped_parameters"] for c in cycles
              if c.get("feasible") and c.get("model_lumped_parameters")]
    if not fitted:
        return None, 0
    keys = sorted(set.intersection(*(set(f) for f in fitted)))
    return {k: sum(float(f[k]) for f in fitted) / len(fitted) for k in keys}, len(fitted)


def session_targets(cycles: Iterable[dict[str, Any]]) -> dict[str, float] | None:
    """What the AFO shank's IMU measured of a session, as targets for a periodic gait
    (:data:`app.model.search.TARGET_SCALES`): the medians over the feasible cycles of each
    cycle's ``measured`` values (``analyze_session``'s entries), the two toe-offs (t0, t2)
    pooled; None when no cycle is feasible."""
    measured = [c["measured"] for c in cycles if c.get("feasible") and c.get("measured")]
    if not measured:
        return None

    def median(values: Iterable[Any]) -> float | None:
        xs = [float(v) for v in values if isinstance(v, (int, float)) and math.isfinite(v)]
        return float(np.median(xs)) if xs else None

    def at(key: str, *indices: int) -> list[Any]:
        return [m[key][i] for m in measured for i in indices
                if isinstance(m.get(key), list) and len(m[key]) > i]

    out = {
        "swing_time_s": median(m.get("swing_time_s") for m in measured),
        "stance_time_s": median(m.get("stance_time_s") for m in measured),
        "double_stance_2_s": median(m.get("double_stance_2_s") for m in measured),
        "shank_pitch_toe_off_deg": median(at("shank_pitch_deg", 0, 2)),
        "shank_pitch_rate_toe_off_deg_s": median(at("shank_pitch_rate_deg_s", 0, 2)),
        "shank_pitch_heel_strike_deg": median(at("shank_pitch_deg", 1)),
        "shank_pitch_rate_heel_strike_deg_s": median(at("shank_pitch_rate_deg_s", 1)),
        "shank_pitch_contralateral_hs_deg": median(
            m.get("shank_pitch_contralateral_hs_deg") for m in measured),
    }
    return {k: v for k, v in out.items() if v is not None}


def calibrate_to_session(
    anthropometry: Anthropometry,
    fitted: LumpedParameters,
    *,
    k_afo_nm_per_deg: float,
    afo_side: str,
    targets: dict[str, float],
    start_side: str = "right",
    options: ModelOptions | None = None,
    progress: ProgressCallback = no_progress,
) -> dict[str, Any]:
    """The patient's periodic gait at their own AFO stiffness: the lumped parameters nearest
    the session's fitted ones whose periodic gait shows what the IMU measured (``targets``,
    :func:`session_targets`). A patient's what-if starts from it (docs/model.md 5.7): on the
    synthetic sessions the periodic gait of the fitted parameters alone is 0.05-0.19 m (steps)
    and 0.11-0.23 m/s off the session's own means. The ``AdaptedSearchResult.to_dict``
    document with ``k_afo``. The stiffness is checked as everywhere (a finite value in
    :data:`K_AFO_RANGE_NM_PER_DEG`; field ``current_k_afo``)."""
    try:
        k_afo_nm_per_deg = validate_common(k_afo_nm_per_deg, afo_side, start_side)
    except InputError as exc:
        raise exc.renamed(lambda f: "current_k_afo" if f == "k_afo" else f) from None
    result = adapted_search(anthropometry, fitted, k_afo_nm_per_deg=k_afo_nm_per_deg,
                            afo_side=afo_side, start_side=start_side, options=options,
                            targets=targets, progress=progress)
    return {**result.to_dict(), "k_afo": k_afo_nm_per_deg}


def calibration_used(calibration: dict[str, Any] | None) -> TypeGuard[dict[str, Any]]:
    """Whether a what-if's points start from its calibration (:func:`calibrated_start`): only
    from a periodic one. A calibration that found no periodic gait walking like the session
    (docs/model.md 5.7: it fails where none exists) is reported, and the points start from the
    session's fitted parameters instead, adapted minimally as they would be without one."""
    return calibration is not None and calibration.get("periodic") is True


def calibration_words(calibration: dict[str, Any] | None) -> str:
    """What a recommendation's reason says of the what-if's calibration (nothing without one):
    what it changed, or that it failed and was not used."""
    if not calibration:
        return ""
    if calibration_used(calibration):
        return (f"; the patient's gait was first calibrated to the session at "
                f"{calibration['k_afo']:g} Nm/deg (lumped parameters changed by up to "
                f"{calibration['max_abs_change_pct']:.0f} % from the session's mean)")
    error = calibration.get("global_error")
    found = (f"the smallest global error found was {error:.2f}" if error is not None
             else "no cycle completed")
    return (f"; the calibration to the session at {calibration['k_afo']:g} Nm/deg found no "
            f"periodic gait ({found}), so it was not used: the points start from the session's "
            "fitted parameters")


def calibrated_start(calibration: dict[str, Any]) -> tuple[LumpedParameters, list[float]]:
    """The lumped parameters and the reduced state (seed order of
    :data:`app.model.search.REDUCED_NAMES`) a what-if's points start from, of a
    :func:`calibrate_to_session` document."""
    return (LumpedParameters.from_dict(calibration["lumped_parameters"]),
            [calibration["reduced_state"][n] for n in REDUCED_NAMES])


def whatif_point(
    anthropometry: Anthropometry,
    params: LumpedParameters,
    k_afo_nm_per_deg: float,
    *,
    afo_side: str,
    start_side: str = "right",
    options: ModelOptions | None = None,
    seed_state: Sequence[float] | None = None,
    search_evaluations: int | None = None,
    adaptation: str = "none",
    spread: bool = True,
    progress: ProgressCallback = no_progress,
) -> dict[str, Any]:
    """One stiffness: periodic search, then the forward pass (simulate-shaped dict + k_afo,
    ``periodic``, ``search``, ``adaptation``). ``seed_state`` (reduced state, 6) warm-starts
    the search (:func:`app.model.search.seeded_search`). ``search_evaluations``: the
    refinement budget; default :data:`app.model.search.FAST_EVALUATIONS` cold,
    :data:`app.model.search.WARM_EVALUATIONS` warm. ``adaptation="minimal"``: the lumped
    parameters may change (:func:`app.model.search.adapted_search`); the document's
    ``lumped_parameters`` are those used and ``adaptation`` says by how much each changed. A
    periodic point's ``search.periodic_spread`` is :func:`app.model.search.spread_probe`'s
    around its state at those parameters (None for a point without a periodic gait;
    :func:`point_spread`); ``spread=False`` leaves it to the caller (``run_whatif``'s pool runs
    it as a task of its own)."""
    options = options or ModelOptions()
    if adaptation == "minimal":
        adapted = adapted_search(anthropometry, params, k_afo_nm_per_deg=k_afo_nm_per_deg,
                                 afo_side=afo_side, start_side=start_side, options=options,
                                 seed_state=seed_state, progress=scaled(progress, 0.0, 0.9))
        used, found, about = adapted.params, adapted.search, adapted.to_dict()
    else:
        _check_adaptation(adaptation)
        found = seeded_search(anthropometry, params, seed_state=seed_state,
                              k_afo_nm_per_deg=k_afo_nm_per_deg, afo_side=afo_side,
                              start_side=start_side, options=options,
                              max_evaluations=search_evaluations,
                              progress=scaled(progress, 0.0, 0.9))
        used, about = params, {"mode": "none"}
    result = run_forward(anthropometry, used, found.initial_state,
                         k_afo_nm_per_deg=k_afo_nm_per_deg, afo_side=afo_side, options=options)
    doc = _point_document(result, k_afo_nm_per_deg, found, about)
    if spread:
        doc["search"]["periodic_spread"] = point_spread(
            anthropometry, doc, afo_side=afo_side, start_side=start_side, options=options)
    progress(1.0, "spread of the periodic gait")
    return doc


def point_spread(anthropometry: Anthropometry, doc: dict[str, Any], *, afo_side: str,
                 start_side: str = "right", options: ModelOptions | None = None
                 ) -> dict[str, Any] | None:
    """A what-if point's ``search.periodic_spread``, the same way for every point: the spread
    probe around its reported state at the lumped parameters it used (its document's
    ``lumped_parameters``: a minimally adapted point's adapted ones; :func:`spread_around`);
    None for a point without a periodic gait."""
    if not doc["periodic"]:
        return None
    return spread_around(anthropometry, doc["lumped_parameters"],
                         doc["search"]["reduced_state"], doc["k_afo"], afo_side=afo_side,
                         start_side=start_side, options=options)


def spread_around(anthropometry: Anthropometry,
                  params: LumpedParameters | dict[str, float],
                  reduced_state: dict[str, float], k_afo: float, *, afo_side: str,
                  start_side: str = "right", options: ModelOptions | None = None
                  ) -> dict[str, Any] | None:
    """:func:`app.model.search.spread_probe` around a reported gait, given as a document gives
    it (``search.reduced_state`` by name, the stiffness, the lumped parameters or their dict):
    the one probe of the what-if's points (:func:`point_spread`, the pool's tasks) and of the
    cross-check's other gaits (:func:`alternative_gaits`)."""
    if isinstance(params, dict):
        params = LumpedParameters.from_dict(params)
    return spread_probe(anthropometry, params,
                        [float(reduced_state[n]) for n in REDUCED_NAMES],
                        k_afo_nm_per_deg=float(k_afo), afo_side=afo_side,
                        start_side=start_side, options=options)


def _point_document(result: Any, k_afo_nm_per_deg: float, found: Any,
                    adaptation: dict[str, Any]) -> dict[str, Any]:
    doc = result.to_dict()
    doc["k_afo"] = k_afo_nm_per_deg
    doc["periodic"] = result.closes_periodically  # judged on this forward pass itself
    doc["search"] = found.to_dict()
    doc["adaptation"] = adaptation
    doc["provenance"] = dict(compute_environment())  # the build and machine of this point
    return doc


def _score(doc: dict[str, Any], objective: str, weights: dict[str, float]) -> float:
    g = doc["gait"]
    if objective == "walking_speed":
        return -g["walking_speed_m_s"]
    if objective == "si_step_length":
        return g["si_step_length_pct"]
    if objective == "si_swing_time":
        return g["si_swing_time_pct"]
    return (weights["si_step_length"] * g["si_step_length_pct"] / NORMAL_SCALE["si_step_length"]
            + weights["si_swing_time"] * g["si_swing_time_pct"] / NORMAL_SCALE["si_swing_time"]
            - weights["walking_speed"] * g["walking_speed_m_s"] / NORMAL_SCALE["walking_speed"])


def _left_out(results: list[dict[str, Any]], periodic: list[dict[str, Any]]) -> str:
    """The stiffnesses a recommendation did not consider, with why (no periodic gait: the
    smallest E found; no complete cycle)."""
    chosen = {id(r) for r in periodic}
    skipped = [
        f"{r['k_afo']:g} Nm/deg (smallest E found {r['global_error']:.2f})"
        if r["status"] == "complete" and r.get("global_error") is not None
        else f"{r['k_afo']:g} Nm/deg (no complete cycle)"
        for r in results if id(r) not in chosen
    ]
    return (f"; no periodic gait of its own, so not chosen from: {', '.join(skipped)}"
            if skipped else "")


POINTS_PROGRESS_SHARE = 0.85
"""Of a what-if's progress, the points' searches; the rest is the cross-check for other periodic
gaits (:func:`alternative_gaits`)."""

MIN_PERIODIC_CANDIDATES = 2
"""A recommendation chooses between at least this many periodic gaits; with one, the other
stiffnesses are only the model's best guesses and there is nothing to compare."""


def recommend(results: list[dict[str, Any]], objective: str,
              weights: dict[str, float] | None = None,
              calibration: dict[str, Any] | None = None,
              alternatives: Sequence[dict[str, Any]] = ()) -> dict[str, Any]:
    """The stiffness that optimises the objective among the periodic gaits (ties: the softer
    AFO). Never fabricated: with fewer than :data:`MIN_PERIODIC_CANDIDATES` periodic gaits
    (none, or a single one: nothing to choose between) k_afo is None and the reason says so.
    ``calibration`` (the what-if's, if any) is named in the reason, and so are
    ``alternatives`` (:func:`alternative_gaits`: other periodic gaits, which are disclosed,
    not chosen from, but weighed in ``decisive``: :func:`_separation`)."""
    doc = _recommendation(results, objective, weights, calibration, alternatives)
    doc["reason"] += _alternatives_note(alternatives, doc["k_afo"])
    return doc


def _recommendation(results: list[dict[str, Any]], objective: str,
                    weights: dict[str, float] | None,
                    calibration: dict[str, Any] | None,
                    alternatives: Sequence[dict[str, Any]] = ()) -> dict[str, Any]:
    weights = weights or dict(DEFAULT_BLEND)
    periodic = [r for r in results if r.get("periodic") and r["status"] == "complete"]
    calibrated = calibration_words(calibration)
    if not periodic:
        errors = [r["global_error"] for r in results if r["global_error"] is not None]
        smallest = f"{min(errors):.2f}" if errors else "none (no cycle completed)"
        return {"k_afo": None, "objective": objective, "decisive": None,
                "comparable_k_afo": [], "better_k_afo": [],
                "reason": f"no periodic gait (E <= 3) was found for any stiffness; the smallest "
                          f"global error found was {smallest}, so no stiffness is recommended"
                          + calibrated}
    if len(periodic) < MIN_PERIODIC_CANDIDATES:
        return {"k_afo": None, "objective": objective, "decisive": None,
                "comparable_k_afo": [], "better_k_afo": [],
                "reason": f"only {len(periodic)} of {len(results)} stiffnesses gave a periodic "
                          f"gait (E <= 3, at {periodic[0]['k_afo']:g} Nm/deg); a recommendation "
                          f"compares at least {MIN_PERIODIC_CANDIDATES} periodic gaits, so none "
                          f"is made (the other points are the model's best guess)" + calibrated}
    scored = sorted(periodic, key=lambda r: (_score(r, objective, weights), r["k_afo"]))
    best = scored[0]
    decisive, comparable, better, spread_note = _separation(best, scored, alternatives,
                                                            objective, weights)
    g = best["gait"]
    what = {
        "si_step_length": "the lowest step-length symmetry index "
                          f"({g['si_step_length_pct']:.1f} %)",
        "si_swing_time": "the lowest swing-time symmetry index "
                         f"({g['si_swing_time_pct']:.1f} %)",
        "walking_speed": f"the highest walking speed ({g['walking_speed_m_s']:.2f} m/s)",
        "blend": (f"the best weighted blend (SI step {g['si_step_length_pct']:.1f} %, SI swing "
                  f"{g['si_swing_time_pct']:.1f} %, speed {g['walking_speed_m_s']:.2f} m/s; "
                  f"weights {weights})"),
    }[objective]
    reason = (f"{best['k_afo']:g} Nm/deg gives {what} among {len(periodic)} periodic gaits of "
              f"{len(results)} stiffnesses (global error {best['global_error']:.2f})"
              + _left_out(results, periodic))
    adaptation = best.get("adaptation") or {}
    if adaptation.get("mode") == "minimal":
        given = "the calibrated ones" if calibration_used(calibration) else "the given ones"
        reason += (f"; its lumped parameters differ from {given} by at most "
                   f"{adaptation['max_abs_change_pct']:.0f} %")
    return {"k_afo": best["k_afo"], "objective": objective,
            "reason": reason + spread_note + calibrated, "decisive": decisive,
            "comparable_k_afo": comparable, "better_k_afo": better}


def by_objective(results: list[dict[str, Any]], weights: dict[str, float] | None = None,
                 alternatives: Sequence[dict[str, Any]] = ()) -> dict[str, dict[str, Any]]:
    """For each objective (:data:`OBJECTIVES`), the stiffness :func:`recommend` would choose
    and whether that choice is decisive, the other periodic gaits (``alternatives``) weighed
    as there: ``{objective: {k_afo, decisive, comparable_k_afo, better_k_afo}}``. So a
    clinician sees which objectives the model can decide between these stiffnesses (on the
    pilot's default sweep: walking speed, not either symmetry index; docs/model.md 5.10)
    before choosing one, rather than after."""
    out = {}
    for objective in OBJECTIVES:
        rec = _recommendation(results, objective, weights, None, alternatives)
        out[objective] = {"k_afo": rec["k_afo"], "decisive": rec["decisive"],
                          "comparable_k_afo": rec["comparable_k_afo"],
                          "better_k_afo": rec["better_k_afo"]}
    return out


OBJECTIVE_OUTPUTS = {"si_step_length": "si_step_length_pct",
                     "si_swing_time": "si_swing_time_pct",
                     "walking_speed": "walking_speed_m_s"}
"""The gait output each single objective ranks by (the blend combines the three)."""


def _score_interval(doc: dict[str, Any], objective: str,
                    weights: dict[str, float]) -> tuple[float, float] | None:
    """The range of a point's objective score (:func:`_score`; lower is better) over the
    periodic states around its gait (its spread), the point's own score included; None without a
    spread. The blend's range by interval arithmetic over its three terms (conservative)."""
    spread = (doc.get("search") or {}).get("periodic_spread")
    # used only when the probe found SPREAD_MIN_STATES periodic states; with fewer, whether a
    # recommendation is decisive is not known
    if not spread or spread.get("n_states", 0) < SPREAD_MIN_STATES:
        return None
    ranges = {name: spread.get(key) for name, key in OBJECTIVE_OUTPUTS.items()}
    if objective == "blend":
        if any(r is None for r in ranges.values()):
            return None
        sign = {"si_step_length": 1.0, "si_swing_time": 1.0, "walking_speed": -1.0}
        terms = [sorted(sign[n] * weights[n] * v / NORMAL_SCALE[n] for v in ranges[n])
                 for n in OBJECTIVE_OUTPUTS]
        lo, hi = sum(t[0] for t in terms), sum(t[1] for t in terms)
    else:
        r = ranges[objective]
        if r is None:
            return None
        lo, hi = (-r[1], -r[0]) if objective == "walking_speed" else (r[0], r[1])
    own = _score(doc, objective, weights)
    return min(lo, own), max(hi, own)


class _StiffnessRange:
    """What the periodic gaits found at one stiffness (the point's own and the cross-check's
    others) say about an objective's score (:func:`_score`, lower is better): each gait's
    range (:func:`_score_interval`; a gait without a measured spread, its own score), their
    hull (``lo``, ``hi``: the best and the worst the stiffness may give, whichever gait the
    patient walks), and whether every gait had a spread."""

    def __init__(self) -> None:
        self.intervals: list[tuple[float, float]] = []
        self.measured = True

    def add(self, doc: dict[str, Any], objective: str, weights: dict[str, float]) -> None:
        interval = _score_interval(doc, objective, weights)
        if interval is None:
            self.measured = False
            own = _score(doc, objective, weights)
            interval = (own, own)
        self.intervals.append(interval)

    @property
    def lo(self) -> float:
        return min(i[0] for i in self.intervals)

    @property
    def hi(self) -> float:
        return max(i[1] for i in self.intervals)

    def pieces(self) -> list[tuple[float, float]]:
        """The gaits' ranges, overlapping ones merged, best first."""
        merged: list[tuple[float, float]] = []
        for lo, hi in sorted(self.intervals):
            if merged and lo <= merged[-1][1]:
                merged[-1] = (merged[-1][0], max(hi, merged[-1][1]))
            else:
                merged.append((lo, hi))
        return merged


def _separation(best: dict[str, Any], periodic: list[dict[str, Any]],
                alternatives: Sequence[dict[str, Any]], objective: str,
                weights: dict[str, float]) -> tuple[bool | None, list[float], list[float], str]:
    """Whether the recommended point's objective is set apart from every other stiffness's
    periodic gaits by their spreads: (decisive, the stiffnesses whose range overlaps the chosen
    one's, the stiffnesses wholly better, the reason's words). Every periodic gait counts, the
    points' (``periodic``) and the cross-check's other ones (``alternatives``,
    :func:`alternative_gaits`), by stiffness (:class:`_StiffnessRange`): another gait at the
    chosen stiffness widens its range (the model cannot say which one the patient would walk),
    another gait at a stiffness whose own search found none is a rival like a point. A rival
    whose every gait beats the chosen stiffness's best can only be another gait (the choice is
    the best point): it is named as better, not as overlapping. Not decisive as soon as one
    rival is not beaten (a gait without a spread counts by its own score; a missing spread can
    only widen a range); None (and no words) when the recommended point's spread is missing,
    or every rival is beaten but a gait's spread is missing. Beaten: the rival's best is worse
    than the chosen stiffness's worst (a tie is not beaten)."""
    if _score_interval(best, objective, weights) is None:
        return None, [], [], ""
    ranges: dict[float, _StiffnessRange] = {}
    for doc in [*periodic, *alternatives]:
        ranges.setdefault(float(doc["k_afo"]), _StiffnessRange()).add(doc, objective, weights)
    mine = ranges.pop(float(best["k_afo"]))
    better = sorted(k for k, r in ranges.items() if r.hi < mine.lo)
    comparable = sorted(k for k, r in ranges.items() if r.lo <= mine.hi and k not in better)
    others_found = " (the other periodic gaits found included)" if alternatives else ""
    if not comparable and not better:
        if not mine.measured or not all(r.measured for r in ranges.values()):
            return None, [], [], ""  # apart by what is measured; a missing spread may not be
        return True, [], [], ("; decisive: on this objective the periodic states around its "
                              "gait (E <= 3) do not overlap any other stiffness's"
                              + others_found)

    def shown(k: float, r: _StiffnessRange) -> str:
        def piece(lo: float, hi: float) -> str:
            if objective == "blend":
                return f"blend score {lo:.2f} to {hi:.2f}"
            if objective == "walking_speed":
                return f"{-hi:.2f}-{-lo:.2f} m/s"
            return f"{lo:.1f}-{hi:.1f} %"
        pieces = r.pieces()[::-1] if objective == "walking_speed" else r.pieces()
        gaits = f" ({len(r.intervals)} gaits)" if len(r.intervals) > 1 else ""
        return f"{k:g} Nm/deg " + " and ".join(piece(*p) for p in pieces) + gaits

    words = "; not decisive"
    if better:
        words += (": another periodic gait the cross-check found is better on this objective "
                  "than the recommended stiffness's (not chosen from: which gait the patient "
                  "would walk, the model cannot say): "
                  + ", ".join([shown(k, ranges[k]) for k in better])
                  + " against " + shown(float(best["k_afo"]), mine))
    if comparable:
        words += ((";" if better else ":") + " within the periodicity tolerance (E <= 3) the "
                  "model's gaits at these stiffnesses overlap on this objective (the middle "
                  "90 % of the periodic states around each gait" + others_found + ": "
                  + ", ".join([shown(float(best["k_afo"]), mine)]
                              + [shown(k, ranges[k]) for k in comparable]) + ")")
    return False, comparable, better, words


def run_whatif(
    anthropometry: Anthropometry,
    params: LumpedParameters | None = None,
    *,
    afo_side: str = "left",
    k_afo_values: Sequence[float] | None = None,
    objective: str = "si_step_length",
    weights: dict[str, float] | None = None,
    start_side: str = "right",
    options: ModelOptions | None = None,
    include_trajectory: bool = True,
    adaptation: str = "none",
    calibration: dict[str, Any] | None = None,
    progress: ProgressCallback = no_progress,
    workers: int = 1,
) -> dict[str, Any]:
    """The ``afogait whatif --json`` document: {results: [...], recommendation: {...}}.

    Every stiffness is searched on its own, as the worker's points are (``workers``
    processes; the result is the same for any number): a point does not depend on which
    other stiffnesses were asked for. (Until 2026-12-25 each search started from the previous
    stiffness's gait, and the model can have more than one periodic gait at a stiffness: the
    CLI and the service could report different gaits, and recommend different stiffnesses,
    for the same request.) ``calibration`` (:func:`calibrate_to_session`'s document): the
    adaptation is minimal, and when the calibration is periodic (:func:`calibration_used`)
    every point starts from the patient's calibrated gait (its state the warm start, its
    lumped parameters the reference), else from ``params``; the document carries it and
    ``calibration_used``.
    ``params`` None: the body's defaults (:func:`default_lumped_parameters`). With the
    parameters as given (``adaptation="none"``, no calibration), the points are then
    cross-checked for other periodic gaits (:func:`alternative_gaits`: each periodic point
    searched again from its periodic neighbours' gaits), which the document lists as
    ``alternative_gaits`` and the recommendation's reason names."""
    params = params or default_lumped_parameters(anthropometry)
    values, w = validate_request(k_afo_values, objective, afo_side, weights, adaptation)
    if workers < 1:
        raise InputError("must be at least 1", field="workers")
    seed = None
    if calibration is not None:
        adaptation = "minimal"
        if calibration_used(calibration):
            params, seed = calibrated_start(calibration)
    point = functools.partial(whatif_point, anthropometry, params, afo_side=afo_side,
                              start_side=start_side, options=options, seed_state=seed,
                              adaptation=adaptation)
    n = len(values)
    results: list[dict[str, Any]] = []
    share = POINTS_PROGRESS_SHARE if adaptation == "none" else 1.0
    if workers == 1 or n == 1:
        for i, k in enumerate(values):
            results.append(point(k, progress=scaled(progress, share * i / n,
                                                    share * (i + 1) / n)))
    else:
        results = _points_in_pool(
            point, functools.partial(spread_around, anthropometry, afo_side=afo_side,
                                     start_side=start_side, options=options),
            values, workers, scaled(progress, 0.0, share))
    if not include_trajectory:
        for doc in results:
            doc.pop("trajectory", None)
    alternatives, cross_check = cross_check_sweep(
        anthropometry, params, results, adaptation=adaptation, afo_side=afo_side,
        start_side=start_side, options=options, progress=scaled(progress, share, 1.0))
    progress(1.0, "what-if done")
    doc = {"results": results,
           "recommendation": recommend(results, objective, w, calibration, alternatives),
           "by_objective": by_objective(results, w, alternatives),
           "trade_off": trade_off(results, alternatives),
           "alternative_gaits": alternatives, "cross_check": cross_check}
    if calibration is not None:
        doc["calibration"] = calibration
        doc["calibration_used"] = calibration_used(calibration)
    return doc


SEARCH_SHARE_OF_A_POINT = 0.8
"""Of a point's progress in :func:`_points_in_pool`, its search and forward pass; the rest is
its spread probe (about a fifth of its time)."""


def _points_in_pool(point: Callable[..., dict[str, Any]],
                    spread: Callable[..., dict[str, Any] | None],
                    values: Sequence[float], workers: int,
                    progress: ProgressCallback) -> list[dict[str, Any]]:
    """The sweep's points in one process pool (:func:`app.analysis.session.process_pool`), in
    the values' order: each point's search and forward pass a task, then its spread probe
    (``spread``: :func:`spread_around`, as :func:`point_spread` calls it, from the parameters,
    state and stiffness alone, not the whole document) a task of its own, queued as the point
    comes back; the same
    documents as :func:`whatif_point` in one process gives. Split so that while the last
    searches run, the other processes probe the points already found instead of standing idle
    (a 9-point sweep on two processes had one process idle for the last point's 1.4 s).
    ``progress`` moves with each search (:data:`SEARCH_SHARE_OF_A_POINT` of a point) and each
    probe."""
    from concurrent.futures import FIRST_COMPLETED, wait

    from app.analysis.session import process_pool

    results: list[dict[str, Any] | None] = [None] * len(values)
    with process_pool(min(workers, len(values))) as pool:
        searching = {pool.submit(point, k, spread=False): i for i, k in enumerate(values)}
        probing: dict[Any, int] = {}
        n, searched, done = len(values), 0, 0

        def report() -> None:
            share = SEARCH_SHARE_OF_A_POINT
            progress((share * searched + (1 - share) * done) / n,
                     f"{searched}/{n} stiffnesses searched, {done}/{n} complete")

        while searching or probing:
            finished, _ = wait([*searching, *probing], return_when=FIRST_COMPLETED)
            for future in finished:
                if future in searching:
                    i = searching.pop(future)
                    doc = future.result()
                    results[i] = doc
                    searched += 1
                    if doc["periodic"]:
                        probing[pool.submit(spread, doc["lumped_parameters"],
                                            doc["search"]["reduced_state"], doc["k_afo"])] = i
                        report()
                        continue
                    doc["search"]["periodic_spread"] = None
                else:
                    i = probing.pop(future)
                    doc = results[i]
                    assert doc is not None
                    doc["search"]["periodic_spread"] = future.result()
                done += 1
                report()
    return [doc for doc in results if doc is not None]


DISTINCT_GAIT = {"si_step_length_pct": 5.0, "si_swing_time_pct": 5.0,
                 "walking_speed_m_s": 0.05, "swing_time_left_s": 0.03,
                 "swing_time_right_s": 0.03}
"""Two periodic gaits at one stiffness are distinct when any of these outputs differs by more
than this: 5 percentage points of either SI (about half the seed's normal limits, 10 % and
9 %), 0.05 m/s, 30 ms. Searches of the
same gait from different starts land within it (the pilot's sweep, docs/model.md 5.9)."""


def distinct_gaits(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two ``gait`` documents differ by more than :data:`DISTINCT_GAIT`."""
    return any(a.get(k) is not None and b.get(k) is not None and abs(a[k] - b[k]) > tol
               for k, tol in DISTINCT_GAIT.items())


CROSS_CHECK_STEPS = 3.0
"""Neighbouring points are cross-checked when their periodic states lie more than this many
search steps apart (:data:`app.model.search.SEARCH_SCALE`: 1 deg, 10 deg/s, in the search's
coordinates, largest coordinate): a neighbour's gait leads the search to another gait mostly
where it is on another one, and neighbours on one gait mostly lie close. Measured on 8 default
sweeps (4 bodies, AFO left and right; scripts/whatif_cross_check_probe.py, docs/model.md
5.9): checking every pair found another gait across 13 of 40 neighbour pairs; this rule
checks 18 pairs and finds 11 of the 13 (the 2 it misses lay 1.2 and 1.9 steps apart) at
under half the cost, which keeps the 9-point sweep within its 10 s."""


CROSS_CHECK_SEARCH_SHARE = 0.8
"""Of the cross-check's progress, its searches; the rest is the other gaits' spread probes."""


def _state_steps(anthropometry: Anthropometry, options: ModelOptions | None,
                 a: dict[str, Any], b: dict[str, Any]) -> float:
    """How many search steps apart two points' periodic states are (largest coordinate)."""
    states = np.array([[float(d["search"]["reduced_state"][n]) for n in REDUCED_NAMES]
                       for d in (a, b)])
    z = foot_pitch_coordinates(anthropometry, states)
    scale = SEARCH_SCALE * search_units(anthropometry, options or ModelOptions())
    return float(np.max(np.abs((z[1] - z[0]) / scale)))


def _as_given(doc: dict[str, Any]) -> bool:
    """A point predicted with the lumped parameters as given (a minimal adaptation changes
    them per stiffness, so its neighbours' gaits are of other parameters)."""
    return (doc.get("adaptation") or {}).get("mode", "none") == "none"


def _seeds(doc: dict[str, Any]) -> bool:
    """A point whose gait can seed a neighbour's search: periodic, complete, as given."""
    return (bool(doc.get("periodic")) and doc.get("status") == "complete" and _as_given(doc)
            and bool((doc.get("search") or {}).get("reduced_state")))


def _search_from_neighbour(
    anthropometry: Anthropometry, params: LumpedParameters, check: tuple[float, list[float]],
    *, afo_side: str, start_side: str, options: ModelOptions | None,
) -> dict[str, Any] | None:
    """The periodic gait at stiffness ``check[0]`` that a warm search from the reduced state
    ``check[1]`` (a neighbour's gait) finds, or None (no periodic gait near it)."""
    k, seed = check
    found = seeded_search(anthropometry, params, seed_state=seed, k_afo_nm_per_deg=k,
                          afo_side=afo_side, start_side=start_side, options=options,
                          cold_fallback=False)  # a gait near the neighbour's, or none
    if not found.periodic:
        return None
    result = run_forward(anthropometry, params, found.initial_state, k_afo_nm_per_deg=k,
                         afo_side=afo_side, options=options or ModelOptions())
    if not result.closes_periodically:
        return None
    doc = result.to_dict()
    return {"global_error": doc["global_error"], "gait": doc["gait"],
            "initial_state": doc["initial_state"], "search": found.to_dict()}


def alternative_gaits(
    anthropometry: Anthropometry,
    params: LumpedParameters,
    results: Sequence[dict[str, Any]],
    *,
    afo_side: str,
    start_side: str = "right",
    options: ModelOptions | None = None,
    progress: ProgressCallback = no_progress,
) -> list[dict[str, Any]]:
    """Other periodic gaits at the sweep's stiffnesses, searched for from the neighbouring
    points' gaits (warm only, :func:`app.model.search.seeded_search`): a periodic point from
    each adjacent periodic point whose state lies more than :data:`CROSS_CHECK_STEPS` away, a
    point without a periodic gait from the nearest periodic point on each side. A periodic
    gait found is reported once per gait (for a periodic point only if distinct from its own,
    :func:`distinct_gaits`): ``{k_afo, seeded_from_k_afo, point_periodic, global_error, gait,
    initial_state, search}``, in ascending stiffness, with ``search.periodic_spread`` probed as
    a point's (:func:`app.model.search.spread_probe`), so that :func:`recommend` can weigh it
    in ``decisive``. The model can walk two gaits at one
    stiffness (the pilot at 2.05 Nm/deg: SI step 4.8 % and 19.6 %, docs/model.md 5.9) and each
    point's own search finds one of them (or, at a stiffness where it finds none, a periodic
    gait may still exist near a neighbour's), so a trade-off curve alone can switch between
    gaits unannounced. Points with parameters adapted per stiffness are not checked (their
    parameters differ between neighbours). Deterministic. The searches run one after another
    in this process (each one's batches use every core; a process pool's start-up cost more
    than it saved on the few searches of a sweep)."""
    by_k = sorted(range(len(results)), key=lambda i: results[i]["k_afo"])
    pairs: list[tuple[int, int]] = []
    for pos, i in enumerate(by_k):
        own = results[i]
        if not _as_given(own):
            continue
        if _seeds(own):  # the adjacent periodic points, where their states lie far
            for other in (pos - 1, pos + 1):
                if (0 <= other < len(by_k) and _seeds(results[by_k[other]])
                        and _state_steps(anthropometry, options, own,
                                         results[by_k[other]]) > CROSS_CHECK_STEPS):
                    pairs.append((i, by_k[other]))
            continue
        for side in (by_k[pos - 1::-1] if pos else [], by_k[pos + 1:]):  # nearest each side
            j = next((j for j in side if _seeds(results[j])), None)
            if j is not None:
                pairs.append((i, j))
    checks = [(float(results[i]["k_afo"]),
               [float(results[j]["search"]["reduced_state"][n]) for n in REDUCED_NAMES])
              for i, j in pairs]
    search = functools.partial(_search_from_neighbour, anthropometry, params,
                               afo_side=afo_side, start_side=start_side, options=options)
    found = []
    for done, check in enumerate(checks, start=1):
        found.append(search(check))
        progress(CROSS_CHECK_SEARCH_SHARE * done / len(checks),
                 f"{done}/{len(checks)} cross-checks")
    out: list[dict[str, Any]] = []
    for (i, j), alt in zip(pairs, found, strict=True):
        own = results[i]
        periodic = _seeds(own)
        if alt is None or (periodic and not distinct_gaits(alt["gait"], own["gait"])):
            continue
        if any(o["k_afo"] == own["k_afo"] and not distinct_gaits(o["gait"], alt["gait"])
               for o in out):
            continue  # the same other gait, found from both neighbours
        out.append({"k_afo": own["k_afo"], "seeded_from_k_afo": results[j]["k_afo"],
                    "point_periodic": periodic, **alt})
    out.sort(key=lambda o: o["k_afo"])
    for done, o in enumerate(out, start=1):  # each gait kept, its spread as a point's
        o["search"]["periodic_spread"] = spread_around(
            anthropometry, params, o["search"]["reduced_state"], o["k_afo"], afo_side=afo_side,
            start_side=start_side, options=options)
        progress(CROSS_CHECK_SEARCH_SHARE + (1 - CROSS_CHECK_SEARCH_SHARE) * done / len(out),
                 f"spread of {done}/{len(out)} other gaits")
    progress(1.0, "cross-checks done")
    return out


CROSS_CHECKED = {"checked": True, "reason": "each stiffness searched again from its "
                 "neighbours' gaits for another periodic gait (docs/model.md 5.9)"}
NOT_CROSS_CHECKED_ADAPTED = {"checked": False, "reason": "not checked: the lumped parameters "
                             "are adapted per stiffness, so neighbouring points are gaits of "
                             "other parameters"}
"""The what-if document's ``cross_check``: whether :func:`alternative_gaits` ran, and why not
(an empty ``alternative_gaits`` means "none found" only when it did)."""


def cross_check_sweep(
    anthropometry: Anthropometry,
    params: LumpedParameters,
    results: Sequence[dict[str, Any]],
    *,
    adaptation: str,
    afo_side: str,
    start_side: str = "right",
    options: ModelOptions | None = None,
    progress: ProgressCallback = no_progress,
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """A sweep's ``alternative_gaits`` and ``cross_check``, as ``afogait whatif`` and the
    worker's aggregate store them: :func:`alternative_gaits` with the parameters as given
    (``adaptation="none"``), none for parameters adapted per stiffness."""
    if adaptation != "none":
        return [], dict(NOT_CROSS_CHECKED_ADAPTED)
    found = alternative_gaits(anthropometry, params, results, afo_side=afo_side,
                              start_side=start_side, options=options, progress=progress)
    return found, dict(CROSS_CHECKED)


def _alternatives_note(alternatives: Sequence[dict[str, Any]], k_afo: float | None) -> str:
    """The recommendation's words on other periodic gaits (none: empty)."""
    if not alternatives:
        return ""
    def one(o: dict[str, Any]) -> str:
        g = o["gait"]
        return (f"{o['k_afo']:g} Nm/deg (global error {o['global_error']:.2f}, SI step "
                f"{g['si_step_length_pct']:.1f} %, SI swing {g['si_swing_time_pct']:.1f} %, "
                f"{g['walking_speed_m_s']:.2f} m/s)")
    at_choice = [o for o in alternatives if k_afo is not None and o["k_afo"] == k_afo]
    instead = [o for o in alternatives if not o.get("point_periodic", True)]
    elsewhere = [o for o in alternatives if o not in at_choice and o not in instead]
    parts = []
    if at_choice:
        parts.append("the model also has another periodic gait at the recommended stiffness: "
                     + "; ".join(one(o) for o in at_choice))
    if elsewhere:
        parts.append("other periodic gaits than those shown exist at "
                     + "; ".join(one(o) for o in elsewhere))
    if instead:
        parts.append("searched from a neighbouring stiffness's gait, a periodic gait was found "
                     "where the point's own search found none, at "
                     + "; ".join(one(o) for o in instead))
    return "; " + "; ".join(parts) + " (alternative_gaits)"


def trade_off(results: list[dict[str, Any]],
              alternatives: Sequence[dict[str, Any]] = ()) -> dict[str, list]:
    """The trade-off curves: each gait output against stiffness (None where incomplete), with
    whether each point is a periodic gait (a curve read on its own must not present the
    smallest-E gait of a stiffness without one as a prediction), how many other periodic
    gaits were found there (``alternative_gaits``, :func:`alternative_gaits`) and, per output,
    its spread over the periodic states around each gait (``<output>_spread``: [low,
    high] or None; ``search.periodic_spread``)."""
    keys = ("si_step_length_pct", "si_swing_time_pct", "walking_speed_m_s",
            "step_length_left_m", "step_length_right_m", "swing_time_left_s",
            "swing_time_right_s")
    out: dict[str, list] = {"k_afo": [r["k_afo"] for r in results],
                            "global_error": [r["global_error"] for r in results],
                            "periodic": [bool(r.get("periodic")) and r["status"] == "complete"
                                         for r in results],
                            "alternative_gaits": [sum(o["k_afo"] == r["k_afo"]
                                                      for o in alternatives)
                                                  for r in results]}
    for k in keys:
        out[k] = [r["gait"].get(k) for r in results]
        out[f"{k}_spread"] = [((r.get("search") or {}).get("periodic_spread") or {}).get(k)
                              for r in results]
    return out
