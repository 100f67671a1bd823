"""Inverse mode of the PPCLMP model (seed Chapter 3, Section 3.2.3): one gait cycle's initial
conditions and lumped muscle parameters from the IMU on the AFO shank.

The problem, per cycle (Fig. 3-3)
---------------------------------
Variables, Eq. 3-15 (degrees and deg/s at the interface, the lumped parameters in the unit of
:class:`app.model.parameters.LumpedParameters`)::

    x = (theta_11(t0), theta_13(t0), thetadot_11(t0), thetadot_13(t0),
         k_112, k_122, r_132, k_113, k_123, k_212, k_222, r_232, k_213, k_223)

where side "1" is the impaired (AFO, IMU) side and side "2" the unimpaired side, exactly as in
the seed's Table 3-1 (see :func:`seed_side_to_model` for how that maps onto the interface's
side 1 = left, 2 = right). The cycle starts at the AFO side's toe-off t0 (Fig. 3-4), runs its
swing to heel strike t1, then double stance (AFO leg in front), single stance on the AFO leg,
double stance (AFO leg behind) to the next AFO toe-off t2 (the model's event t4).

Initial geometry (Eq. 3-4..3-10, corrected as ``docs/model.md`` says): the measured shank pitch
at t0 fixes the AFO knee, ``theta_12 = theta(t0) + theta_11`` (Eq. 3-7) and
``thetadot_12 = thetadot(t0) + thetadot_11`` (Eq. 3-8); the front leg is straight with its foot
flat (Eq. 3-4..3-6) and its hip angle follows from the closed chain (Eq. 3-9/3-10 with the
thigh term's sign corrected and the extra ``-L4`` dropped); that construction belongs to
``app.model.state.initial_state_from_shank_pitch``. The pitch constraints at t0 are therefore
met by construction.

Constraints (all residuals are *model minus measurement*, signed):

- Eq. 3-16: swing time ``t_SWP - t_SW``; Eq. 3-17: stance time
  ``t_DS1P + t_SSP + t_DS2P - t_ST``. The seed writes equalities; numerically they are met
  within ``time_tolerance_s`` (default 5 ms, half the 100 Hz IMU sample interval).
- Eq. 3-18..3-21: shank pitch angle and rate at t1 and t2 within ``eps_1 = 1 deg`` and
  ``eps_2 = 10 deg/s``. The seed nests an absolute value inside (``||theta_12 - theta_11| -
  theta|``), which only served to reconcile its two sign conventions (Table 3-2 vs 3-5) and
  would accept a mirrored pitch; here both sides use the interface convention (Eq. 3-7,
  positive when the shank's top leans forward) and the difference is signed.

Bounds: Table 3-2 in the interface sign convention (hip flexion, knee flexion and ankle
dorsiflexion positive). Table 3-2's ranges of the *measured* pitch, (-75, -25) deg and
(-170, 0) deg/s, are printed with the opposite sign to Table 3-5 (+43..+67 deg at t0); they are
not variables here (the measurement fixes them) and are only used, sign-flipped, as a
plausibility check of the measurement (:data:`MEASURED_PITCH_RANGE_DEG`). The ankle entries of
Table 3-2 (theta_13 in (-45, 0), thetadot_13 in (100, 450)) already read as dorsiflexion
positive: the ankle is plantarflexed at toe-off and dorsiflexing (Table 2-4); Table 3-6 prints
them with the opposite sign.

Objective: Eq. 3-14 sums ``integral T dt`` over the joints, an angular impulse (N m s), while
Fig. 3-9 reports joules. The objective here is the model's ``energy_j`` gait output, the
positive mechanical work of the joint torques over the cycle, ``sum_joints integral
max(0, T * thetadot) dt`` (``docs/model.md``): the same torques as Eq. 3-14, weighted by the joint
angular velocity, so that it is an energy.

Method (the seed enumerated the Table 3-2 grid, ~10^19 points; this scales)
----------------------------------------------------------------------------
1. Global stage: a seeded, scrambled Sobol/Latin-hypercube batch of candidates in the box, plus
   the warm-start solution(s), run through the model in one batch; candidates are ranked by
   their scaled constraint violation.
2. Feasibility stage: bounded least squares (trust-region reflective) on the scaled residual
   vector from the best few candidates, stopping as soon as every constraint is inside its
   tolerance.
3. Energy stage: SLSQP on the energy with the tolerance band of every constraint as inequality
   constraints, started from the feasible point; its result is kept only if it is still
   feasible and has lower energy.

Everything is deterministic for a given ``seed`` (no wall-clock or thread-order dependence).
A cycle whose constraints cannot be met is returned with ``feasible = False``, its best
(least-violation) point and residuals; it is never an exception.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import qmc

from app.errors import InputError
from app.model import kernel as _kernel

VARIABLE_NAMES: tuple[str, ...] = (
    "theta_11_deg",
    "theta_13_deg",
    "thetadot_11_deg_s",
    "thetadot_13_deg_s",
    "k_112",
    "k_122",
    "r_132",
    "k_113",
    "k_123",
    "k_212",
    "k_222",
    "r_232",
    "k_213",
    "k_223",
)
"""Eq. 3-15, in order; side 1 = impaired (AFO) side as in the seed."""

N_INITIAL = 4
LUMPED_NAMES: tuple[str, ...] = VARIABLE_NAMES[N_INITIAL:]

RESIDUAL_NAMES: tuple[str, ...] = (
    "swing_time_s",
    "stance_time_s",
    "shank_pitch_t1_deg",
    "shank_pitch_rate_t1_deg_s",
    "shank_pitch_t2_deg",
    "shank_pitch_rate_t2_deg_s",
)
"""Eq. 3-16, 3-17, 3-18, 3-19, 3-20, 3-21 (model minus measurement)."""

MEASURED_PITCH_RANGE_DEG: tuple[float, float] = (25.0, 75.0)
"""Table 3-2's theta(t0) range (-75, -25) deg in the Eq. 3-7 sign convention."""


