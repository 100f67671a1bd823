"""Periodic-state search: minimise the global error E (seed Eq. 2-22) over the reduced initial
state (theta_f1, theta_b1, theta_b2 and their rates, Eq. 2-20/2-21).

Two methods: the seed's grid enumeration (Table 2-5, :func:`grid_search`) as the reference,
and the fast search (:func:`fast_search`): one compiled batch over a coarse grid, then CMA-ES
(pycma) from the best few on a continuous state, the starts in lockstep: each generation of
all the starts one compiled batch.
Deterministic.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from app.errors import InputError
from app.model import kernel as K  # noqa: N812
from app.model.anthropometry import Anthropometry
from app.model.gait import F_GLOBAL_ERROR_S
from app.model.parameters import LumpedParameters, ModelOptions, similarity_ratios
from app.model.params_vector import parameter_vector
from app.model.state import (
    SIDE_INDEX,
    InitialState,
    chapter2_arrays,
    foot_pitch_coordinates,
    reduced_from_foot_pitch,
)
from app.progress import ProgressCallback, no_progress, scaled

REDUCED_NAMES = (
    "front_hip_deg",
    "back_hip_deg",
    "back_knee_deg",
    "front_hip_rate_deg_s",
    "back_hip_rate_deg_s",
    "back_knee_rate_deg_s",
)

SENSITIVITY_GRID = (
    (5, 30, 5),
    (-5, -30, -5),
    (20, 45, 5),
    (-100, -200, -50),
    (100, 150, 50),
    (100, 300, 50),
)
"""Seed Table 2-5, sensitivity analysis (start, stop, step; inclusive): 6,480 states."""

SIMULATION_GRID = (
    (5, 30, 1),
    (-5, -30, -1),
    (20, 45, 1),
    (-100, -200, -50),
    (100, 150, 50),
    (100, 300, 50),
)
"""Seed Table 2-5, simulation: 26 x 26 x 26 x 3 x 2 x 5 = 527,280 states."""

SEARCH_BOX = ((0.0, 40.0), (-40.0, 0.0), (5.0, 70.0), (-400.0, 100.0), (-100.0, 400.0),
              (-200.0, 600.0))
"""Bounds of the continuous refinement (a superset of Table 2-4's ranges)."""


def grid_values(spec: tuple[tuple[float, float, float], ...]) -> list[np.ndarray]:
    """Inclusive ranges of a Table 2-5 grid."""
    out = []
    for start, stop, step in spec:
        n = round((stop - start) / step) + 1
        out.append(start + step * np.arange(n, dtype=float))
    return out


def grid_states(spec: tuple[tuple[float, float, float], ...]) -> np.ndarray:
    """All combinations (n x 6, deg and deg/s), last dimension fastest."""
    return np.array(list(itertools.product(*grid_values(spec))), dtype=float)


def batch_errors(
    P: np.ndarray, a: Anthropometry, reduced: np.ndarray, start_side: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Run every reduced state (n x 6); returns (E, RES, TH, THD); E = inf if incomplete."""
    TH, THD, ok = chapter2_arrays(a, *reduced.T, start_side=start_side)
    RES = np.zeros((len(reduced), K.NRES))
    side = 1 if start_side == "right" else 0
    K.run_batch(P, TH, THD, side, RES)
    E = errors_from_results(RES, TH, THD)
    E[~ok] = np.inf
    return E, RES, TH, THD


def errors_from_results(RES: np.ndarray, TH: np.ndarray, THD: np.ndarray) -> np.ndarray:
    """Global error (Eq. 2-22, deg, deg/s, f = 0.1 s) of kernel results; inf if incomplete."""
    d = np.degrees(RES[:, K.R_TH_END:K.R_TH_END + 6] - TH)
    dd = np.degrees(RES[:, K.R_THD_END:K.R_THD_END + 6] - THD)
    E = np.linalg.norm(d, axis=1) + F_GLOBAL_ERROR_S * np.linalg.norm(dd, axis=1)
    E[RES[:, K.R_STATUS] != 1.0] = np.inf
    return E


PLAUSIBLE_STEP_OVER_STATURE = (0.20, 0.45)
PLAUSIBLE_SWING_S = (0.25, 0.55)
"""The plausibility bands of issues 2 and 3 (step length / stature, swing time)."""


def plausibility_penalty(RES: np.ndarray, stature_m: float) -> np.ndarray:
    """How far each kernel result's two steps and two swings lie outside the plausibility
    bands, summed (step as a fraction of stature, swing in s, each x 100: a swing 0.01 s too
    long costs 1); 0 inside the bands, inf for an incomplete cycle."""
    pen = np.zeros(len(RES))
    lo, hi = PLAUSIBLE_STEP_OVER_STATURE
    for col in (K.R_SL, K.R_SL + 1):
        r = RES[:, col] / stature_m
        pen += 100.0 * np.maximum(0.0, np.maximum(lo - r, r - hi))
    lo, hi = PLAUSIBLE_SWING_S
    for a, b in ((K.R_T, K.R_T + 1), (K.R_T + 2, K.R_T + 3)):
        sw = RES[:, b] - RES[:, a]
        pen += 100.0 * np.maximum(0.0, np.maximum(lo - sw, sw - hi))
    pen[RES[:, K.R_STATUS] != 1.0] = np.inf
    return pen


PERIODIC_E_MAX = 3.0
"""A cycle with E <= 3 counts as periodic (Table 2-7's minima are 1.2-2.6)."""

SPREAD_OUTPUTS = ("si_step_length_pct", "si_swing_time_pct", "walking_speed_m_s",
                  "step_length_left_m", "step_length_right_m", "swing_time_left_s",
                  "swing_time_right_s")
"""The gait outputs whose spread over periodic states is reported (:func:`spread_probe`)."""
SPREAD_QUANTILES = (0.05, 0.95)
"""The spread is the middle 90 % of those states' outputs (robust to a few stray states)."""
SPREAD_EVALUATIONS = 192
SPREAD_INITIAL_STEPS = (1.0, 0.5, 0.25, 0.125, 0.0625)
SPREAD_MIN_STATES = 10
"""The spread probe (:func:`spread_probe`): a warm CMA-ES search of this many evaluations at the
model's step from the reported state, with the cold search's initial step (1 search unit),
then, where that finds fewer than :data:`SPREAD_MIN_STATES` periodic states (a first
generation that completes no cycle stops CMA-ES on a flat ranking; or the gait lies so near
E = 3 that few states around it pass), with half, a quarter, an eighth and a sixteenth of it.
The last two since the evening of 2026-12-25: the 1.60 m woman's no-AFO gait (E 2.33) had 5
states after the first three and 31 at a sixteenth, over the same SI step (1.0-1.9 %; 1.3-2.1 %
with a quarter and twice the evaluations), so its sweeps' verdicts were "not known"."""


class PeriodicSet:
    """The periodic states (E <= :data:`PERIODIC_E_MAX`) a search evaluated at the model's
    step, with their gait outputs (:func:`app.model.cycle.gait_of_results`); a
    :func:`fast_search` asked to (``keep_periodic``) keeps one
    (``SearchResult.periodic_set``), and :func:`spread_probe` reports its spread. The states
    of one basin, the one the search explored: another periodic gait elsewhere (the
    what-if's cross-check, ``alternative_gaits``) is not in it.

    Why: E <= 3 is the seed's test of periodicity (Table 2-7), and it does not pin the gait
    down. States that pass it as well as the reported one can walk rather differently (the
    pilot without an AFO: SI step 0.5-6.6 % over the probe's periodic states, middle 90 %,
    around a reported 0.5 %; docs/model.md 5.10), so a stiffness's gait outputs are reported
    with this spread, and a recommendation says when it does not separate the stiffnesses
    compared."""

    def __init__(self, start_side: str) -> None:
        self.start_side = start_side
        self.states = np.zeros((0, 6))
        self.outputs: dict[str, np.ndarray] = {k: np.zeros(0) for k in SPREAD_OUTPUTS}
        self._row: dict[bytes, int] = {}  # a kept state (its bytes) -> its row

    @staticmethod
    def _key(state: np.ndarray) -> bytes:
        """A state's identity: states are compared bit for bit."""
        return np.ascontiguousarray(state, float).tobytes()

    def _fresh(self, states: np.ndarray) -> np.ndarray:
        """Which rows are states not kept yet (a state re-ranked is counted once), registering
        them at the rows they will take."""
        fresh = np.zeros(len(states), bool)
        next_row = len(self.states)
        for i, row in enumerate(states):
            key = self._key(row)
            if key not in self._row:
                self._row[key] = next_row
                next_row += 1
                fresh[i] = True
        return fresh

    def _append(self, states: np.ndarray, outputs: dict[str, np.ndarray]) -> None:
        fresh = self._fresh(states)
        self.states = np.vstack([self.states, states[fresh]])
        for k in SPREAD_OUTPUTS:
            self.outputs[k] = np.concatenate([self.outputs[k], outputs[k][fresh]])

    def add(self, states: np.ndarray, E: np.ndarray, RES: np.ndarray) -> None:
        """Keep the periodic rows of one batch (states n x 6, their E and kernel rows)."""
        from app.model.cycle import gait_of_results

        keep = E <= PERIODIC_E_MAX
        if keep.any():
            self._append(states[keep], gait_of_results(RES[keep], self.start_side))

    def merged(self, other: PeriodicSet | None) -> PeriodicSet:
        """This set and ``other`` (another search on the same problem) together."""
        if other is None:
            return self
        out = PeriodicSet(self.start_side)
        for part in (self, other):
            out._append(part.states, part.outputs)
        return out

    def spread(self, reported: np.ndarray | None = None) -> dict[str, Any] | None:
        """``{"n_states", "quantiles", output: [low, high], ...}`` (:data:`SPREAD_OUTPUTS`;
        the :data:`SPREAD_QUANTILES` of the states' outputs, widened to take in the
        ``reported`` state's own where it is one of them, so the reported gait always lies
        inside; None for an output no state defines), or None when the search visited no
        periodic state."""
        n = len(self.states)
        if n == 0:
            return None
        own = None if reported is None else self._row.get(self._key(reported))
        doc: dict[str, Any] = {"n_states": n, "quantiles": list(SPREAD_QUANTILES)}
        for k in SPREAD_OUTPUTS:
            values = self.outputs[k]
            v = values[np.isfinite(values)]
            if not len(v):
                doc[k] = None
                continue
            lo, hi = (float(q) for q in np.quantile(v, SPREAD_QUANTILES))
            if own is not None and math.isfinite(values[own]):
                lo, hi = min(lo, float(values[own])), max(hi, float(values[own]))
            doc[k] = [lo, hi]
        return doc


@dataclass
class SearchResult:
    """Best reduced state found, with its global error (inf when nothing completed), and the
    periodic states the search visited (``periodic_set``, not in :meth:`to_dict`: how a
    search samples them depends on its path, so a spread is measured by :func:`spread_probe`
    alone; None where not recorded)."""

    reduced: np.ndarray
    global_error: float
    method: str
    evaluations: int
    initial_state: InitialState
    periodic: bool
    details: dict[str, Any] = field(default_factory=dict)
    periodic_set: PeriodicSet | None = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict[str, Any]:
        return {
            "reduced_state": dict(zip(REDUCED_NAMES, (float(x) for x in self.reduced),
                                      strict=True)),
            "global_error": self.global_error if math.isfinite(self.global_error) else None,
            "method": self.method,
            "evaluations": self.evaluations,
            "periodic": self.periodic,
            **self.details,
        }


def _to_initial(a: Anthropometry, reduced: np.ndarray, start_side: str) -> InitialState:
    TH, THD, _ = chapter2_arrays(a, *[[x] for x in reduced], start_side=start_side)
    return InitialState(tuple(float(x) for x in np.degrees(TH[0])),
                        tuple(float(x) for x in np.degrees(THD[0])), start_side)


def grid_search(
    anthropometry: Anthropometry,
    params: LumpedParameters,
    *,
    k_afo_nm_per_deg: float = 0.0,
    afo_side: str = "none",
    start_side: str = "right",
    options: ModelOptions | None = None,
    grid: tuple[tuple[float, float, float], ...] = SENSITIVITY_GRID,
    chunk: int = 20000,
    stride: int = 1,
    progress: ProgressCallback = no_progress,
) -> SearchResult:
    """The seed's enumeration (Section 2.2.8, Fig. 2-4): every grid state, minimum E.

    The grid is generated chunk by chunk (the order of :func:`grid_states`) and each chunk
    runs as one compiled parallel batch (all cores). Geometrically infeasible states
    (Eq. 2-16*: the back toe cannot reach the ground) are not integrated: their E is inf and
    they are not counted in ``complete_cycles``. The minimum is the first state of least E in
    grid order (as :func:`batch_errors` over :func:`grid_states` and ``argmin``). ``stride``
    > 1 evaluates only every stride-th state (a labelled fraction, for benchmarks)."""
    options = options or ModelOptions()
    P = parameter_vector(anthropometry, params, k_afo_nm_per_deg=k_afo_nm_per_deg,
                         afo_side=afo_side, options=options)
    values = grid_values(grid)
    shape = tuple(len(v) for v in values)
    index = np.arange(0, int(np.prod(shape)), max(1, int(stride)))
    side = 1 if start_side == "right" else 0
    best_e = np.inf
    best = np.array([v[0] for v in values])
    n_complete = 0
    for i in range(0, len(index), chunk):
        sub = np.unravel_index(index[i:i + chunk], shape)
        part = np.column_stack([v[j] for v, j in zip(values, sub, strict=True)])
        TH, THD, ok = chapter2_arrays(anthropometry, *part.T, start_side=start_side)
        run = np.flatnonzero(ok)
        TH_run = np.ascontiguousarray(TH[run])
        THD_run = np.ascontiguousarray(THD[run])
        RES = np.zeros((len(run), K.NRES))
        K.run_batch(P, TH_run, THD_run, side, RES)
        E = np.full(len(part), np.inf)
        E[run] = errors_from_results(RES, TH_run, THD_run)
        n_complete += int(np.sum(RES[:, K.R_STATUS] == 1.0))
        j = int(np.argmin(E))
        if E[j] < best_e:
            best_e = float(E[j])
            best = part[j]
        progress(min(1.0, (i + len(part)) / len(index)), "grid search")
    return SearchResult(best.copy(), best_e, "grid", len(index),
                        _to_initial(anthropometry, best, start_side),
                        best_e <= PERIODIC_E_MAX, {"complete_cycles": n_complete})


FAST_COARSE_STATES = np.array(list(itertools.product(
    (10.0, 20.0, 30.0), (-10.0, -20.0, -30.0), (20.0, 30.0, 40.0), (-100.0, -150.0),
    (100.0, 150.0), (100.0, 200.0, 300.0))), dtype=float)
"""The fast search's coarse batch: 324 states spanning Table 2-4's ranges."""


FAST_EVALUATIONS = 1600
"""The fast search's default refinement budget (forward passes after the coarse batch)."""
FAST_COARSE_DT_FACTOR = 2.0
"""The fast search's exploring stage integrates with this many times the model's step
(``ModelOptions.dt_s``: 4 ms for the default 2 ms)."""
FAST_COARSE_SHARE = 0.8
"""Share of each CMA-ES start's budget spent at the coarse step, after the coarse batch (also
at the coarse step); the rest, and the final E, at the model's own step.

Why (a departure from one-step searching; docs/model.md 5.8): the search is CPU-bound, a
forward pass at 4 ms costs about 0.55 of one at 2 ms, and the 9-point what-if sweep needs
about 20 s of CPU at 2 ms throughout, more than the 10 s target allows on two shared cores.
A state found at 4 ms alone need not complete at 2 ms (pilot, 6.9 N m/deg: it does not), so
the last 20 % of the budget continues each start at 2 ms from where it is, and every E the
search reports is a 2 ms E. Pilot, the default 9 stiffnesses: CPU 13.2 s against 22.0 s, the
sum of the 9 minimum E 9.4 against 7.3, every one still periodic (largest 2.4)."""


def fast_search(
    anthropometry: Anthropometry,
    params: LumpedParameters,
    *,
    k_afo_nm_per_deg: float = 0.0,
    afo_side: str = "none",
    start_side: str = "right",
    options: ModelOptions | None = None,
    n_starts: int = 1,
    max_evaluations: int = FAST_EVALUATIONS,
    seeds: np.ndarray | None = None,
    warm: bool = False,
    plausibility_weight: float = 0.0,
    coarse_share: float = FAST_COARSE_SHARE,
    initial_step: float | None = None,
    keep_periodic: bool = False,
    progress: ProgressCallback = no_progress,
) -> SearchResult:
    """Batch over the coarse states (plus optional seed states), then CMA-ES (pycma) from the
    ``n_starts`` best, in the foot-pitch coordinates of the reduced state
    (:data:`FOOT_PITCH_BOX`), the starts in lockstep (each round, every
    running start's generation in one compiled batch, so the batch fills both cores; each
    start samples from its own generator, so its path and the result are the same as if the
    starts ran one after another).
    ``warm`` (with ``seeds``): skip the coarse batch and search from the seeds only, with a
    smaller initial step (continuation); ``initial_step`` replaces the CMA-ES initial step (in
    search units: 1 cold, 0.5 warm by default). ``keep_periodic``: the result's
    ``periodic_set`` holds the periodic states evaluated at the model's step
    (:class:`PeriodicSet`, for :func:`spread_probe`). Deterministic (fixed CMA seeds).

    Why CMA-ES: the global error is not smooth in the initial state (event timing: a 0.05 deg
    change can move a heel strike by tens of ms, scripts/model_periodicity_probe.py), so
    gradient and simplex refinements stall at the first kink; CMA-ES ranks whole populations,
    and the populations are kernel batches. At equal evaluations it finds lower E than
    the Nelder-Mead refinement it replaces (docs/model.md, 5.5).

    ``plausibility_weight`` w > 0 ranks states by E + w * :func:`plausibility_penalty` (0 =
    E alone, the default), so that a plausible near-periodic gait wins over an implausible
    periodic one (an AFO-side shuffle with a 0.16 s swing, say: docs/model.md 4); the result's
    ``global_error`` is still E, its ``details["plausibility_penalty"]`` the penalty.

    ``coarse_share`` s: the coarse batch and the first s of each start's budget integrate at
    :data:`FAST_COARSE_DT_FACTOR` times the model's step (:data:`FAST_COARSE_SHARE`); then
    the best states so far are re-ranked at the model's step and the starts go on there. 0,
    a budget too small for one CMA-ES generation per start, or a model step whose double
    exceeds ModelOptions' largest (5 ms) searches at the model's step throughout. The
    result's E is always at the model's step."""
    import cma

    if not 0.0 <= coarse_share <= 1.0:
        raise InputError(f"{coarse_share!r} is outside [0, 1]", field="coarse_share")
    options = options or ModelOptions()
    P_model = parameter_vector(anthropometry, params, k_afo_nm_per_deg=k_afo_nm_per_deg,
                               afo_side=afo_side, options=options)
    P_coarse = P = P_model  # P: the step the objective integrates with now
    coarse_dt_s = options.dt_s * FAST_COARSE_DT_FACTOR
    if (coarse_share > 0.0 and coarse_dt_s <= 0.005  # ModelOptions' largest step
            and max_evaluations // max(1, n_starts) >= CMA_POPSIZE):  # a start will run
        P_coarse = P = parameter_vector(
            anthropometry, params, k_afo_nm_per_deg=k_afo_nm_per_deg, afo_side=afo_side,
            options=dataclasses.replace(options, dt_s=coarse_dt_s))
    # the two-step search reports into the first half: a fallback may take the second
    report = scaled(progress, 0.0, 0.5) if P_coarse is not P_model else progress
    units, scale, box_lo, box_hi, lo, hi = _search_frame(anthropometry, options)
    coarse = FAST_COARSE_STATES * units
    if seeds is not None and len(seeds):
        s = np.asarray(seeds, float).reshape(-1, 6)
        coarse = s if warm else np.vstack([s, coarse])

    visited = PeriodicSet(start_side) if keep_periodic else None

    def objective(states: np.ndarray) -> np.ndarray:
        """Ranking value of reduced states: E, plus the weighted plausibility penalty. With
        ``keep_periodic``, the periodic states at the model's step are kept."""
        e, res, _, _ = batch_errors(P, anthropometry, states, start_side)
        if visited is not None and P is P_model:
            visited.add(states, e, res)
        if plausibility_weight <= 0.0:
            return e
        return e + plausibility_weight * plausibility_penalty(res, anthropometry.stature_m)

    E = objective(coarse)
    evaluations = len(coarse)
    report(0.1, "coarse batch")
    order = np.argsort(E, kind="stable")
    starts = [coarse[i] for i in order[:n_starts] if np.isfinite(E[i])]
    best_x = coarse[order[0]].copy()
    best_e = float(E[order[0]])
    budget = max(0, max_evaluations)  # refinement evaluations, after the coarse batch
    sigma0 = initial_step if initial_step is not None else (0.5 if warm else 1.0)
    runs: list[_CmaRun] = []
    for n, x0 in enumerate(starts):
        share = budget // (len(starts) - n)  # the rest, split over the starts left
        budget -= share
        if share < CMA_POPSIZE:
            continue
        z0 = np.clip(foot_pitch_coordinates(anthropometry, x0)[0] / scale,
                     lo + 1e-9, hi - 1e-9)
        # each start samples from a generator of its own, seeded 1 + n: the numbers pycma's
        # "seed": 1 + n gave from numpy's global generator when the starts ran one after
        # another, now independent of how the starts' generations interleave
        rng = np.random.RandomState(1 + n)
        runs.append(_CmaRun(cma.CMAEvolutionStrategy(z0.tolist(), sigma0, {
            "bounds": [lo.tolist(), hi.tolist()], "seed": np.nan, "randn": rng.randn,
            "popsize": CMA_POPSIZE, "maxfevals": share, "verbose": -9, "tolfun": 1e-6,
            "tolx": 1e-6}), share))
    total = sum(r.share for r in runs)
    while True:
        # the starts in lockstep: every running start's generation in ONE kernel batch (all
        # cores), member-major so each thread's block mixes the starts (they cost unlike)
        active = [r for r in runs if not r.es.stop() and r.used + CMA_POPSIZE <= r.share]
        if P is not P_model and (not active or any(r.used >= coarse_share * r.share
                                                   for r in runs)):
            # to the model's step: the best states so far re-ranked there, the starts go on
            P = P_model
            candidates = np.array([best_x] + [r.best_x for r in runs if r.best_x is not None])
            e_candidates = objective(candidates)
            evaluations += len(candidates)
            j = int(np.argmin(e_candidates))
            best_e, best_x = float(e_candidates[j]), candidates[j].copy()
            for r in runs:
                r.best_e = np.inf  # a start's best counts from its first fine generation
            continue
        if not active:
            break
        Z = np.stack([r.ask() for r in active], axis=1)  # member, start, 6
        X, inside = reduced_from_foot_pitch(anthropometry, (Z * scale).reshape(-1, 6))
        inside &= np.all(np.greater_equal(X, box_lo) & np.less_equal(X, box_hi), axis=1)
        e: np.ndarray = np.full(len(X), np.inf)  # (member x start), reshaped below
        if inside.any():
            e[inside] = objective(X[inside])
        X = X.reshape(CMA_POPSIZE, len(active), 6)
        e = e.reshape(CMA_POPSIZE, len(active))
        for i, r in enumerate(active):
            r.record(Z[:, i], X[:, i], e[:, i])
        report(0.1 + 0.9 * sum(r.used for r in runs) / total, "refinement")
    for r in runs:  # the starts' bests in start order: as if they had run one after another
        evaluations += r.used
        if r.best_e < best_e:
            best_e = r.best_e
            best_x = r.best_x
    details: dict[str, Any] = {}
    ranking = best_e
    if plausibility_weight > 0.0:
        e1, res, _, _ = batch_errors(P_model, anthropometry, best_x[None, :], start_side)
        best_e = float(e1[0])  # E itself, not the ranking value
        details["plausibility_penalty"] = float(
            plausibility_penalty(res, anthropometry.stature_m)[0])
    found = SearchResult(best_x, best_e, "fast", evaluations,
                         _to_initial(anthropometry, best_x, start_side),
                         best_e <= PERIODIC_E_MAX, details, visited)
    if P_model is P_coarse or found.periodic:
        progress(1.0, "refinement")
        return found
    # no periodic gait from the two-step search: the search again at the model's step alone
    # (deterministic, so never worse than that search: docs/model.md 5.8); the better one
    again = fast_search(anthropometry, params, k_afo_nm_per_deg=k_afo_nm_per_deg,
                        afo_side=afo_side, start_side=start_side, options=options,
                        n_starts=n_starts, max_evaluations=max_evaluations, seeds=seeds,
                        warm=warm, plausibility_weight=plausibility_weight,
                        coarse_share=0.0, initial_step=initial_step,
                        keep_periodic=keep_periodic,
                        progress=scaled(lambda f, stage: progress(f, f"{stage}, one-step"),
                                        0.5, 1.0))
    again_ranking = again.global_error + plausibility_weight * again.details.get(
        "plausibility_penalty", 0.0)
    better = again if again_ranking < ranking else found
    better.evaluations = found.evaluations + again.evaluations
    if visited is not None:
        better.periodic_set = visited.merged(again.periodic_set)
    better.details["searched_at_model_step_only"] = better is again
    return better


WARM_EVALUATIONS = 600
"""Refinement budget of a search from a seed state (:func:`seeded_search`), warm and, where
that loses the gait, cold."""


def seeded_search(
    anthropometry: Anthropometry,
    params: LumpedParameters,
    *,
    seed_state: npt.ArrayLike | None = None,
    k_afo_nm_per_deg: float = 0.0,
    afo_side: str = "none",
    start_side: str = "right",
    options: ModelOptions | None = None,
    max_evaluations: int | None = None,
    coarse_share: float = FAST_COARSE_SHARE,
    cold_fallback: bool = True,
    progress: ProgressCallback = no_progress,
) -> SearchResult:
    """:func:`fast_search` from a ``seed_state`` (a reduced state, 6): warm from it
    (:data:`WARM_EVALUATIONS`), and where that finds no complete cycle (the seed's gait is
    lost here) and ``cold_fallback``, cold with the seed among the coarse states
    (:data:`WARM_EVALUATIONS`; the warm search reports into the first half of ``progress``,
    the cold one into the second). Without a seed, the cold search (:data:`FAST_EVALUATIONS`).
    ``max_evaluations`` replaces the budgets."""
    def search(**kw: Any) -> SearchResult:
        return fast_search(anthropometry, params, k_afo_nm_per_deg=k_afo_nm_per_deg,
                           afo_side=afo_side, start_side=start_side, options=options,
                           coarse_share=coarse_share, **kw)

    if seed_state is None:
        found = search(max_evaluations=max_evaluations or FAST_EVALUATIONS, progress=progress)
    else:
        seeds = np.asarray(seed_state, float).reshape(1, 6)
        found = search(seeds=seeds, warm=True,
                       max_evaluations=max_evaluations or WARM_EVALUATIONS,
                       progress=scaled(progress, 0.0, 0.5))
        if cold_fallback and not math.isfinite(found.global_error):
            found = search(seeds=seeds, max_evaluations=max_evaluations or WARM_EVALUATIONS,
                           progress=scaled(progress, 0.5, 1.0))
    progress(1.0, "search done")
    return found


def spread_probe(
    anthropometry: Anthropometry,
    params: LumpedParameters,
    reduced: npt.ArrayLike,
    *,
    k_afo_nm_per_deg: float = 0.0,
    afo_side: str = "none",
    start_side: str = "right",
    options: ModelOptions | None = None,
) -> dict[str, Any] | None:
    """The spread of the gait outputs over periodic states around a reported one
    (:meth:`PeriodicSet.spread`, widened to take in the reported state): the periodic states
    a fixed exploration from ``reduced`` visits, a warm :func:`fast_search` of
    :data:`SPREAD_EVALUATIONS` at the model's step with the first initial step of
    :data:`SPREAD_INITIAL_STEPS` that finds :data:`SPREAD_MIN_STATES` of them (the document's
    ``initial_step``; ``evaluations`` counts every try). The same exploration for every point
    whatever search found it (cold, warm from a neighbour or a calibration, with adapted
    parameters), so that two points' spreads can be compared: the searches' own samples differ
    with their path (a warm search from the optimum with a step of 0.5 sees a patch on one side
    of it, a cold one the way it came; docs/model.md 5.10). Deterministic. None when no
    periodic state is visited."""
    state = np.asarray(reduced, float).reshape(1, 6)
    spread: dict[str, Any] | None = None
    evaluations = 0
    for step in SPREAD_INITIAL_STEPS:
        probe = fast_search(anthropometry, params, k_afo_nm_per_deg=k_afo_nm_per_deg,
                            afo_side=afo_side, start_side=start_side, options=options,
                            seeds=state, warm=True, max_evaluations=SPREAD_EVALUATIONS,
                            coarse_share=0.0, initial_step=step, keep_periodic=True)
        evaluations += probe.evaluations
        found = probe.periodic_set.spread(state[0]) if probe.periodic_set else None
        if found is not None and (spread is None or found["n_states"] > spread["n_states"]):
            spread = {**found, "initial_step": step}
        if spread is not None and spread["n_states"] >= SPREAD_MIN_STATES:
            break
    if spread is not None:
        spread["evaluations"] = evaluations
    return spread


def search_units(anthropometry: Anthropometry, options: ModelOptions) -> np.ndarray:
    """Per reduced-state dimension, the factor the search's bounds, coarse batch and step units
    are multiplied by: 1 for the angles, and for the rates 1 (the default) or, with
    ``options.constants_scaling="similarity"``, 1 / sqrt(lambda): a body of lambda times the
    pilot's leg walks the pilot's angles at rates 1 / sqrt(lambda) times the pilot's
    (docs/model.md 4)."""
    units = np.ones(6)
    if options.constants_scaling == "similarity":
        units[3:] = 1.0 / math.sqrt(similarity_ratios(anthropometry)[0])
    return units


def _search_frame(
    anthropometry: Anthropometry, options: ModelOptions
) -> tuple[np.ndarray, ...]:
    """What the fast and the adapted search share for this body: ``(units, scale, box_lo,
    box_hi, lo, hi)``: :func:`search_units`, the CMA-ES step units (:data:`SEARCH_SCALE` x
    units), the reduced-state bounds (:data:`SEARCH_BOX` x units) and the CMA-ES coordinates'
    bounds (:data:`FOOT_PITCH_BOX` x units / scale)."""
    units = search_units(anthropometry, options)
    scale = SEARCH_SCALE * units
    return (units, scale,
            np.array([b[0] for b in SEARCH_BOX]) * units,
            np.array([b[1] for b in SEARCH_BOX]) * units,
            np.array([b[0] for b in FOOT_PITCH_BOX]) * units / scale,
            np.array([b[1] for b in FOOT_PITCH_BOX]) * units / scale)


SEARCH_SCALE = np.array([1.0, 1.0, 1.0, 10.0, 10.0, 10.0])
"""Units of the fast search's continuous variables (deg, deg/s), the CMA-ES initial step."""
FOOT_PITCH_BOX = (SEARCH_BOX[0], SEARCH_BOX[1], (-89.0, 0.0), SEARCH_BOX[3], SEARCH_BOX[4],
                  (-1500.0, 1500.0))
"""Bounds of the CMA-ES coordinates (front hip, back hip, back foot pitch, their rates); the
reduced states they map to must also lie in :data:`SEARCH_BOX`.

Why these coordinates (``app.model.state.foot_pitch_coordinates``): the model's toe-off puts
the back foot within 7-10 deg of the vertical ankle-toe line, where the seed's coordinates
(back knee, its rate) move the derived back-ankle rate by ~45 deg/s per 0.05 deg; searched
in the foot pitch, the search finds lower E on every body and stiffness measured, with fewer
evaluations (pilot, 0 / 3.4 / 6.9 N m/deg: 0.35 / 4.74 / 12.7 with one start and 1,600
evaluations, against 0.56 / 5.87 / 14.4 with two starts and 2,400 in the seed's coordinates;
docs/model.md 5.6)."""
CMA_POPSIZE = 16
"""CMA-ES population per start and generation (the starts' generations share one batch)."""


class _CmaRun:
    """One CMA-ES start of the fast search: its strategy, budget, evaluations used and best."""

    def __init__(self, es: Any, share: int) -> None:
        self.es = es
        self.share = share
        self.used = 0
        self.best_e = np.inf
        self.best_x: np.ndarray | None = None

    def ask(self) -> np.ndarray:
        return np.asarray(self.es.ask())

    def record(self, Z: np.ndarray, X: np.ndarray, e: np.ndarray) -> None:
        """Tell one generation (scaled asks Z, states X, errors e) and keep the best."""
        self.used += len(X)
        j = int(np.argmin(e))
        if e[j] < self.best_e:
            self.best_e = float(e[j])
            self.best_x = X[j].copy()
        self.es.tell(list(Z), np.where(np.isfinite(e), e, INCOMPLETE_PENALTY).tolist())
INCOMPLETE_PENALTY = 1000.0
"""Ranking value of a state whose cycle does not complete (E is undefined)."""


def find_periodic_state(
    anthropometry: Anthropometry,
    params: LumpedParameters,
    *,
    k_afo_nm_per_deg: float = 0.0,
    afo_side: str = "none",
    start_side: str = "right",
    options: ModelOptions | None = None,
    progress: ProgressCallback = no_progress,
) -> SearchResult:
    """The default search used by ``simulate`` without an initial state (the fast method)."""
    return fast_search(anthropometry, params, k_afo_nm_per_deg=k_afo_nm_per_deg,
                       afo_side=afo_side, start_side=start_side, options=options,
                       progress=progress)


ADAPT_SCALE = 0.25
"""Unit of the adapted search's parameter coordinates: u = log(p / p_reference) / 0.25, so
one unit is a change of about 28 % (exp(0.25) - 1)."""
ADAPT_MAX_UNITS = 3.0
"""Bounds of those coordinates: every parameter within exp(+-0.75) = 0.47-2.1 times its
reference value (and inside :data:`app.model.parameters.LUMPED_RANGE`)."""
ADAPT_TARGET_E = 2.0
"""Below this E the adapted search ranks by the parameter change alone: a margin under
:data:`PERIODIC_E_MAX` so that the forward pass, re-run from the state in degrees, is still
periodic."""
ADAPT_CHANGE_WEIGHT = 0.05
"""Ranking cost of the change, per unit squared (a 1-unit change of one parameter costs as
much as 0.05 of E above the target)."""
ADAPT_EVALUATIONS = 3000
ADAPT_POPSIZE = 24

TARGET_SCALES = {
    "swing_time_s": 0.005,
    "stance_time_s": 0.005,
    "double_stance_2_s": 0.01,
    "shank_pitch_toe_off_deg": 1.0,
    "shank_pitch_rate_toe_off_deg_s": 10.0,
    "shank_pitch_heel_strike_deg": 1.0,
    "shank_pitch_rate_heel_strike_deg_s": 10.0,
    "shank_pitch_contralateral_hs_deg": 1.0,
}
"""What an AFO-side shank IMU measures of a cycle (the inverse mode's constraints, Eq.
3-16..3-21 and the two contralateral ones, docs/inverse.md), each with its tolerance, which is
the unit of its mismatch in :func:`adapted_search` with ``targets``. For a periodic gait the
two toe-offs are one: ``shank_pitch_toe_off_deg`` and its rate stand for t0 and t2."""
TARGET_WEIGHT = 1.0
"""Ranking cost of a target missed by one tolerance."""
TARGET_E_WEIGHT = 10.0
"""With targets, the ranking cost of E above :data:`ADAPT_TARGET_E`, per unit: the calibrated
gait must be periodic first (with weight 1 a 6.9 N m/deg session's calibration traded E 6.6
for a 4 deg closer heel-strike pitch), then show the targets."""


def afo_features(RES: np.ndarray, afo_side: str, start_side: str) -> np.ndarray:
    """The :data:`TARGET_SCALES` quantities of kernel results (n x 8, in that order; deg,
    deg/s, s) for the AFO-side shank, assuming the cycle periodic (stance = cycle - swing)."""
    a = SIDE_INDEX[afo_side]
    t = RES[:, K.R_T:K.R_T + 5]
    afo_starts = start_side == afo_side
    swing = t[:, 1] - t[:, 0] if afo_starts else t[:, 3] - t[:, 2]
    ds2 = t[:, 4] - t[:, 3] if afo_starts else t[:, 2] - t[:, 1]
    rate_hs = 0.5 * (RES[:, K.R_HS_SWING_RATE_PRE + a] + RES[:, K.R_HS_SWING_RATE_POST + a])
    return np.column_stack([
        swing, (t[:, 4] - t[:, 0]) - swing, ds2,
        np.degrees(RES[:, K.R_TO_PITCH + a]), np.degrees(RES[:, K.R_TO_RATE + a]),
        np.degrees(RES[:, K.R_HS_SWING_PITCH + a]), np.degrees(rate_hs),
        np.degrees(RES[:, K.R_HS_STANCE_PITCH + 1 - a]),
    ])


@dataclass
class AdaptedSearchResult:
    """A periodic gait with the lumped parameters changed as little as the search could: the
    parameters used, the state found (``search``), and the change from the reference."""

    params: LumpedParameters
    reference: LumpedParameters
    search: SearchResult
    targets: dict[str, float] | None = None
    target_residuals: dict[str, float] | None = None

    def change_pct(self) -> dict[str, float]:
        """Per parameter, 100 (p / p_reference - 1); 0 where the reference is 0."""
        new, ref = self.params.to_dict(), self.reference.to_dict()
        return {n: (100.0 * (new[n] / ref[n] - 1.0) if ref[n] > 0 else 0.0) for n in new}

    def to_dict(self) -> dict[str, Any]:
        change = self.change_pct()
        return {
            "mode": "minimal",
            "reference_lumped_parameters": self.reference.to_dict(),
            "lumped_parameters": self.params.to_dict(),
            "change_pct": change,
            "max_abs_change_pct": max(abs(v) for v in change.values()),
            "global_error": self.search.global_error
            if math.isfinite(self.search.global_error) else None,
            "evaluations": self.search.evaluations,
            "periodic": self.search.periodic,
            "reduced_state": dict(zip(REDUCED_NAMES, (float(x) for x in self.search.reduced),
                                      strict=True)),
            "targets": self.targets,
            "target_residuals": self.target_residuals,
        }


def adapted_search(
    anthropometry: Anthropometry,
    reference: LumpedParameters,
    *,
    k_afo_nm_per_deg: float = 0.0,
    afo_side: str = "none",
    start_side: str = "right",
    options: ModelOptions | None = None,
    seed_state: npt.ArrayLike | None = None,
    max_evaluations: int = ADAPT_EVALUATIONS,
    targets: dict[str, float] | None = None,
    progress: ProgressCallback = no_progress,
) -> AdaptedSearchResult:
    """The periodic gait nearest the ``reference`` lumped parameters (a departure from the
    seed, which holds the parameters fixed and searches the state only).

    Why: the model's periodic gaits are thin in parameter space. Lumped parameters estimated
    by the inverse mode reproduce each measured cycle, but on the synthetic sessions neither
    any one cycle's set nor their mean has a periodic gait (E 4.7-13 for each of 21 cycles'
    sets and 7.6-7.9 for the mean and median, where the truth's own set gives 2.98), and a
    what-if on them finds none at any stiffness (docs/model.md, 5.7). Changing the ten
    parameters finds one: by up to 8-32 % on the AFO sessions measured, more where the
    stiffness is far from one the set walks at (5.7 lists the changes).

    Method: a ``seed_state`` that is periodic with the reference is returned as it is;
    otherwise first the state-only :func:`fast_search` with the reference (warm from
    ``seed_state`` when given); when that is periodic, the reference is returned unchanged.
    Otherwise CMA-ES over the state (the fast search's foot-pitch coordinates) and the ten
    parameters together, u_i = log(p_i / p_ref,i) / :data:`ADAPT_SCALE` (a parameter whose
    reference is 0 stays 0), ranking each candidate by
    max(E - :data:`ADAPT_TARGET_E`, 0) + :data:`ADAPT_CHANGE_WEIGHT` |u|^2: first periodic,
    then the smallest change. One kernel batch per generation with one parameter vector per
    candidate. Deterministic (a fixed CMA-ES seed).

    ``targets`` (a subset of :data:`TARGET_SCALES`, e.g. a session's medians from the AFO
    shank's IMU): the periodic gait must also show them, each missed tolerance costing
    :data:`TARGET_WEIGHT` in the ranking and E above the target :data:`TARGET_E_WEIGHT` per
    unit; the reference is then searched even when periodic, and the result reports the
    residuals (the gait's value minus the target)."""
    import cma

    options = options or ModelOptions()
    if targets is not None:
        unknown = sorted(set(targets) - set(TARGET_SCALES))
        if unknown:
            raise ValueError(f"unknown target(s) {', '.join(unknown)}; allowed: "
                             + ", ".join(TARGET_SCALES))
        if afo_side not in ("left", "right"):
            raise ValueError("targets need an AFO side (left or right)")
    names = [n for n in TARGET_SCALES if targets is not None and n in targets]
    e_weight = TARGET_E_WEIGHT if names else 1.0
    columns = [list(TARGET_SCALES).index(n) for n in names]
    wanted = np.array([targets[n] for n in names]) if targets else np.zeros(0)
    scales = np.array([TARGET_SCALES[n] for n in names])

    def mismatch(RES: np.ndarray) -> np.ndarray:
        if not names:
            return np.zeros(len(RES))
        f = afo_features(RES, afo_side, start_side)[:, columns]
        m = np.sum(((f - wanted) / scales) ** 2, axis=1)
        return np.where(np.isfinite(m), m, INCOMPLETE_PENALTY)

    P0 = parameter_vector(anthropometry, reference, k_afo_nm_per_deg=k_afo_nm_per_deg,
                          afo_side=afo_side, options=options)
    seeds = None if seed_state is None else np.asarray(seed_state, float).reshape(1, 6)
    if seeds is not None and not names:
        # a seed that is already periodic here is that gait (the calibrated patient's at their
        # own stiffness, say): kept, rather than another periodic state of lower E
        e_seed = float(batch_errors(P0, anthropometry, seeds, start_side)[0][0])
        if e_seed <= PERIODIC_E_MAX:
            kept = SearchResult(seeds[0].copy(), e_seed, "seed", 1,
                                _to_initial(anthropometry, seeds[0], start_side), True)
            return AdaptedSearchResult(reference, reference, kept)
    # the state-only search at the model's step (coarse_share=0): a reference without a
    # periodic gait, the usual case here, would make the two-step search run both searches
    first = seeded_search(anthropometry, reference, seed_state=seeds,
                          k_afo_nm_per_deg=k_afo_nm_per_deg, afo_side=afo_side,
                          start_side=start_side, options=options, coarse_share=0.0)
    progress(0.3, "state search")
    if not math.isfinite(first.global_error) or (first.periodic and not names):
        return AdaptedSearchResult(reference, reference, first)

    from app.model import dynamics as d
    from app.model.parameters import LUMPED_NAMES, LUMPED_RANGE

    slots = d.P_K + np.arange(len(LUMPED_NAMES))
    p_ref = np.array([reference.to_dict()[n] for n in LUMPED_NAMES])
    unit = np.where(p_ref > 0, P0[slots] / np.where(p_ref > 0, p_ref, 1.0), 0.0)
    lo_p, hi_p = LUMPED_RANGE

    def params_of(U: np.ndarray) -> np.ndarray:
        return np.clip(p_ref * np.exp(U * ADAPT_SCALE), lo_p, hi_p)

    _, scale, box_lo, box_hi, z_lo, z_hi = _search_frame(anthropometry, options)
    lo = np.concatenate([z_lo, np.full(len(slots), -ADAPT_MAX_UNITS)])
    hi = np.concatenate([z_hi, np.full(len(slots), ADAPT_MAX_UNITS)])
    z0 = np.concatenate([foot_pitch_coordinates(anthropometry, first.reduced)[0] / scale,
                         np.zeros(len(slots))])
    z0 = np.clip(z0, lo + 1e-9, hi - 1e-9)
    rng = np.random.RandomState(1)
    es = cma.CMAEvolutionStrategy(z0.tolist(), 0.5, {
        "bounds": [lo.tolist(), hi.tolist()], "seed": np.nan, "randn": rng.randn,
        "popsize": ADAPT_POPSIZE, "maxfevals": max_evaluations, "verbose": -9,
        "tolfun": 1e-6, "tolx": 1e-6})
    # the start (the reference and the state search's best) is the one to beat
    _, RES0, _, _ = batch_errors(P0, anthropometry, first.reduced[None, :], start_side)
    best_rank = float(e_weight * max(first.global_error - ADAPT_TARGET_E, 0.0)
                      + TARGET_WEIGHT * mismatch(RES0)[0])
    best_z, best_x, best_e, best_res = z0, first.reduced.copy(), first.global_error, RES0[0]
    used = 0
    while not es.stop() and used + ADAPT_POPSIZE <= max_evaluations:
        Z = np.asarray(es.ask())
        X, inside = reduced_from_foot_pitch(anthropometry, Z[:, :6] * scale)
        inside &= np.all(np.greater_equal(X, box_lo) & np.less_equal(X, box_hi), axis=1)
        U = Z[:, 6:]
        e = np.full(len(Z), np.inf)
        miss = np.zeros(len(Z))
        RES = np.full((len(Z), K.NRES), np.nan)
        if inside.any():
            Ps = np.repeat(P0[None, :], int(inside.sum()), axis=0)
            Ps[:, slots] = params_of(U[inside]) * unit
            e[inside], RES[inside], _, _ = batch_errors(Ps, anthropometry, X[inside],
                                                        start_side)
            miss[inside] = mismatch(RES[inside])
        rank = np.where(np.isfinite(e), e_weight * np.maximum(e - ADAPT_TARGET_E, 0.0)
                        + ADAPT_CHANGE_WEIGHT * np.sum(U**2, axis=1) + TARGET_WEIGHT * miss,
                        INCOMPLETE_PENALTY)
        es.tell(list(Z), rank.tolist())
        used += len(Z)
        j = int(np.argmin(rank))
        if np.isfinite(e[j]) and rank[j] < best_rank:  # a complete cycle, better ranked
            best_rank, best_e = float(rank[j]), float(e[j])
            best_z, best_x, best_res = Z[j].copy(), X[j].copy(), RES[j].copy()
        progress(0.3 + 0.7 * used / max_evaluations, "parameter adaptation")
    if not names and not best_e < first.global_error and not best_e <= PERIODIC_E_MAX:
        return AdaptedSearchResult(reference, reference, first)  # the change did not help
    best_p = params_of(best_z[6:])
    adapted = LumpedParameters.from_dict(
        dict(zip(LUMPED_NAMES, (float(v) for v in best_p), strict=True)))
    found = SearchResult(best_x, best_e, "adapted", first.evaluations + used,
                         _to_initial(anthropometry, best_x, start_side),
                         best_e <= PERIODIC_E_MAX)
    residuals = None
    if names:  # the best candidate's own kernel row
        f = afo_features(best_res[None, :], afo_side, start_side)[0, columns]
        residuals = {n: float(v - w) for n, v, w in zip(names, f, wanted, strict=True)}
    return AdaptedSearchResult(adapted, reference, found,
                               dict(targets) if targets else None, residuals)