@dataclass(frozen=True)
class SearchBox:
    """Lower and upper bounds of every variable of Eq. 3-15 (Table 3-2, interface signs)."""

    lower: tuple[float, ...]
    upper: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.lower) != len(VARIABLE_NAMES) or len(self.upper) != len(VARIABLE_NAMES):
            raise InputError(f"a search box needs {len(VARIABLE_NAMES)} bounds", field="bounds")
        for name, lo, hi in zip(VARIABLE_NAMES, self.lower, self.upper, strict=True):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise InputError(f"bounds ({lo}, {hi}) are not an interval", field=name)

    @property
    def lower_array(self) -> np.ndarray:
        return np.asarray(self.lower, dtype=float)

    @property
    def upper_array(self) -> np.ndarray:
        return np.asarray(self.upper, dtype=float)

    def to_unit(self, x: np.ndarray) -> np.ndarray:
        """Map variables onto [0, 1] per coordinate (the optimisers work there)."""
        return (x - self.lower_array) / (self.upper_array - self.lower_array)

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_unit`."""
        return self.lower_array + np.clip(u, 0.0, 1.0) * (self.upper_array - self.lower_array)

    def contains(self, x: Sequence[float]) -> bool:
        arr = np.asarray(x, dtype=float)
        return bool(np.all(arr >= self.lower_array) and np.all(arr <= self.upper_array))

    def to_dict(self) -> dict[str, list[float]]:
        rows = zip(VARIABLE_NAMES, self.lower, self.upper, strict=True)
        return {n: [lo, hi] for n, lo, hi in rows}

    def replaced(self, **bounds: tuple[float, float]) -> SearchBox:
        """A copy with some variables' bounds replaced, e.g. ``thetadot_11_deg_s=(40, 200)``."""
        lower, upper = list(self.lower), list(self.upper)
        for name, (lo, hi) in bounds.items():
            if name not in VARIABLE_NAMES:
                raise InputError(f"unknown variable; expected one of {VARIABLE_NAMES}", field=name)
            i = VARIABLE_NAMES.index(name)
            lower[i], upper[i] = float(lo), float(hi)
        return SearchBox(tuple(lower), tuple(upper))


def _table_3_2_box() -> SearchBox:
    k2, k3, r = (1.0, 20.0), (1.0, 40.0), (0.1, 3.0)
    rows = {
        "theta_11_deg": (-30.0, -5.0),
        "theta_13_deg": (-45.0, 0.0),
        "thetadot_11_deg_s": (100.0, 150.0),
        "thetadot_13_deg_s": (100.0, 450.0),
        "k_112": k2,
        "k_122": k2,
        "r_132": r,
        "k_113": k3,
        "k_123": k3,
        "k_212": k2,
        "k_222": k2,
        "r_232": r,
        "k_213": k3,
        "k_223": k3,
    }
    return SearchBox(
        tuple(rows[n][0] for n in VARIABLE_NAMES), tuple(rows[n][1] for n in VARIABLE_NAMES)
    )


TABLE_3_2_BOX: SearchBox = _table_3_2_box()
"""Table 3-2's enumeration ranges (start, stop) as bounds, in the interface sign convention."""

MODEL_BOX: SearchBox = TABLE_3_2_BOX.replaced(
    theta_11_deg=(-50.0, 0.0),
    theta_13_deg=(-45.0, 30.0),
    thetadot_11_deg_s=(-100.0, 400.0),
    thetadot_13_deg_s=(-300.0, 450.0),
    k_112=(1.0, 200.0),
    k_122=(1.0, 40.0),
    k_212=(1.0, 200.0),
    k_222=(1.0, 40.0),
)
"""The default box: Table 3-2 widened where the consistent model's gaits lie outside it
(docs/inverse.md, "Bounds"): the back ankle at toe-off reaches +20 deg dorsiflexion with rates
near 0 (the geometry of Eq. 2-16*/3-9 with the model's foot), the back hip reaches -36 deg at
200 deg/s, and the model's calibrated double-stance hip default (k_i12 = 140 N m/rad,
``app.model.parameters.CALIBRATED_K_I12``) is seven times Table 3-2's upper bound of 20 (the
box stops at 200, the model's accepted maximum ``LUMPED_RANGE``)."""


@dataclass(frozen=True)
class CycleTargets:
    """What the IMU measured for one cycle (Eq. 3-2, 3-3, Fig. 3-2), interface convention.

    ``shank_pitch_deg`` and ``shank_pitch_rate_deg_s`` hold the values at (t0, t1, t2) =
    (toe-off, heel strike, next toe-off) of the AFO side; pitch = knee - hip (Eq. 3-7).
    """

    swing_time_s: float
    stance_time_s: float
    shank_pitch_deg: tuple[float, float, float]
    shank_pitch_rate_deg_s: tuple[float, float, float]
    index: int = 0

    def __post_init__(self) -> None:
        for name in ("swing_time_s", "stance_time_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.05 <= value <= 3.0):
                raise InputError(f"{value} s is outside 0.05..3 s", field=name)
        for name in ("shank_pitch_deg", "shank_pitch_rate_deg_s"):
            values = getattr(self, name)
            if len(values) != 3 or not all(math.isfinite(v) for v in values):
                raise InputError("needs three finite values (t0, t1, t2)", field=name)
        if not all(abs(v) <= 120.0 for v in self.shank_pitch_deg):
            raise InputError("shank pitch beyond +/-120 deg", field="shank_pitch_deg")
        if not all(abs(v) <= 2000.0 for v in self.shank_pitch_rate_deg_s):
            raise InputError(
                "shank pitch rate beyond +/-2000 deg/s", field="shank_pitch_rate_deg_s"
            )

    @classmethod
    def from_mapping(cls, cycle: Mapping[str, Any]) -> CycleTargets:
        """From ``CycleConstraints.to_dict()`` (``app.imu``) or any mapping with its keys."""
        missing = [
            k
            for k in ("swing_time_s", "stance_time_s", "shank_pitch_deg", "shank_pitch_rate_deg_s")
            if k not in cycle
        ]
        if missing:
            raise InputError(f"cycle constraints lack {missing}", field=missing[0])
        try:
            return cls(
                swing_time_s=float(cycle["swing_time_s"]),
                stance_time_s=float(cycle["stance_time_s"]),
                shank_pitch_deg=tuple(float(v) for v in cycle["shank_pitch_deg"]),  # type: ignore[arg-type]
                shank_pitch_rate_deg_s=tuple(float(v) for v in cycle["shank_pitch_rate_deg_s"]),  # type: ignore[arg-type]
                index=int(cycle.get("index", 0)),
            )
        except (TypeError, ValueError) as exc:
            raise InputError(f"cycle constraints are not numbers: {exc}", field="cycle") from exc

    def measured(self) -> np.ndarray:
        """The six measured quantities in :data:`RESIDUAL_NAMES` order."""
        return np.array(
            [
                self.swing_time_s,
                self.stance_time_s,
                self.shank_pitch_deg[1],
                self.shank_pitch_rate_deg_s[1],
                self.shank_pitch_deg[2],
                self.shank_pitch_rate_deg_s[2],
            ]
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "swing_time_s": self.swing_time_s,
            "stance_time_s": self.stance_time_s,
            "shank_pitch_deg": list(self.shank_pitch_deg),
            "shank_pitch_rate_deg_s": list(self.shank_pitch_rate_deg_s),
        }


PRIOR_INITIAL_CONDITIONS: tuple[float, float, float, float] = (-30.0, -15.0, 180.0, -40.0)
"""theta_11, theta_13 (deg), thetadot_11, thetadot_13 (deg/s) of :func:`prior_vector`: the back
hip behind the vertical and flexing, the ankle plantarflexed (Table 2-4), near the model's
periodic state of the pilot (-36, -18 deg, 204, -58 deg/s)."""


def prior_vector() -> list[float]:
    """The Eq. 3-15 vector a session's anchor search starts from (besides its Sobol batch):
    :data:`PRIOR_INITIAL_CONDITIONS` and the model's default lumped parameters
    (``app.model.parameters.DEFAULT_LUMPED_PARAMETERS``: Table 2-2 with the calibrated k_i12,
    the same on both sides so the seed's and the model's side numbering agree)."""
    from app.model.parameters import DEFAULT_LUMPED_PARAMETERS

    defaults = DEFAULT_LUMPED_PARAMETERS.to_dict()
    return [*PRIOR_INITIAL_CONDITIONS, *(float(defaults[n]) for n in LUMPED_NAMES)]


def periodic_prior_vector(
    anthropometry: Any, *, k_afo_nm_per_deg: float, afo_side: str, model_options: Any = None
) -> list[float] | None:
    """The Eq. 3-15 vector of the model's own near-periodic gait for this body and AFO
    (``app.model.search.find_periodic_state`` with the default lumped parameters, the cycle
    starting at the AFO side's toe-off): its back hip/ankle angles and rates and the default
    parameters. None when the search finds no complete cycle. Costs one periodic-state search
    (about 20 s here), so a session runs it once, for its anchor."""
    from app.model.parameters import DEFAULT_LUMPED_PARAMETERS
    from app.model.search import find_periodic_state

    found = find_periodic_state(
        anthropometry,
        DEFAULT_LUMPED_PARAMETERS,
        k_afo_nm_per_deg=k_afo_nm_per_deg,
        afo_side=afo_side,
        start_side=afo_side,
        options=model_options,
    )
    if not math.isfinite(found.global_error):
        return None
    b = 0 if afo_side == "left" else 1
    th, thd = found.initial_state.theta_deg, found.initial_state.thetadot_deg_s
    defaults = DEFAULT_LUMPED_PARAMETERS.to_dict()
    return [th[3 * b], th[3 * b + 2], thd[3 * b], thd[3 * b + 2],
            *(float(defaults[n]) for n in LUMPED_NAMES)]


def anchor_options(options: InverseOptions | None = None) -> InverseOptions:
    """The larger search used for a session's anchor (no warm start yet): 512 Sobol
    candidates, 4 quasi-Newton starts of 25 iterations, a least-squares fallback, and no
    energy stage: the anchor is a warm start, best left near the middle of the session's
    feasible set rather than at its low-energy edge."""
    from dataclasses import replace

    opts = options or InverseOptions()
    return replace(
        opts,
        n_global=max(opts.n_global, 512),
        n_local_starts=max(opts.n_local_starts, 4),
        max_quasi_newton_iterations=max(opts.max_quasi_newton_iterations, 25),
        max_feasibility_evaluations=max(opts.max_feasibility_evaluations, 300),
        minimize_energy=False,
    )


def median_targets(targets: Sequence[CycleTargets]) -> CycleTargets:
    """The coordinate-wise median cycle of a session (the anchor a session is warm-started from)."""
    if not targets:
        raise InputError("no cycles to take the median of", field="cycles")
    pitch = np.median([t.shank_pitch_deg for t in targets], axis=0)
    rate = np.median([t.shank_pitch_rate_deg_s for t in targets], axis=0)
    return CycleTargets(
        swing_time_s=float(np.median([t.swing_time_s for t in targets])),
        stance_time_s=float(np.median([t.stance_time_s for t in targets])),
        shank_pitch_deg=(float(pitch[0]), float(pitch[1]), float(pitch[2])),
        shank_pitch_rate_deg_s=(float(rate[0]), float(rate[1]), float(rate[2])),
        index=-1,
    )


@dataclass(frozen=True)
class InverseOptions:
    """Tolerances and effort of :func:`solve_cycle`.

    ``angle_tolerance_deg`` is the seed's eps_1 and ``rate_tolerance_deg_s`` its eps_2
    (Section 3.2.3.3); ``time_tolerance_s`` is the numerical band of the equalities 3-16/3-17.
    """

    angle_tolerance_deg: float = 1.0
    rate_tolerance_deg_s: float = 10.0
    time_tolerance_s: float = 0.005
    n_global: int = 64
    """Scrambled Sobol candidates over the whole box."""
    n_neighbourhood: int = 32
    """Candidates drawn around each warm start (uniform in a cube of half-width
    ``neighbourhood_radius`` of the unit box)."""
    neighbourhood_radius: float = 0.08
    n_local_starts: int = 2
    max_quasi_newton_iterations: int = 20
    """Broyden iterations of the feasibility stage (one model run each)."""
    max_jacobian_refreshes: int = 2
    """Fresh finite-difference Jacobians (15 runs each) when the Broyden model stalls."""
    max_feasibility_evaluations: int = 0
    """Budget of the least-squares fallback (0 = none; each Jacobian costs 15 runs)."""
    max_energy_iterations: int = 6
    energy_step: float = 0.02
    """First step length of the energy descent, in the unit box (inf-norm)."""
    minimize_energy: bool = True
    box: SearchBox = MODEL_BOX
    fd_step: float = 1e-3
    """Finite-difference step in the unit box (0.1 % of each range)."""

    def tolerances(self) -> np.ndarray:
        """Tolerance of each residual, :data:`RESIDUAL_NAMES` order."""
        a, r, t = self.angle_tolerance_deg, self.rate_tolerance_deg_s, self.time_tolerance_s
        return np.array([t, t, a, r, a, r])

    def __post_init__(self) -> None:
        for name in ("angle_tolerance_deg", "rate_tolerance_deg_s", "time_tolerance_s"):
            if not getattr(self, name) > 0:
                raise InputError("tolerances must be positive", field=name)
        if self.n_local_starts < 1:
            raise InputError("the search needs at least one candidate", field="n_global")
        if self.n_global < 0 or self.n_neighbourhood < 0:
            raise InputError("candidate counts must be >= 0", field="n_global")


@dataclass(frozen=True)
class Evaluation:
    """What the forward model says about a batch of candidate variable vectors."""

    features: np.ndarray
    """(n, 6) model values of the measured quantities (:data:`RESIDUAL_NAMES` order); NaN rows
    where the cycle did not complete."""
    energy_j: np.ndarray
    """(n,) objective (positive joint work, J); NaN where the cycle did not complete."""
    complete: np.ndarray
    """(n,) bool."""


BatchEvaluator = Callable[[np.ndarray], Evaluation]
"""Maps an (n, 14) array of Eq. 3-15 vectors to an :class:`Evaluation`."""

INCOMPLETE_PENALTY = 1e3
"""Scaled residual assigned to every constraint of a cycle that does not complete."""


def scaled_residuals(
    features: np.ndarray, complete: np.ndarray, targets: CycleTargets, options: InverseOptions
) -> np.ndarray:
    """(n, 6) residuals divided by their tolerances; :data:`INCOMPLETE_PENALTY` where the
    model did not complete the cycle. ``|value| <= 1`` everywhere means feasible."""
    scaled = (np.atleast_2d(features) - targets.measured()) / options.tolerances()
    scaled = np.where(np.asarray(complete)[:, None], scaled, INCOMPLETE_PENALTY)
    return np.nan_to_num(scaled, nan=INCOMPLETE_PENALTY, posinf=INCOMPLETE_PENALTY,
                         neginf=-INCOMPLETE_PENALTY)


def violation(scaled: np.ndarray) -> np.ndarray:
    """Sum of squared excess over the tolerance bands, ``sum max(0, |s| - 1)^2``, per row; 0
    exactly when every constraint is met."""
    excess = np.maximum(np.abs(np.atleast_2d(scaled)) - 1.0, 0.0)
    return np.sum(excess**2, axis=1)


@dataclass
class InverseSolution:
    """One cycle's solution of the Chapter 3 problem, with how well it fits."""

    targets: CycleTargets
    variables: np.ndarray
    """Eq. 3-15 vector (interface units)."""
    feasible: bool
    residuals: np.ndarray
    """Model minus measurement, :data:`RESIDUAL_NAMES` order (NaN entries if incomplete)."""
    tolerances: np.ndarray
    energy_j: float | None
    complete: bool
    n_evaluations: int
    wall_time_s: float
    stage: str
    """Which stage produced the returned point: ``global``, ``feasibility`` or ``energy``."""
    message: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def variables_dict(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(VARIABLE_NAMES, self.variables, strict=True)}

    def lumped_dict(self) -> dict[str, float]:
        """The ten lumped parameters of Table 3-1, seed side numbering (1 = impaired)."""
        return {n: float(v) for n, v in zip(LUMPED_NAMES, self.variables[N_INITIAL:], strict=True)}

    def residuals_dict(self) -> dict[str, float | None]:
        return {
            n: (float(v) if math.isfinite(v) else None)
            for n, v in zip(RESIDUAL_NAMES, self.residuals, strict=True)
        }

    def tolerances_dict(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(RESIDUAL_NAMES, self.tolerances, strict=True)}


class _CountingEvaluator:
    """Wraps a batch evaluator: counts model runs and memoises the last points asked for."""

    def __init__(self, evaluate: BatchEvaluator) -> None:
        self._evaluate = evaluate
        self.n_evaluations = 0
        self._cache: dict[bytes, tuple[np.ndarray, float, bool]] = {}

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x = np.atleast_2d(np.asarray(x, dtype=float))
        keys = [row.tobytes() for row in x]
        todo = [i for i, k in enumerate(keys) if k not in self._cache]
        if todo:
            ev = self._evaluate(x[todo])
            self.n_evaluations += len(todo)
            for j, i in enumerate(todo):
                self._cache[keys[i]] = (ev.features[j], float(ev.energy_j[j]), bool(ev.complete[j]))
            if len(self._cache) > 4096:
                for k in list(self._cache)[:2048]:
                    del self._cache[k]
        feats = np.array([self._cache[k][0] for k in keys])
        energy = np.array([self._cache[k][1] for k in keys])
        complete = np.array([self._cache[k][2] for k in keys])
        return feats, energy, complete


def _global_candidates(box: SearchBox, n: int, seed: int) -> np.ndarray:
    """A seeded scrambled Sobol batch in the unit box (a Latin hypercube when n is not a power
    of two would waste points; Sobol with ``n`` rounded up to a power of two is truncated)."""
    sampler = qmc.Sobol(d=len(VARIABLE_NAMES), scramble=True, seed=seed)
    m = max(math.ceil(math.log2(max(n, 2))), 1)
    return sampler.random_base2(m)[:n]


def solve_cycle_with(
    evaluate: BatchEvaluator,
    targets: CycleTargets,
    *,
    seed: int = 0,
    warm_start: Sequence[Sequence[float]] | None = None,
    options: InverseOptions | None = None,
) -> InverseSolution:
    """Solve one cycle's problem (module docstring) with a given batch evaluator.

    ``warm_start`` holds Eq. 3-15 vectors (e.g. the previous cycle's or the session anchor's
    solution) that join the global batch. Deterministic for a given ``seed``.
    """
    opts = options or InverseOptions()
    box = opts.box
    tol = opts.tolerances()
    counter = _CountingEvaluator(evaluate)
    started = time.perf_counter()

    # 1. candidates in two tiers: the warm starts alone; if quasi-Newton from them does not
    # reach the bands, a cloud around each warm start and a Sobol batch over the whole box
    rng = np.random.default_rng(seed)
    warm_units = [
        box.to_unit(np.clip(np.asarray(w, dtype=float), box.lower_array, box.upper_array))
        for w in (warm_start or ())
    ]
    tiers: list[np.ndarray] = []
    if warm_units:
        tiers.append(np.vstack(warm_units))
    second = []
    for w_u in warm_units:
        if opts.n_neighbourhood:
            cloud = w_u + opts.neighbourhood_radius * rng.uniform(
                -1.0, 1.0, (opts.n_neighbourhood, len(VARIABLE_NAMES))
            )
            second.append(np.clip(cloud, 0.0, 1.0))
    if opts.n_global:
        second.append(_global_candidates(box, opts.n_global, seed))
    if second:
        tiers.append(np.vstack(second))
    if not tiers:
        raise InputError("no candidates: give a warm start or n_global > 0", field="n_global")

    best: tuple[float, float, np.ndarray] = (math.inf, math.inf, tiers[0][0])
    stage = "global"
    gradient_at: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    for u_all in tiers:
        feats, energy, complete = counter(box.from_unit(u_all))
        viol = violation(scaled_residuals(feats, complete, targets, opts))
        order = np.lexsort((np.nan_to_num(energy, nan=np.inf), viol))
        cand = (float(viol[order[0]]), float(np.nan_to_num(energy[order[0]], nan=np.inf)))
        if cand < best[:2]:
            best = (*cand, u_all[order[0]])
        # 2. feasibility stage: quasi-Newton from the best complete candidates
        starts = [u_all[i] for i in order if complete[i]][: opts.n_local_starts]
        for u0 in starts:
            if best[0] == 0.0:
                break
            found = _quasi_newton(counter, targets, opts, u0)
            if found is None:
                continue
            u_try, v, e0, jac = found
            if (v, e0) < best[:2]:
                best, stage, gradient_at = (v, e0, u_try), "feasibility", jac
        if best[0] == 0.0:
            break

    if best[0] > 0.0 and opts.max_feasibility_evaluations > 0:
        u_ls = _least_squares_feasibility(counter, targets, opts, best[2])
        if u_ls is not None:
            f, e, c = counter(box.from_unit(u_ls))
            v = float(violation(scaled_residuals(f, c, targets, opts))[0])
            e0 = float(np.nan_to_num(e[0], nan=np.inf))
            if (v, e0) < best[:2]:
                best, stage, gradient_at = (v, e0, u_ls), "feasibility", None

    # 3. energy stage: descent of the energy along the constraint manifold
    if opts.minimize_energy and best[0] == 0.0 and math.isfinite(best[1]):
        solution_u = _descend_energy(counter, targets, opts, best[2], gradient_at)
        if solution_u is not None:
            f, e, c = counter(box.from_unit(solution_u))
            v = float(violation(scaled_residuals(f, c, targets, opts))[0])
            if v == 0.0 and c[0] and float(e[0]) < best[1]:
                best, stage = (v, float(e[0]), solution_u), "energy"

    x_best = box.from_unit(best[2])
    f, e, c = counter(x_best)
    residuals = np.where(c[0], f[0] - targets.measured(), np.nan)
    feasible = bool(c[0]) and bool(np.all(np.abs(residuals) <= tol))
    return InverseSolution(
        targets=targets,
        variables=x_best,
        feasible=feasible,
        residuals=residuals,
        tolerances=tol,
        energy_j=float(e[0]) if c[0] and math.isfinite(float(e[0])) else None,
        complete=bool(c[0]),
        n_evaluations=counter.n_evaluations,
        wall_time_s=time.perf_counter() - started,
        stage=stage,
        message="constraints met" if feasible else _infeasibility_message(residuals, tol, c[0]),
    )


def _infeasibility_message(residuals: np.ndarray, tol: np.ndarray, complete: bool) -> str:
    if not complete:
        return "no candidate completed a gait cycle"
    worst = int(np.argmax(np.abs(residuals) / tol))
    return (
        f"constraints not met: worst {RESIDUAL_NAMES[worst]} residual "
        f"{residuals[worst]:+.3g} (tolerance {tol[worst]:.3g})"
    )


def _fd_jacobian(
    counter: _CountingEvaluator, targets: CycleTargets, opts: InverseOptions, u: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float] | None:
    """Forward-difference Jacobian of the scaled residuals and gradient of the energy at u
    (unit box), from one batch of ``n + 1`` model runs. Steps point into the box."""
    h = np.where(u + opts.fd_step <= 1.0, opts.fd_step, -opts.fd_step)
    pts = np.vstack([u, u + np.diag(h)])
    f, e, c = counter(opts.box.from_unit(pts))
    if not np.all(c):
        return None
    s = scaled_residuals(f, c, targets, opts)
    jac = (s[1:] - s[0]).T / h  # (6, n)
    grad = (e[1:] - e[0]) / h
    return s[0], jac, grad, u.copy(), float(e[0])


def _min_norm_step(jac: np.ndarray, r: np.ndarray, damping: float) -> np.ndarray:
    """The smallest step d with J d ~ -r (damped least norm: d = -J^T (J J^T + mu I)^-1 r);
    it moves only along the directions the constraints see and leaves the rest of the
    variables where the warm start put them."""
    jjt = jac @ jac.T
    mu = damping * max(float(np.trace(jjt)) / jjt.shape[0], 1e-12)
    return -jac.T @ np.linalg.solve(jjt + mu * np.eye(jjt.shape[0]), r)


def _quasi_newton(
    counter: _CountingEvaluator, targets: CycleTargets, opts: InverseOptions, u0: np.ndarray
) -> tuple[np.ndarray, float, float, tuple[np.ndarray, np.ndarray, np.ndarray]] | None:
    """Gauss-Newton least-norm steps towards the tolerance bands with Broyden updates of a
    finite-difference Jacobian taken once at the start (one model run per iteration).

    Returns ``(u, violation, energy, (jacobian, energy_gradient, where))`` of the best point
    or None when the start's neighbourhood does not complete.
    """
    fd = _fd_jacobian(counter, targets, opts, u0)
    if fd is None:
        return None
    r, jac, grad, where, energy = fd
    u = u0.copy()
    v = float(violation(r[None, :])[0])
    radius = 0.1
    refreshes = 0
    failures = 0
    for _ in range(opts.max_quasi_newton_iterations):
        if v == 0.0:
            break
        if failures >= 2 and refreshes < opts.max_jacobian_refreshes:
            # Broyden's secant model has gone stale: a fresh finite-difference Jacobian
            fd = _fd_jacobian(counter, targets, opts, u)
            if fd is None:
                break
            r, jac, grad, where, _ = fd
            refreshes += 1
            failures = 0
            radius = max(radius, 0.05)
        # aim at the middle of each band (0), not at its edge
        step = _min_norm_step(jac, r, damping=1e-3)
        norm = float(np.linalg.norm(step, ord=np.inf))
        if norm > radius:
            step *= radius / norm
        u_new = np.clip(u + step, 0.0, 1.0)
        d = u_new - u
        if not np.any(d):
            break
        f, e, c = counter(opts.box.from_unit(u_new))
        r_new = scaled_residuals(f, c, targets, opts)[0]
        if not c[0]:
            radius *= 0.5
            failures += 1
            continue
        jac = jac + np.outer((r_new - r) - jac @ d, d) / float(d @ d)  # Broyden
        v_new = float(violation(r_new[None, :])[0])
        if v_new < v or float(np.sum(r_new**2)) < float(np.sum(r**2)):
            u, r, v, energy = u_new, r_new, v_new, float(e[0])
            radius = min(radius * 1.5, 0.3)
            failures = 0
        else:
            radius *= 0.5
            failures += 1
        if radius < 1e-4:
            break
    return u, v, energy, (jac, grad, where)


def _least_squares_feasibility(
    counter: _CountingEvaluator, targets: CycleTargets, opts: InverseOptions, u0: np.ndarray
) -> np.ndarray | None:
    """Fallback: bounded least squares (trust-region reflective, forward differences) on the
    scaled residuals with the excess over each band weighted up."""

    def fun(u: np.ndarray) -> np.ndarray:
        f, _, c = counter(opts.box.from_unit(u))
        sc = scaled_residuals(f, c, targets, opts)[0]
        return sc * 0.5 + np.sign(sc) * np.maximum(np.abs(sc) - 1.0, 0.0) * 10.0

    try:
        res = least_squares(
            fun,
            u0,
            bounds=(0.0, 1.0),
            method="trf",
            diff_step=opts.fd_step,
            max_nfev=max(opts.max_feasibility_evaluations // (u0.size + 1), 2),
        )
    except (ValueError, np.linalg.LinAlgError):
        return None
    return np.clip(res.x, 0.0, 1.0)


def _descend_energy(
    counter: _CountingEvaluator,
    targets: CycleTargets,
    opts: InverseOptions,
    u0: np.ndarray,
    known: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
) -> np.ndarray | None:
    """A few projected-gradient steps that lower the energy while staying in the bands: the
    energy gradient projected onto the null space of the constraint Jacobian, plus the
    least-norm correction of the residuals (a reduced SQP step), each step accepted only if
    it is still feasible and lowers the energy. Gradients by forward differences at u0."""
    fd = _fd_jacobian(counter, targets, opts, u0)
    if fd is None:
        return None
    r, jac, grad, _, energy = fd
    if not np.all(np.isfinite(grad)):
        return None
    u = u0.copy()
    length = opts.energy_step
    for _ in range(opts.max_energy_iterations):
        pinv = jac.T @ np.linalg.solve(jac @ jac.T + 1e-9 * np.eye(jac.shape[0]), np.eye(6))
        null = np.eye(u.size) - pinv @ jac
        descent = -(null @ grad)
        norm = float(np.linalg.norm(descent, ord=np.inf))
        if norm == 0.0:
            break
        step = descent * (length / norm) - pinv @ (r * 0.5)
        u_new = np.clip(u + step, 0.0, 1.0)
        d = u_new - u
        f, e, c = counter(opts.box.from_unit(u_new))
        if not c[0]:
            length *= 0.5
            continue
        r_new = scaled_residuals(f, c, targets, opts)[0]
        jac = jac + np.outer((r_new - r) - jac @ d, d) / float(d @ d)
        feasible = float(violation(r_new[None, :])[0]) == 0.0
        if feasible and float(e[0]) < energy:
            u, r, energy = u_new, r_new, float(e[0])
            length *= 1.5
        else:
            length *= 0.5
        if length < 1e-4:
            break
    return u


# --------------------------------------------------------------------------------------------
# The forward model as a batch evaluator (compiled kernel, one parameter vector per candidate)
# --------------------------------------------------------------------------------------------

HS_RATE_MODES: tuple[str, ...] = ("post", "pre", "mean")
"""Which shank state at heel strike t1 is compared with the measurement: just after the
heel-strike impact, just before it, or their mean. The model's impact changes the joint rates
at t1; an IMU (and its filter) sees the jump smeared over a sample or two."""

N_FEATURE_EXTRA = 4  # pitch/rate at t1 before the impact, and after


def _heel_strike_pitch(res: np.ndarray, records: tuple[np.ndarray, ...], side: int) -> np.ndarray:
    """(pitch, rate) of the start leg's shank just before and just after its heel strike t1
    (rad, rad/s), from the kernel's step records: the last record of the swing, advanced to
    t1 with its rate, and the first record of the double stance (after the impact)."""
    out = np.full(N_FEATURE_EXTRA, np.nan)
    t1 = res[_kernel.R_T + 1]
    rt, rth, rthd, _, rph, _ = records
    n = min(int(res[_kernel.R_NREC]), rt.shape[0])
    if not np.isfinite(t1) or n == 0:
        return out
    phase = rph[:n]
    swing = np.flatnonzero(phase == 0)
    after = np.flatnonzero(phase == 1)
    knee, hip = 3 * side + 1, 3 * side
    if swing.size:
        k = swing[-1]
        rate = rthd[k, knee] - rthd[k, hip]
        out[0] = rth[k, knee] - rth[k, hip] + rate * (t1 - rt[k])
        out[1] = rate
    if after.size:
        k = after[0]
        out[2] = rth[k, knee] - rth[k, hip]
        out[3] = rthd[k, knee] - rthd[k, hip]
    return out


def seed_side_to_model(lumped_seed: Mapping[str, float], afo_side: str) -> dict[str, float]:
    """Table 3-1 numbering (side 1 = impaired/AFO side) -> ``app.model``'s (1 left, 2 right).

    With the AFO on the left the two coincide; on the right the sides swap.
    """
    if afo_side == "left":
        return {k: float(v) for k, v in lumped_seed.items()}
    swap = {"1": "2", "2": "1"}
    return {f"{k[:2]}{swap[k[2]]}{k[3:]}": float(v) for k, v in lumped_seed.items()}


def lumped_slots(
    anthropometry: Any, *, k_afo_nm_per_deg: float, afo_side: str, model_options: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the ten Eq. 3-15 lumped parameters go in the kernel's parameter vector P.

    Returns ``(P_base, slots, scale)`` such that ``P = P_base; P[slots] = x[4:] * scale`` equals
    ``app.model.params_vector.parameter_vector`` of those parameters (checked by a test), so a
    batch of candidates needs one ``parameter_vector`` call, not one per candidate. The slots
    are found by probing ``parameter_vector`` one parameter at a time, not hard-coded.
    """
    from app.model.parameters import LumpedParameters
    from app.model.params_vector import parameter_vector

    def vector(values: Mapping[str, float]) -> np.ndarray:
        model = seed_side_to_model(values, afo_side)
        return parameter_vector(
            anthropometry,
            LumpedParameters.from_dict(model),
            k_afo_nm_per_deg=k_afo_nm_per_deg,
            afo_side=afo_side,
            options=model_options,
        )

    ones = dict.fromkeys(LUMPED_NAMES, 1.0)
    base = vector(ones)
    slots, scale = [], []
    for name in LUMPED_NAMES:
        probe = vector({**ones, name: 2.0})
        changed = np.flatnonzero(probe != base)
        if changed.size != 1:
            raise RuntimeError(f"lumped parameter {name} does not map to one kernel slot")
        slots.append(int(changed[0]))
        scale.append(float(probe[changed[0]] - base[changed[0]]))
    return base, np.asarray(slots), np.asarray(scale)


@dataclass
class ModelEvaluator:
    """:data:`BatchEvaluator` backed by the compiled forward model (``app.model.kernel``).

    Each candidate (Eq. 3-15) becomes an initial state by
    ``app.model.state.initial_state_from_shank_pitch`` (Eq. 3-4..3-10 corrected, the measured
    t0 pitch and rate) and a parameter vector; all run in one parallel compiled call.
    A candidate whose initial geometry is infeasible (the front foot cannot reach the ground)
    counts as an incomplete cycle.
    """

    anthropometry: Any
    targets: CycleTargets
    k_afo_nm_per_deg: float
    afo_side: str
    model_options: Any = None
    hs_rate_mode: str = "post"

    def __post_init__(self) -> None:
        from app.model.cycle import validate_common
        from app.model.parameters import ModelOptions

        if self.afo_side not in ("left", "right"):
            raise InputError("must be 'left' or 'right'", field="afo_side")
        if self.hs_rate_mode not in HS_RATE_MODES:
            raise InputError(f"must be one of {HS_RATE_MODES}", field="hs_rate_mode")
        validate_common(self.k_afo_nm_per_deg, self.afo_side, self.afo_side)
        self.model_options = self.model_options or ModelOptions()
        self._side = 0 if self.afo_side == "left" else 1
        # step records up to a little past the first heel strike (the swing ends within
        # max_phase_time_s); the kernel stops recording, not integrating, when they are full
        nrec = int(1.2 * self.model_options.max_phase_time_s / self.model_options.dt_s) + 50
        self._records = (
            np.zeros(nrec),
            np.zeros((nrec, 6)),
            np.zeros((nrec, 6)),
            np.zeros((nrec, 2)),
            np.zeros(nrec, np.int64),
            np.zeros((nrec, 2)),
        )
        self._p_base, self._p_slots, self._p_scale = lumped_slots(
            self.anthropometry,
            k_afo_nm_per_deg=self.k_afo_nm_per_deg,
            afo_side=self.afo_side,
            model_options=self.model_options,
        )

    def lumped_parameters(self, x: Sequence[float]) -> Any:
        """The model's :class:`LumpedParameters` of one Eq. 3-15 vector."""
        from app.model.parameters import LumpedParameters

        seed = {n: float(v) for n, v in zip(LUMPED_NAMES, x[N_INITIAL:], strict=True)}
        return LumpedParameters.from_dict(seed_side_to_model(seed, self.afo_side))

    def initial_state(self, x: Sequence[float]) -> Any:
        """The model's six-joint :class:`InitialState` of one Eq. 3-15 vector (may raise
        :class:`InputError` when the geometry is infeasible)."""
        from app.model.state import initial_state_from_shank_pitch

        return initial_state_from_shank_pitch(
            self.anthropometry,
            shank_pitch_deg=self.targets.shank_pitch_deg[0],
            shank_pitch_rate_deg_s=self.targets.shank_pitch_rate_deg_s[0],
            back_hip_deg=float(x[0]),
            back_hip_rate_deg_s=float(x[2]),
            back_ankle_deg=float(x[1]),
            back_ankle_rate_deg_s=float(x[3]),
            back_side=self.afo_side,
        )

    def raw(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Kernel results (n, NRES), heel-strike pitch (n, 4: pre angle, pre rate, post angle,
        post rate; rad) and whether the initial geometry was feasible (n,)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        n = X.shape[0]
        TH = np.zeros((n, 6))
        THD = np.zeros((n, 6))
        Ps = np.repeat(self._p_base[None, :], n, axis=0)
        geometry_ok = np.ones(n, dtype=bool)
        for i in range(n):
            try:
                state = self.initial_state(X[i])
            except InputError:
                geometry_ok[i] = False
                continue
            TH[i] = np.radians(state.theta_deg)
            THD[i] = np.radians(state.thetadot_deg_s)
        Ps[:, self._p_slots] = X[:, N_INITIAL:] * self._p_scale
        RES = np.zeros((n, _kernel.NRES))
        HS = np.full((n, N_FEATURE_EXTRA), np.nan)
        rec = self._records
        side = self._side
        for i in np.flatnonzero(geometry_ok):
            _kernel.run_cycle(Ps[i], TH[i], THD[i], side, *rec, RES[i])
            HS[i] = _heel_strike_pitch(RES[i], rec, side)
        return RES, HS, geometry_ok

    def __call__(self, X: np.ndarray) -> Evaluation:
        K = _kernel
        RES, HS, geometry_ok = self.raw(X)
        s = self._side
        complete = geometry_ok & (RES[:, K.R_STATUS] == 1.0)
        t = RES[:, K.R_T : K.R_T + 5]
        th_end = RES[:, K.R_TH_END : K.R_TH_END + 6]
        thd_end = RES[:, K.R_THD_END : K.R_THD_END + 6]
        if self.hs_rate_mode == "post":
            p1, r1 = HS[:, 2], HS[:, 3]
        elif self.hs_rate_mode == "pre":
            p1, r1 = HS[:, 0], HS[:, 1]
        else:
            p1, r1 = 0.5 * (HS[:, 0] + HS[:, 2]), 0.5 * (HS[:, 1] + HS[:, 3])
        features = np.column_stack(
            [
                t[:, 1] - t[:, 0],
                t[:, 4] - t[:, 1],
                np.degrees(p1),
                np.degrees(r1),
                np.degrees(th_end[:, 3 * s + 1] - th_end[:, 3 * s]),
                np.degrees(thd_end[:, 3 * s + 1] - thd_end[:, 3 * s]),
            ]
        )
        features[~complete] = np.nan
        energy = np.where(complete, RES[:, K.R_WORK], np.nan)
        return Evaluation(features=features, energy_j=energy, complete=complete)


def solve_cycle(
    targets: CycleTargets,
    anthropometry: Any,
    *,
    k_afo_nm_per_deg: float,
    afo_side: str,
    seed: int = 0,
    warm_start: Sequence[Sequence[float]] | None = None,
    options: InverseOptions | None = None,
    model_options: Any = None,
) -> InverseSolution:
    """Solve one cycle's Chapter 3 problem on the forward model (module docstring).

    ``targets``: what the IMU measured (:class:`CycleTargets`); ``afo_side``: the AFO/IMU
    side, whose toe-off starts the cycle. Never raises for an infeasible cycle: see
    :attr:`InverseSolution.feasible` and :attr:`InverseSolution.residuals`.
    """
    evaluator = ModelEvaluator(
        anthropometry,
        targets,
        k_afo_nm_per_deg=k_afo_nm_per_deg,
        afo_side=afo_side,
        model_options=model_options,
    )
    solution = solve_cycle_with(
        evaluator, targets, seed=seed, warm_start=warm_start, options=options
    )
    solution.extra["model_lumped_parameters"] = evaluator.lumped_parameters(
        solution.variables
    ).to_dict()
    solution.extra["afo_side"] = afo_side
    solution.extra["k_afo_nm_per_deg"] = k_afo_nm_per_deg
    solution.extra["model_options"] = evaluator.model_options
    return solution


def simulate_solution(
    solution: InverseSolution,
    anthropometry: Any,
    *,
    k_afo_nm_per_deg: float,
    afo_side: str,
    output_dt_s: float = 0.005,
    model_options: Any = None,
) -> Any:
    """The forward pass of a solved cycle (``app.model.cycle.run_forward``): its gait outputs
    and trajectory, a :class:`~app.model.cycle.SimulationResult`; ``None`` when the solution's
    initial geometry is infeasible (only possible for a cycle where no candidate was)."""
    from app.model.cycle import run_forward

    evaluator = ModelEvaluator(
        anthropometry,
        solution.targets,
        k_afo_nm_per_deg=k_afo_nm_per_deg,
        afo_side=afo_side,
        model_options=model_options or solution.extra.get("model_options"),
    )
    params = evaluator.lumped_parameters(solution.variables)
    try:
        init = evaluator.initial_state(solution.variables)
    except InputError:
        return None
    return run_forward(
        anthropometry,
        params,
        init,
        k_afo_nm_per_deg=k_afo_nm_per_deg,
        afo_side=afo_side,
        output_dt_s=output_dt_s,
        options=evaluator.model_options,
    )
