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
- Departures from the seed, when measured (:data:`CONTRALATERAL_RESIDUAL_NAMES`): the AFO leg's
  last double stance from the other leg's heel strike t3 (the AFO shank sees its impact), the
  AFO shank's pitch at t3, and (for the session's anchors, :attr:`InverseOptions.mid_support`)
  the AFO shank's pitch halfway between t1 and t3.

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
The model's cycle outputs are smooth but very stiff in the variables (the last double
stance, and with it the stance time, changes by 25-100 ms per 0.1 % of a range near the
edge of the complete-cycle region), so a cycle is solved as a small correction of a solved
neighbour rather than searched for:

1. Warm starts (:class:`WarmStart`): the session's anchors (``app.analysis.session
   .solve_anchor``: the median cycle and the medians of its stance-time quartile groups), each
   with the t0 pitch and rate it was solved at, its model features and their derivatives.
   The nearest (:func:`_nearest_first`, the linear prediction of the cycle's residuals) is
   tried first.
2. Continuation (:func:`_continue`): the homotopy from the warm start's t0 pitch/rate and
   features to the cycle's, lam = 0..1, the whole way at once and halving the step when the
   corrector fails; a tangent predictor from the shipped derivatives, then the secant; the
   corrector (:func:`_correct`) is Gauss-Newton on the six scaled residuals with least-norm
   steps (the eight unobserved directions stay where the warm start put them), an inf-norm
   trust region, Broyden rank-one updates after every run and a fresh finite-difference
   Jacobian (one batch of 15 runs) only after two failed steps.
3. Fallback, only when no warm start reaches feasibility: a seeded Sobol batch of initial
   conditions at the nearest warm start's parameters plus one over the whole box, at the
   cycle's own t0, and a continuation in the targets from the best complete candidates.
4. Energy stage: at most ``max_energy_iterations`` reduced-SQP steps (energy gradient projected
   on the constraints' null space, Broyden-updated along the path), each kept only if still
   feasible and lower in energy; it stops after two failures (the descent has stalled).

The answer is the best point evaluated at the cycle's own t0: feasible with the lowest energy,
else the least violation.

Everything is deterministic for a given ``seed`` (no wall-clock or thread-order dependence).
A cycle whose constraints cannot be met is returned with ``feasible = False``, its best
(least-violation) point and residuals; it is never an exception.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol, TypeGuard, cast

import numpy as np
from scipy.optimize import lsq_linear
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

CONTRALATERAL_RESIDUAL_NAMES: tuple[str, ...] = (
    "double_stance_2_s",
    "shank_pitch_contralateral_hs_deg",
    "shank_pitch_mid_support_deg",
)
"""The optional constraints at the other leg's heel strike (departures from the seed; seen by
the AFO shank's IMU as an impact, ``app.imu.contralateral``): the seventh, the AFO leg's last
double stance, from that heel strike to the AFO leg's next toe-off (model t4 - t3 minus the
measurement); the eighth, the AFO shank's pitch at that heel strike (the AFO leg is the
straight stance leg then, so its pitch and the closed chain fix the other leg's step: about
0.03 m per degree, docs/inverse.md "Contralateral heel strike"); the ninth, the AFO shank's
pitch part of the way (in time, :data:`MID_SUPPORT_FRACTION`) from the AFO heel strike to that
heel strike, where the AFO leg is while the other leg pushes off and swings (docs/inverse.md
"The ninth constraint"). Present only when the cycle's targets carry them
(:attr:`CycleTargets.double_stance_2_s`, :attr:`CycleTargets.shank_pitch_contralateral_hs_deg`,
:attr:`CycleTargets.shank_pitch_mid_support_deg`)."""

ALL_RESIDUAL_NAMES: tuple[str, ...] = RESIDUAL_NAMES + CONTRALATERAL_RESIDUAL_NAMES
"""Every residual a cycle may have, in order; a cycle has the first 6, 7, 8 or all 9."""

MID_SUPPORT_FRACTION: float = 0.5
"""Where between the AFO heel strike t1 (0) and the other leg's heel strike t3 (1) the ninth
constraint reads the AFO shank's pitch: the same fraction of the IMU's events
(``app.imu.contralateral``) and of the model's own."""


PRE_TOE_OFF_S: float | None = 0.04
"""How long before the detected next toe-off the IMU pipeline also reads the shank's pitch and
rate (:attr:`CycleTargets.pre_toe_off_s`, used as the t2 constraints with
``InverseOptions.toe_off_reading="before_toe_off"``); None: not read. 40 ms: beyond the
detector's typical toe-off error (+/-6 ms on the synthetic sessions) and the filters'
smoothing of the toe-off's acceleration step, inside every synthetic session's last double
stance (at least 67 ms)."""


def mid_support_time_s(t_heel_strike_s: float, t_contralateral_heel_strike_s: float) -> float:
    """When the ninth constraint reads the pitch: :data:`MID_SUPPORT_FRACTION` of the way from
    the AFO heel strike to the other leg's (any common clock)."""
    return t_heel_strike_s + MID_SUPPORT_FRACTION * (
        t_contralateral_heel_strike_s - t_heel_strike_s)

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

    def similar_to(self, body: Any) -> SearchBox:
        """This box (the pilot's) for ``body`` by dynamic similarity, as
        ``ModelOptions.constants_scaling="similarity"`` scales the forward model: every bound
        times :func:`similarity_factors` (the pilot's box exactly). A body that is the pilot
        scaled then searches the pilot's box in its own units."""
        scale = similarity_factors(body)
        return SearchBox(tuple((self.lower_array * scale).tolist()),
                         tuple((self.upper_array * scale).tolist()))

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
200 deg/s, and the prior's double-stance hip (k_i12 = 140 N m/rad,
``app.model.parameters.PRIOR_LUMPED_PARAMETERS``) is seven times Table 3-2's upper bound of 20
(the box stops at 200, the forward defaults' value). These are the pilot's bounds: another
body searches them scaled by :meth:`SearchBox.similar_to` (``ModelEvaluator.search_box``)."""


@dataclass(frozen=True)
class CycleTargets:
    """What the IMU measured for one cycle (Eq. 3-2, 3-3, Fig. 3-2), interface convention.

    ``shank_pitch_deg`` and ``shank_pitch_rate_deg_s`` hold the values at (t0, t1, t2) =
    (toe-off, heel strike, next toe-off) of the AFO side; pitch = knee - hip (Eq. 3-7).
    """

    swing_time_s: float
    stance_time_s: float
    shank_pitch_deg: tuple[float, ...]  # three, at (t0, t1, t2): checked in __post_init__
    shank_pitch_rate_deg_s: tuple[float, ...]
    index: int = 0
    double_stance_2_s: float | None = None
    """Optional (not in the seed): the AFO leg's last double stance as the IMU measured it, from
    the other leg's heel strike to the AFO leg's next toe-off (``app.imu.contralateral``); when
    given it is a seventh constraint (:data:`CONTRALATERAL_RESIDUAL_NAMES`)."""
    shank_pitch_contralateral_hs_deg: float | None = None
    """Optional (not in the seed; needs :attr:`double_stance_2_s`): the AFO shank's pitch at the
    other leg's heel strike; when given it is an eighth constraint."""
    shank_pitch_mid_support_deg: float | None = None
    """Optional (not in the seed; needs :attr:`shank_pitch_contralateral_hs_deg`): the AFO
    shank's pitch at :data:`MID_SUPPORT_FRACTION` of the way from the AFO heel strike to the
    other leg's heel strike; when given it is a ninth constraint."""
    pre_toe_off_s: float | None = None
    """Optional (not in the seed): the t2 constraints (3-20, 3-21) read this long before the
    *detected* next toe-off, on the measured trace and on the model's at the same time after its
    heel strike (t1 + ``stance_time_s`` - this), instead of at the toe-off itself (the detector's
    toe-off timing error then enters the stance time alone; docs/inverse.md, "The next
    toe-off's readings"). Needs :attr:`shank_pitch_pre_toe_off_deg` and
    :attr:`shank_pitch_rate_pre_toe_off_deg_s`."""
    shank_pitch_pre_toe_off_deg: float | None = None
    shank_pitch_rate_pre_toe_off_deg_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("swing_time_s", "stance_time_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.05 <= value <= 3.0):
                raise InputError(f"{value} s is outside 0.05..3 s", field=name)
        ds2 = self.double_stance_2_s
        if ds2 is not None and not (math.isfinite(ds2) and 0.0 < ds2 < self.stance_time_s):
            raise InputError(f"{ds2} s is not inside the stance (0, {self.stance_time_s}) s",
                             field="double_stance_2_s")
        # each optional pitch needs the constraint before it (the eighth the seventh's heel
        # strike, the ninth the eighth)
        for name, needs, what in (
            ("shank_pitch_contralateral_hs_deg", ds2,
             "the pitch at the other leg's heel strike needs that heel strike's "
             "double_stance_2_s"),
            ("shank_pitch_mid_support_deg", self.shank_pitch_contralateral_hs_deg,
             "the pitch between the heel strikes needs the pitch at the other leg's heel "
             "strike (shank_pitch_contralateral_hs_deg)"),
        ):
            pitch = getattr(self, name)
            if pitch is None:
                continue
            if needs is None:
                raise InputError(what, field=name)
            if not (math.isfinite(pitch) and abs(pitch) <= 120.0):
                raise InputError(f"{pitch} deg is not a finite pitch within +/-120 deg",
                                 field=name)
        pre = (self.pre_toe_off_s, self.shank_pitch_pre_toe_off_deg,
               self.shank_pitch_rate_pre_toe_off_deg_s)
        if any(v is not None for v in pre):
            missing = [name for (name, _), v in zip(PRE_TOE_OFF_KEYS, pre, strict=True)
                       if v is None]
            if missing:
                raise InputError("the readings before the next toe-off need pre_toe_off_s, "
                                 "shank_pitch_pre_toe_off_deg and "
                                 "shank_pitch_rate_pre_toe_off_deg_s together",
                                 field=missing[0])
            tau, p_pre, r_pre = (float(v) for v in pre)  # type: ignore[arg-type]
            if not (math.isfinite(tau) and 0.0 <= tau < self.stance_time_s):
                raise InputError(f"{tau} s is not inside the stance [0, {self.stance_time_s}) s",
                                 field="pre_toe_off_s")
            if not (math.isfinite(p_pre) and abs(p_pre) <= 120.0):
                raise InputError(f"{p_pre} deg is not a finite pitch within +/-120 deg",
                                 field="shank_pitch_pre_toe_off_deg")
            if not (math.isfinite(r_pre) and abs(r_pre) <= 2000.0):
                raise InputError(f"{r_pre} deg/s is not a finite rate within +/-2000 deg/s",
                                 field="shank_pitch_rate_pre_toe_off_deg_s")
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

    def without_contralateral(self) -> CycleTargets:
        """The seed's six constraints of this cycle (the contralateral ones dropped)."""
        return replace(self, double_stance_2_s=None, shank_pitch_contralateral_hs_deg=None,
                       shank_pitch_mid_support_deg=None)

    def without_pre_toe_off(self) -> CycleTargets:
        """This cycle's constraints with the t2 readings at the detected toe-off (the seed's)."""
        return replace(self, pre_toe_off_s=None, shank_pitch_pre_toe_off_deg=None,
                       shank_pitch_rate_pre_toe_off_deg_s=None)

    def without_mid_support(self) -> CycleTargets:
        """This cycle's constraints without the ninth (the pitch between the heel strikes)."""
        return replace(self, shank_pitch_mid_support_deg=None)

    def relaxed(self) -> tuple[CycleTargets, ...]:
        """The problems to fall back on, in order, when this cycle's constraints cannot all be
        met: without the ninth (when it has one), then the seed's six (when it has the
        seventh); empty for the seed's six."""
        out = []
        if self.shank_pitch_mid_support_deg is not None:
            out.append(self.without_mid_support())
        if self.double_stance_2_s is not None:
            out.append(self.without_contralateral())
        return tuple(out)

    @property
    def residual_names(self) -> tuple[str, ...]:
        """The names of this cycle's residuals (:data:`RESIDUAL_NAMES`, plus the contralateral
        ones when measured)."""
        n = sum(v is not None for v in (self.double_stance_2_s,
                                        self.shank_pitch_contralateral_hs_deg,
                                        self.shank_pitch_mid_support_deg))
        return ALL_RESIDUAL_NAMES[: len(RESIDUAL_NAMES) + n]

    @classmethod
    def from_mapping(cls, cycle: Mapping[str, Any], *,
                     toe_off_reading: str = "at_toe_off") -> CycleTargets:
        """From ``CycleConstraints.to_dict()`` (``app.imu``) or any mapping with its keys; a
        ``double_stance_2_s`` number, or a ``contralateral`` mapping with ``t_heel_strike_s``
        (``app.analysis.session.prepare_session``: then ``t_next_toe_off_s`` minus it), gives
        the optional seventh constraint; a ``shank_pitch_contralateral_hs_deg`` number, or the
        ``contralateral`` mapping's ``shank_pitch_deg``, the eighth; a
        ``shank_pitch_mid_support_deg`` number, or the mapping's ``shank_pitch_mid_support_deg``,
        the ninth. With ``toe_off_reading="before_toe_off"`` (:attr:`InverseOptions.
        toe_off_reading`) a ``pre_toe_off`` mapping ``{dt_s, shank_pitch_deg,
        shank_pitch_rate_deg_s}`` (or the flat ``pre_toe_off_s``,
        ``shank_pitch_pre_toe_off_deg``, ``shank_pitch_rate_pre_toe_off_deg_s``) gives the t2
        readings before the detected toe-off; by default they are left out (the seed's t2)."""
        if toe_off_reading not in TOE_OFF_READINGS:
            raise InputError(f"must be one of {TOE_OFF_READINGS}", field="toe_off_reading")
        missing = [
            k
            for k in ("swing_time_s", "stance_time_s", "shank_pitch_deg", "shank_pitch_rate_deg_s")
            if k not in cycle
        ]
        if missing:
            raise InputError(f"cycle constraints lack {missing}", field=missing[0])
        ds2 = cycle.get("double_stance_2_s")
        given = cycle.get("contralateral")
        contra: Mapping[str, Any] = given if isinstance(given, Mapping) else {}
        contra_hs = contra.get("t_heel_strike_s")
        p3 = cycle.get("shank_pitch_contralateral_hs_deg")
        pm = cycle.get("shank_pitch_mid_support_deg")
        if p3 is None and contra_hs is not None:
            p3 = contra.get("shank_pitch_deg")
        if pm is None and contra_hs is not None:
            pm = contra.get("shank_pitch_mid_support_deg")
        pre: dict[str, Any] = {}
        if toe_off_reading == "before_toe_off":
            given_pre = cycle.get("pre_toe_off")
            if given_pre is not None and not isinstance(given_pre, Mapping):
                raise InputError("must be a mapping {dt_s, shank_pitch_deg, "
                                 "shank_pitch_rate_deg_s}", field="pre_toe_off")
            nested = dict(given_pre or {})
            for name, key in PRE_TOE_OFF_KEYS:
                pre[name] = cycle.get(name, nested.get(key))
        if ds2 is None and contra_hs is not None:
            if cycle.get("t_next_toe_off_s") is None:
                raise InputError("a contralateral heel strike needs t_next_toe_off_s",
                                 field="t_next_toe_off_s")
            try:
                ds2 = float(cycle["t_next_toe_off_s"]) - float(contra_hs)
            except (TypeError, ValueError) as exc:
                raise InputError(f"contralateral event is not a number: {exc}",
                                 field="contralateral") from exc
        try:
            return cls(
                swing_time_s=float(cycle["swing_time_s"]),
                stance_time_s=float(cycle["stance_time_s"]),
                shank_pitch_deg=tuple(float(v) for v in cycle["shank_pitch_deg"]),
                shank_pitch_rate_deg_s=tuple(float(v) for v in cycle["shank_pitch_rate_deg_s"]),
                index=int(cycle.get("index", 0)),
                double_stance_2_s=None if ds2 is None else float(ds2),
                shank_pitch_contralateral_hs_deg=None if p3 is None else float(p3),
                shank_pitch_mid_support_deg=None if pm is None else float(pm),
                **{k: (None if v is None else float(v)) for k, v in pre.items()},
            )
        except InputError:
            raise
        except (TypeError, ValueError) as exc:
            raise InputError(f"cycle constraints are not numbers: {exc}", field="cycle") from exc

    def measured(self) -> np.ndarray:
        """The measured quantities in :attr:`residual_names` order (6, 7 with the
        contralateral double stance, 8 with the pitch at the other leg's heel strike too, 9
        with the pitch between the heel strikes)."""
        values = [
            self.swing_time_s,
            self.stance_time_s,
            self.shank_pitch_deg[1],
            self.shank_pitch_rate_deg_s[1],
            self.shank_pitch_deg[2],
            self.shank_pitch_rate_deg_s[2],
        ]
        if self.pre_toe_off_s is not None:
            values[4] = float(self.shank_pitch_pre_toe_off_deg)  # type: ignore[arg-type]
            values[5] = float(self.shank_pitch_rate_pre_toe_off_deg_s)  # type: ignore[arg-type]
        if self.double_stance_2_s is not None:
            values.append(self.double_stance_2_s)
        if self.shank_pitch_contralateral_hs_deg is not None:
            values.append(self.shank_pitch_contralateral_hs_deg)
        if self.shank_pitch_mid_support_deg is not None:
            values.append(self.shank_pitch_mid_support_deg)
        return np.array(values)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "index": self.index,
            "swing_time_s": self.swing_time_s,
            "stance_time_s": self.stance_time_s,
            "shank_pitch_deg": list(self.shank_pitch_deg),
            "shank_pitch_rate_deg_s": list(self.shank_pitch_rate_deg_s),
        }
        if self.double_stance_2_s is not None:
            out["double_stance_2_s"] = self.double_stance_2_s
        if self.shank_pitch_contralateral_hs_deg is not None:
            out["shank_pitch_contralateral_hs_deg"] = self.shank_pitch_contralateral_hs_deg
        if self.shank_pitch_mid_support_deg is not None:
            out["shank_pitch_mid_support_deg"] = self.shank_pitch_mid_support_deg
        if self.pre_toe_off_s is not None:
            out["pre_toe_off"] = {
                "dt_s": self.pre_toe_off_s,
                "shank_pitch_deg": self.shank_pitch_pre_toe_off_deg,
                "shank_pitch_rate_deg_s": self.shank_pitch_rate_pre_toe_off_deg_s,
            }
        return out


PRIOR_INITIAL_CONDITIONS: tuple[float, float, float, float] = (-30.0, -15.0, 180.0, -40.0)
"""theta_11, theta_13 (deg), thetadot_11, thetadot_13 (deg/s) of :func:`prior_vector`: the back
hip behind the vertical and flexing, the ankle plantarflexed (Table 2-4), near the model's
periodic state of the pilot (-36, -18 deg, 204, -58 deg/s)."""


def similarity_factors(body: Any) -> np.ndarray:
    """Per Eq. 3-15 variable (:data:`VARIABLE_NAMES`), the factor that takes the pilot's value
    to ``body``'s by dynamic similarity, with lambda, mu =
    ``app.model.parameters.similarity_ratios(body)``: the angles 1, the rates 1 / sqrt(lambda),
    the k's mu lambda and the r's lambda (as ``app.model.parameters.similar_lumped_parameters``
    scales them); exactly 1 for the pilot. One set for the box (:meth:`SearchBox.similar_to`)
    and the prior (:func:`prior_vector`), so the prior sits where the pilot's does in the unit
    box."""
    from app.model.parameters import similarity_ratios

    length, mass = similarity_ratios(body)
    factor = {"thetadot": 1.0 / math.sqrt(length), "k": mass * length, "r": length}
    return np.array([factor.get(n.split("_")[0], 1.0) for n in VARIABLE_NAMES])


def prior_vector(anthropometry: Any, model_options: Any = None) -> list[float]:
    """The Eq. 3-15 vector a session's anchor search starts from, for ``anthropometry``:
    :data:`PRIOR_INITIAL_CONDITIONS` and the prior lumped parameters
    (``app.model.parameters.PRIOR_LUMPED_PARAMETERS``: Table 2-2 with k_i12 = 140 N m/rad,
    the same on both sides so the seed's and the model's side numbering agree). Both are the
    pilot's; under ``model_options.constants_scaling="similarity"`` (the default) they are
    scaled to the body by :func:`similarity_factors`, as the box is
    (:meth:`SearchBox.similar_to`)."""
    from app.model.parameters import PRIOR_LUMPED_PARAMETERS, ModelOptions

    pilot = PRIOR_LUMPED_PARAMETERS.to_dict()
    vector = np.array([*PRIOR_INITIAL_CONDITIONS, *(float(pilot[n]) for n in LUMPED_NAMES)])
    if (model_options or ModelOptions()).constants_scaling == "similarity":
        vector = vector * similarity_factors(anthropometry)
    return vector.tolist()


def periodic_prior_vector(
    anthropometry: Any, *, k_afo_nm_per_deg: float, afo_side: str, model_options: Any = None
) -> list[float] | None:
    """The Eq. 3-15 vector of the model's own near-periodic gait for this body and AFO
    (``app.model.search.find_periodic_state`` with the body's prior lumped parameters, the
    cycle starting at the AFO side's toe-off): its back hip/ankle angles and rates and those
    parameters. None when the search finds no complete cycle. Costs one periodic-state search
    (about 900 model runs), so a session's anchor (``app.analysis.session.solve_anchor``) uses
    it only as a second start, when the search from :func:`prior_vector` ends infeasible.

    The search runs at the model's step throughout (``coarse_share=0``): the prior rarely has
    a periodic gait, and where the two-step search finds none it runs this one as well
    (``app.model.search.FAST_COARSE_SHARE``), so this is the cheaper of the two for a start
    point, and the one docs/inverse.md's figures were measured with."""
    from app.model.parameters import ModelOptions, prior_lumped_parameters
    from app.model.search import fast_search

    options = model_options or ModelOptions()
    prior = prior_lumped_parameters(anthropometry, options.constants_scaling)
    found = fast_search(
        anthropometry,
        prior,
        k_afo_nm_per_deg=k_afo_nm_per_deg,
        afo_side=afo_side,
        start_side=afo_side,
        options=options,
        coarse_share=0.0,
    )
    if not math.isfinite(found.global_error):
        return None
    b = 0 if afo_side == "left" else 1
    th, thd = found.initial_state.theta_deg, found.initial_state.thetadot_deg_s
    defaults = prior.to_dict()
    return [th[3 * b], th[3 * b + 2], thd[3 * b], thd[3 * b + 2],
            *(float(defaults[n]) for n in LUMPED_NAMES)]


def _with_at_least(opts: InverseOptions, n_global: int, n_neighbourhood: int,
                   n_local_starts: int, max_evaluations: int) -> InverseOptions:
    """``opts`` with its search effort raised to at least these figures, no energy stage."""
    return replace(
        opts,
        n_global=max(opts.n_global, n_global),
        n_neighbourhood=max(opts.n_neighbourhood, n_neighbourhood),
        n_local_starts=max(opts.n_local_starts, n_local_starts),
        max_evaluations=max(opts.max_evaluations, max_evaluations),
        minimize_energy=False,
    )


def anchor_options(options: InverseOptions | None = None) -> InverseOptions:
    """The search used for a session's anchor (no warm start yet): a larger global batch
    (256 initial-condition candidates at the warm start's lumped parameters plus 64 over the
    whole box), up to 4 continuation starts, the null-space pull towards the prior, a larger
    budget, and no energy stage: the anchor is a warm start, best left near the prior rather
    than at the low-energy edge of the feasible set."""
    return _with_at_least(options or InverseOptions(), 64, 256, 4, 1200)


def wide_anchor_options(options: InverseOptions | None = None) -> InverseOptions:
    """The anchor's last resort, when its search from the prior and from the periodic gait
    both end infeasible: :func:`anchor_options` with four times the candidates (256 over the
    box, 1024 at the warm start's parameters), 8 continuation starts and a 6000-run budget.
    Measured with the push-only knee stop on the 1.90 m / 3.4 N m/deg round-trip session,
    whose median cycle both searches left 29 bands off: feasible after 1556 runs (0.5 s)."""
    return _with_at_least(anchor_options(options), 256, 1024, 8, 6000)


def median_targets(targets: Sequence[CycleTargets]) -> CycleTargets:
    """The coordinate-wise median cycle of a session (the anchor a session is warm-started from)."""
    if not targets:
        raise InputError("no cycles to take the median of", field="cycles")
    pitch = np.median([t.shank_pitch_deg for t in targets], axis=0)
    rate = np.median([t.shank_pitch_rate_deg_s for t in targets], axis=0)
    ds2 = [t.double_stance_2_s for t in targets if t.double_stance_2_s is not None]
    # (a target with the pitch has its double stance too: CycleTargets checks it)
    p3 = [t.shank_pitch_contralateral_hs_deg for t in targets
          if t.shank_pitch_contralateral_hs_deg is not None]
    pm = [t.shank_pitch_mid_support_deg for t in targets
          if t.shank_pitch_mid_support_deg is not None]
    pre = [t for t in targets if t.pre_toe_off_s is not None]
    pre_fields: dict[str, float | None] = {}
    if (pre and len(pre) == len(targets)
            and len({t.pre_toe_off_s for t in pre}) == 1):  # every cycle read at one dt
        pre_fields = {
            "pre_toe_off_s": pre[0].pre_toe_off_s,
            "shank_pitch_pre_toe_off_deg": float(np.median(
                [t.shank_pitch_pre_toe_off_deg for t in pre])),
            "shank_pitch_rate_pre_toe_off_deg_s": float(np.median(
                [t.shank_pitch_rate_pre_toe_off_deg_s for t in pre])),
        }
    return CycleTargets(
        swing_time_s=float(np.median([t.swing_time_s for t in targets])),
        stance_time_s=float(np.median([t.stance_time_s for t in targets])),
        shank_pitch_deg=(float(pitch[0]), float(pitch[1]), float(pitch[2])),
        shank_pitch_rate_deg_s=(float(rate[0]), float(rate[1]), float(rate[2])),
        index=-1,
        double_stance_2_s=float(np.median(ds2)) if ds2 else None,
        shank_pitch_contralateral_hs_deg=float(np.median(p3)) if p3 else None,
        shank_pitch_mid_support_deg=float(np.median(pm)) if pm and p3 else None,
        **pre_fields,
    )


CONTRALATERAL_MODES: tuple[str, ...] = ("prefer", "require", "ignore")
MID_SUPPORT_MODES: tuple[str, ...] = ("anchor", "cycle", "ignore")
TOE_OFF_READINGS: tuple[str, ...] = ("at_toe_off", "before_toe_off")
PRE_TOE_OFF_KEYS: tuple[tuple[str, str], ...] = (
    ("pre_toe_off_s", "dt_s"),
    ("shank_pitch_pre_toe_off_deg", "shank_pitch_deg"),
    ("shank_pitch_rate_pre_toe_off_deg_s", "shank_pitch_rate_deg_s"),
)
"""The :class:`CycleTargets` fields of the t2 readings before the toe-off and their keys in a
cycle's ``pre_toe_off`` mapping (``app.analysis.session.prepare_session``)."""


@dataclass(frozen=True)
class InverseOptions:
    """Tolerances and effort of :func:`solve_cycle` (method: module docstring).

    ``angle_tolerance_deg`` is the seed's eps_1 and ``rate_tolerance_deg_s`` its eps_2
    (Section 3.2.3.3); ``time_tolerance_s`` is the numerical band of the equalities 3-16/3-17.
    """

    angle_tolerance_deg: float = 1.0
    rate_tolerance_deg_s: float = 10.0
    time_tolerance_s: float = 0.005
    contralateral_tolerance_s: float = 0.01
    """Band of the optional contralateral double-stance constraint: it is the difference of two
    100 Hz event times (the other leg's heel strike and the AFO leg's toe-off), each timed to
    +/- 5 ms, so one sample interval."""
    max_evaluations: int = 400
    """Hard cap on model runs per cycle (every stage together)."""
    max_continuation_evaluations: int = 250
    """Model runs one continuation (from one source to the cycle's targets) may spend."""
    n_global: int = 16
    """Fallback only: scrambled Sobol candidates over the whole box."""
    n_neighbourhood: int = 32
    """Fallback only: Sobol candidates over the box's initial-condition ranges, at the nearest
    warm start's lumped parameters (the four initial conditions decide whether a cycle
    completes)."""
    n_near: int = 24
    """Fallback only: Sobol candidates in shrinking balls around the nearest warm start's
    initial conditions (inf-norm radii :data:`NEAR_RADII` of the unit box, its lumped parameters
    kept), evaluated with the others: a warm start a little off a narrow walking region
    (whose own state does not complete at this cycle's t0 pitch) has completing states next to
    it that the range-wide candidates miss."""
    n_local_starts: int = 2
    """Fallback only: continuations from the best complete candidates."""
    first_try_evaluations: int = 40
    """Model runs of the first, short continuation from every warm start (nearest first)."""
    max_warm_starts: int = 2
    """Warm starts then continued with the full budget (the nearest first) before the
    fallback batch."""
    max_corrector_evaluations: int = 120
    """Model runs the corrector may spend at one point of the path."""
    trust_radius: float = 0.1
    """First trust radius of a corrector step (inf-norm, unit box)."""
    max_trust_radius: float = 0.3
    corridor: float = 1.5
    """Scaled residual band the path's intermediate points must reach (1 = the tolerances,
    required at the end)."""
    min_path_step: float = 1.0 / 64.0
    """Smallest step along the path before a continuation gives up."""
    aim: float = 0.5
    """Half-width (scaled) of the band the energy stage's correction aims into."""
    max_energy_iterations: int = 4
    energy_step: float = 0.005
    """First step length of the energy descent, in the unit box (inf-norm)."""
    minimize_energy: bool = True
    box: SearchBox = MODEL_BOX
    """The bounds of Eq. 3-15's variables, the pilot's (:data:`MODEL_BOX`): the solver searches
    them as the evaluator's body has them (``ModelEvaluator.search_box``: scaled to the body
    under ``ModelOptions.constants_scaling="similarity"``, the default)."""
    fd_step: float = 1e-3
    """Finite-difference step in the unit box (0.1 % of each range)."""
    unimpaired_step_weight: float = 1.0
    """Cost of moving each of the unimpaired side's five lumped parameters (k_212 .. k_223)
    relative to the other nine variables in the solver's least-change steps (the step's metric
    is ``sum w_i du_i^2`` in the unit box): 1 is the plain least-norm step; above 1 the
    measured (AFO-side) residuals are explained preferably by the AFO side's parameters and
    the initial conditions, and the unimpaired side stays nearer its warm start
    (docs/inverse.md, "Unimpaired-side step weight")."""
    contralateral: str = "prefer"
    """What :func:`solve_cycle` does with the measured contralateral constraints
    (:attr:`CycleTargets.double_stance_2_s`, and the pitch then,
    :attr:`CycleTargets.shank_pitch_contralateral_hs_deg`): ``"prefer"`` (the default) solves
    with them as the seventh (and eighth) constraints and, only when that finds no feasible
    point, solves again with the seed's six and reports their residuals there
    (``extra["contralateral"] = "relaxed"``); ``"require"`` keeps them as hard constraints;
    ``"ignore"`` drops them (the seed's problem)."""
    anchor_seed_retries: int = 2
    """When the session anchor's searches from the prior and from the periodic gait both end
    infeasible, the same two searches again with up to this many further seeds (other
    candidate batches), until one is feasible; the nearest to feasible is kept."""
    mid_support: str = "anchor"
    """Where the ninth constraint (the AFO shank's pitch between the heel strikes,
    :attr:`CycleTargets.shank_pitch_mid_support_deg`) is used: ``"anchor"`` (the default)
    solves the session's anchors with it and every cycle without it, reporting its residual;
    ``"cycle"`` every cycle too (dropped first when no point meets every constraint);
    ``"ignore"`` nowhere (docs/inverse.md, "The ninth constraint")."""
    toe_off_reading: str = "at_toe_off"
    """Where the t2 constraints (Eq. 3-20, 3-21) read the shank: ``"at_toe_off"`` (the seed's,
    the default) at the detected next toe-off and the model's own; ``"before_toe_off"`` (a
    departure, measured and not the default: docs/inverse.md, "The next toe-off's readings")
    :attr:`CycleTargets.pre_toe_off_s` before the detected toe-off on the measured trace and
    at the same time after the heel strike on the model's, so that the detector's toe-off
    timing error enters the stance time alone (cycles without those readings keep the
    seed's)."""
    wide_anchor_retry: bool = False
    """When the session anchor's searches from the prior and from the periodic gait both end
    infeasible, search once more with :func:`wide_anchor_options` (off by default: on the
    shipped model it changed two of the 11 round-trip sessions, one better (pipeline 1.62 m /
    6.9 N m/deg, 33 -> 41 of 41 feasible), one worse (ideal 1.78 m without an AFO, 39 -> 27 of
    40): a feasible median anchor on another branch than most cycles; with the push-only knee
    stop it rescues the 1.90 m / 3.4 N m/deg anchor, docs/inverse.md)."""

    def step_scale(self) -> np.ndarray:
        """Per-variable scale of the step metric (``1 / sqrt(weight)``), Eq. 3-15 order."""
        sc = np.ones(len(VARIABLE_NAMES))
        sc[N_INITIAL + 5 :] = 1.0 / math.sqrt(self.unimpaired_step_weight)
        return sc

    def tolerances(self, n: int = len(RESIDUAL_NAMES)) -> np.ndarray:
        """Tolerance of each of the first ``n`` residuals, :data:`ALL_RESIDUAL_NAMES` order."""
        a, r, t = self.angle_tolerance_deg, self.rate_tolerance_deg_s, self.time_tolerance_s
        return np.array([t, t, a, r, a, r, self.contralateral_tolerance_s, a, a])[:n]

    def __post_init__(self) -> None:
        for name in ("angle_tolerance_deg", "rate_tolerance_deg_s", "time_tolerance_s",
                     "contralateral_tolerance_s"):
            if not getattr(self, name) > 0:
                raise InputError("tolerances must be positive", field=name)
        if self.n_local_starts < 1:
            raise InputError("the search needs at least one start", field="n_local_starts")
        if self.n_global < 0 or self.n_neighbourhood < 0 or self.n_near < 0:
            raise InputError("candidate counts must be >= 0", field="n_global")
        if self.max_evaluations < 1 or self.max_continuation_evaluations < 1:
            raise InputError("evaluation budgets must be >= 1", field="max_evaluations")
        if not (0.0 < self.aim <= 1.0):
            raise InputError("must be in (0, 1]", field="aim")
        if not (0 < self.trust_radius <= self.max_trust_radius and self.corridor >= 1.0):
            raise InputError("0 < trust radius <= max and corridor >= 1 needed",
                             field="corridor")
        if not 0 < self.min_path_step <= 1:
            raise InputError("must be in (0, 1]", field="min_path_step")
        if not (math.isfinite(self.unimpaired_step_weight) and self.unimpaired_step_weight > 0):
            raise InputError("must be a positive number", field="unimpaired_step_weight")
        if self.anchor_seed_retries < 0:
            raise InputError("must be >= 0", field="anchor_seed_retries")
        if self.mid_support not in MID_SUPPORT_MODES:
            raise InputError(f"must be one of {MID_SUPPORT_MODES}", field="mid_support")
        if self.contralateral not in CONTRALATERAL_MODES:
            raise InputError(f"must be one of {CONTRALATERAL_MODES}", field="contralateral")
        if self.toe_off_reading not in TOE_OFF_READINGS:
            raise InputError(f"must be one of {TOE_OFF_READINGS}", field="toe_off_reading")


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
"""Maps an (n, 14) array of Eq. 3-15 vectors to an :class:`Evaluation`. An evaluator that also
accepts ``start=(pitch_deg, rate_deg_s)`` (the measured shank pitch and rate at t0 that build
the initial state) and says so with ``supports_start = True`` lets the solver continue a warm
start solved at another cycle's t0 (:class:`ModelEvaluator` does)."""


class StartEvaluator(Protocol):
    """A :data:`BatchEvaluator` that also takes ``start=(pitch_deg, rate_deg_s)``."""

    supports_start: bool

    def __call__(self, X: np.ndarray, start: tuple[float, float] | None = None) -> Evaluation:
        ...


def _supports_start(evaluate: BatchEvaluator) -> TypeGuard[StartEvaluator]:
    """Whether ``evaluate`` says it takes ``start=`` (``supports_start = True``)."""
    return bool(getattr(evaluate, "supports_start", False))


def _body_box(evaluate: BatchEvaluator, box: SearchBox) -> SearchBox:
    """The box ``evaluate`` searches for its body: ``evaluate.search_box(box)`` when it has
    that method (:class:`ModelEvaluator`: the options' box is the pilot's, scaled to the body
    under ``constants_scaling="similarity"``), else ``box`` as given."""
    search_box = getattr(evaluate, "search_box", None)
    return box if search_box is None else search_box(box)


INCOMPLETE_PENALTY = 1e3
"""Scaled residual assigned to every constraint of a cycle that does not complete."""


def scaled_residuals(
    features: np.ndarray, complete: np.ndarray, targets: CycleTargets, options: InverseOptions
) -> np.ndarray:
    """(n, 6) residuals divided by their tolerances; :data:`INCOMPLETE_PENALTY` where the
    model did not complete the cycle. ``|value| <= 1`` everywhere means feasible."""
    measured = targets.measured()
    return _scale(features, complete, measured, options.tolerances(len(measured)))


def _scale(
    features: np.ndarray, complete: np.ndarray, measured: np.ndarray, tol: np.ndarray
) -> np.ndarray:
    scaled = _scale_residuals(np.atleast_2d(features) - measured, tol)
    return np.where(np.asarray(complete)[:, None], scaled, INCOMPLETE_PENALTY)


def _scale_residuals(residuals: np.ndarray, tolerances: np.ndarray) -> np.ndarray:
    """Residuals in tolerance bands, NaN (a feature the model did not reach) as
    :data:`INCOMPLETE_PENALTY` (the rows of :func:`_scale` for complete cycles)."""
    scaled = np.asarray(residuals, dtype=float) / np.asarray(tolerances, dtype=float)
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
    """Which stage produced the returned point: ``warm`` (a continuation from a warm start),
    ``global`` (a continuation from the fallback batch), ``energy`` (the energy descent after
    either), or ``none`` (nothing complete)."""
    message: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    """``evaluations_by_stage`` (model runs per stage), ``features`` (the model's six measured
    quantities at the solution) and, from :func:`solve_cycle`, the model-side parameters."""

    @property
    def violation(self) -> float:
        """The solver's own measure of how far from feasible (:func:`violation` of the
        residuals in tolerance bands): 0 when feasible, inf when the cycle did not complete."""
        if not self.complete:
            return math.inf
        return float(violation(_scale_residuals(self.residuals, self.tolerances))[0])

    def variables_dict(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(VARIABLE_NAMES, self.variables, strict=True)}

    def lumped_dict(self) -> dict[str, float]:
        """The ten lumped parameters of Table 3-1, seed side numbering (1 = impaired)."""
        return {n: float(v) for n, v in zip(LUMPED_NAMES, self.variables[N_INITIAL:], strict=True)}

    def residuals_dict(self) -> dict[str, float | None]:
        names = ALL_RESIDUAL_NAMES[: len(self.residuals)]
        return {
            n: (float(v) if math.isfinite(v) else None)
            for n, v in zip(names, self.residuals, strict=True)
        }

    def tolerances_dict(self) -> dict[str, float]:
        names = ALL_RESIDUAL_NAMES[: len(self.tolerances)]
        return {n: float(v) for n, v in zip(names, self.tolerances, strict=True)}


# --------------------------------------------------------------------------------------------
# Warm starts
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class WarmStart:
    """A solved point to start a cycle from: its Eq. 3-15 ``variables`` (interface units) and,
    when known, the ``start`` (measured pitch and rate at t0) it was solved at, the model's six
    measured quantities there (``features``, :data:`RESIDUAL_NAMES` order), and the derivatives
    of those features with respect to the variables (``jacobian``, 6 x 14, feature units per
    variable unit), to the start (``start_jacobian``, 6 x 2, per deg and per deg/s) and the
    energy's gradient (``energy_gradient``, 14). JSON form: :meth:`to_dict`.

    A warm start without ``start``/``features`` (a bare 14-vector) is taken as a point at the
    cycle's own t0 and costs one model run to learn its features; without the Jacobians, the
    first step costs one finite-difference batch (15 runs)."""

    variables: tuple[float, ...]
    start: tuple[float, float] | None = None
    features: tuple[float, ...] | None = None
    jacobian: tuple[tuple[float, ...], ...] | None = None
    start_jacobian: tuple[tuple[float, ...], ...] | None = None
    energy_gradient: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if len(self.variables) != len(VARIABLE_NAMES):
            raise InputError(f"a warm start needs {len(VARIABLE_NAMES)} values", field="warm_start")
        if not all(math.isfinite(v) for v in self.variables):
            raise InputError("warm-start values must be finite", field="warm_start")
        m = len(RESIDUAL_NAMES) if self.features is None else len(self.features)
        if not len(RESIDUAL_NAMES) <= m <= len(ALL_RESIDUAL_NAMES):
            raise InputError(f"features must hold {len(RESIDUAL_NAMES)} to "
                             f"{len(ALL_RESIDUAL_NAMES)} values", field="warm_start.features")
        shapes = {
            "start": (self.start, (2,)),
            "features": (self.features, (m,)),
            "jacobian": (self.jacobian, (m, 14)),
            "start_jacobian": (self.start_jacobian, (m, 2)),
            "energy_gradient": (self.energy_gradient, (14,)),
        }
        for name, (value, shape) in shapes.items():
            if value is None:
                continue
            arr = np.asarray(value, dtype=float)
            if arr.shape != shape or not np.all(np.isfinite(arr)):
                raise InputError(f"must be finite with shape {shape}", field=f"warm_start.{name}")
        if (self.start is None) != (self.features is None):
            raise InputError("start and features go together", field="warm_start.start")

    @classmethod
    def coerce(cls, value: Any) -> WarmStart:
        """From a :class:`WarmStart`, its :meth:`to_dict` or a bare sequence of 14 numbers."""
        if isinstance(value, WarmStart):
            return value
        if isinstance(value, Mapping):
            unknown = set(value) - {f.name for f in cls.__dataclass_fields__.values()}
            if unknown or "variables" not in value:
                raise InputError(f"unknown or missing warm-start keys {sorted(unknown)}",
                                 field="warm_start")

            def tup(v: Any) -> Any:
                if v is None:
                    return None
                arr = np.asarray(v, dtype=float)
                return tuple(map(tuple, arr.tolist())) if arr.ndim == 2 else tuple(arr.tolist())

            return cls(**{k: tup(v) for k, v in value.items()})
        try:
            return cls(tuple(float(v) for v in value))
        except (TypeError, ValueError) as exc:
            raise InputError(f"a warm start must be 14 numbers: {exc}", field="warm_start") from exc

    def to_dict(self) -> dict[str, Any]:
        def plain(v: Any) -> Any:
            return None if v is None else np.asarray(v, dtype=float).tolist()

        return {
            "variables": plain(self.variables),
            "start": plain(self.start),
            "features": plain(self.features),
            "jacobian": plain(self.jacobian),
            "start_jacobian": plain(self.start_jacobian),
            "energy_gradient": plain(self.energy_gradient),
        }


# --------------------------------------------------------------------------------------------
# The solver
# --------------------------------------------------------------------------------------------


CACHE_MAX_POINTS = 4096
"""The per-cycle evaluator memoises at most this many points (then keeps the newest half)."""


class _CountingEvaluator:
    """Wraps a batch evaluator: counts model runs per stage, memoises points, and remembers the
    best point seen at the cycle's own t0 (feasible with the lowest energy, else the least
    violation): whatever stage found it, that point is the answer."""

    def __init__(self, evaluate: BatchEvaluator, targets: CycleTargets, opts: InverseOptions):
        self._evaluate = evaluate
        self.supports_start = _supports_start(evaluate)
        self.own_start = (
            float(targets.shank_pitch_deg[0]),
            float(targets.shank_pitch_rate_deg_s[0]),
        )
        self.measured = targets.measured()
        self.tol = opts.tolerances(len(self.measured))
        self.box = _body_box(evaluate, opts.box)
        self.budget = opts.max_evaluations
        self.n_evaluations = 0
        self.by_stage: dict[str, int] = {}
        self.stage = "warm"
        self._cache: dict[bytes, tuple[np.ndarray, float, bool]] = {}
        self.best: tuple[float, float, np.ndarray, str] | None = None

    @property
    def exhausted(self) -> bool:
        return self.n_evaluations >= self.budget

    def __call__(
        self, u: np.ndarray, start: tuple[float, float] | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Features, energy, completeness of unit-box points ``u`` at ``start`` (None = own)."""
        u = np.atleast_2d(np.asarray(u, dtype=float))
        x = self.box.from_unit(u)
        own = start is None or (start[0] == self.own_start[0] and start[1] == self.own_start[1])
        if not own and not self.supports_start:
            raise RuntimeError("this evaluator cannot change the t0 pitch")
        tag = b"" if own else np.asarray(start, dtype=float).tobytes()
        keys = [row.tobytes() + tag for row in x]
        todo = [i for i, k in enumerate(keys) if k not in self._cache]
        if todo:
            if own:
                ev = self._evaluate(x[todo])
            else:  # supports_start was checked above
                ev = cast(StartEvaluator, self._evaluate)(x[todo], start=start)
            self.n_evaluations += len(todo)
            self.by_stage[self.stage] = self.by_stage.get(self.stage, 0) + len(todo)
            for j, i in enumerate(todo):
                self._cache[keys[i]] = (ev.features[j], float(ev.energy_j[j]), bool(ev.complete[j]))
                if own:
                    self._remember(x[todo[j]], ev.features[j], float(ev.energy_j[j]),
                                   bool(ev.complete[j]))
        feats = np.array([self._cache[k][0] for k in keys])
        energy = np.array([self._cache[k][1] for k in keys])
        complete = np.array([self._cache[k][2] for k in keys])
        if len(self._cache) > CACHE_MAX_POINTS:  # forget the oldest half, after this batch's
            # lookups (a batch larger than the other half would otherwise lose its own points)
            for k in list(self._cache)[: len(self._cache) - CACHE_MAX_POINTS // 2]:
                del self._cache[k]
        return feats, energy, complete

    def _remember(self, x: np.ndarray, features: np.ndarray, energy: float, complete: bool) -> None:
        s = _scale(features[None, :], np.array([complete]), self.measured, self.tol)
        v = float(violation(s)[0])
        e = energy if complete and math.isfinite(energy) else math.inf
        if self.best is None or (v, e) < self.best[:2]:
            self.best = (v, e, x.copy(), self.stage)


@dataclass
class _Path:
    """The homotopy from a source (a point solved at ``start_src`` with model features
    ``m_src``) to the cycle: at ``lam`` the initial state uses ``start(lam)`` and the targets
    are ``m(lam)``, both linear in ``lam``; at ``lam = 1`` exactly the cycle's own."""

    counter: _CountingEvaluator
    start_src: np.ndarray
    m_src: np.ndarray
    opts: InverseOptions

    def start(self, lam: float) -> tuple[float, float] | None:
        if lam >= 1.0 or not self.counter.supports_start:
            return None
        own = np.asarray(self.counter.own_start)
        s = self.start_src + lam * (own - self.start_src)
        return (float(s[0]), float(s[1]))

    def measured(self, lam: float) -> np.ndarray:
        if lam >= 1.0:
            return self.counter.measured
        return self.m_src + lam * (self.counter.measured - self.m_src)

    def residuals(self, u: np.ndarray, lam: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        f, e, c = self.counter(u, self.start(lam))
        return _scale(f, c, self.measured(lam), self.counter.tol), e, c

    def jacobian(
        self, u: np.ndarray, lam: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float] | None:
        """Forward differences in one batch of 15 runs at (u, lam): scaled residuals, their
        Jacobian (6 x 14, unit box), the energy gradient (14) and the energy; None if a run
        does not complete."""
        h = np.where(u + self.opts.fd_step <= 1.0, self.opts.fd_step, -self.opts.fd_step)
        pts = np.vstack([u, u + np.diag(h)])
        s, e, c = self.residuals(pts, lam)
        if not np.all(c):
            return None
        jac = (s[1:] - s[0]).T / h
        grad = (e[1:] - e[0]) / h
        return s[0], jac, grad, float(e[0])


def _band_step(
    jac: np.ndarray, r: np.ndarray, aim: float, pull: np.ndarray | None = None
) -> np.ndarray:
    """The least change d of the variables (2-norm in the unit box) whose linear prediction
    ``r + J d`` lies inside ``[-aim, aim]`` on every residual; with ``pull`` = w, the change
    closest to w with that property (its null-space part is w's).

    Writing ``y = r + J d`` for the predicted residuals, the least-norm d for a given y is
    ``J^T (J J^T)^-1 (y - r)``, of squared norm ``(y - r)^T (J J^T)^-1 (y - r)``: so y is the
    point of the band box nearest to r in the metric ``(J J^T)^-1``, a 6-variable bounded least
    squares problem (scipy ``lsq_linear``, BVLS: exact and deterministic). Residuals already
    inside the band cost nothing, so the step does not spend itself re-centering them."""
    m = jac @ jac.T
    w_eig, v_eig = np.linalg.eigh((m + m.T) / 2)
    floor = 1e-12 * max(float(w_eig.max()), 1e-300)
    w_eig = np.maximum(w_eig, floor)
    minv = (v_eig / w_eig) @ v_eig.T
    a = (v_eig / np.sqrt(w_eig)).T
    b = r if pull is None else r + jac @ pull
    y = lsq_linear(a, a @ b, bounds=(-aim, aim), method="bvls").x
    d = jac.T @ (minv @ (y - r))
    if pull is not None:
        d = d + pull - jac.T @ (minv @ (jac @ pull))
    return d


@dataclass
class _Track:
    """Where a continuation got to."""

    u: np.ndarray
    lam: float
    r: np.ndarray
    jac: np.ndarray | None
    d_lam: np.ndarray
    grad: np.ndarray | None
    energy: float


def _min_norm_step(jac: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The least-norm step d (unit box) with ``J d = -r``: ``d = -J^T (J J^T)^-1 r``. It moves
    only along the directions the constraints see and leaves the eight others where the warm
    start put them. (The regularisation is relative to the largest eigenvalue and tiny: the
    residuals' sensitivities span three to four decades, and a damping scaled to their mean
    would stall the weakly observed residuals.)"""
    m = jac @ jac.T
    w, v = np.linalg.eigh((m + m.T) / 2)
    w = np.maximum(w, 1e-12 * max(float(w.max()), 1e-300))
    return -jac.T @ ((v / w) @ (v.T @ r))


def _correct(
    path: _Path, lam: float, u: np.ndarray, jac: np.ndarray | None, grad: np.ndarray | None,
    goal: float, budget_end: int,
) -> tuple[bool, np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray | None, float]:
    """Gauss-Newton corrector at a fixed point ``lam`` of the path: least-norm steps
    (:func:`_min_norm_step`) in an inf-norm trust region of the unit box, Broyden rank-one
    updates of the Jacobian (and the energy gradient) after every run, a fresh
    finite-difference batch when two steps in a row fail, until every scaled residual is
    within ``goal``. Returns ``(ok, u, r, jac, grad, energy)``."""
    opts, counter = path.opts, path.counter
    s, e, c = path.residuals(u[None, :], lam)
    if not c[0]:
        return False, u, None, jac, grad, math.nan
    r, energy = s[0], float(e[0])
    radius, fails, fresh = opts.trust_radius, 0, False
    while counter.n_evaluations < budget_end:
        if np.all(np.abs(r) <= goal):
            return True, u, r, jac, grad, energy
        if jac is None or fails >= 2:
            if fresh:
                break
            fd = path.jacobian(u, lam)
            if fd is None:
                break
            r, jac, grad, energy = fd
            fails, fresh = 0, True
        sc = opts.step_scale()
        step = sc * _min_norm_step(jac * sc, r)
        norm = float(np.max(np.abs(step)))
        if norm > radius:
            step *= radius / norm
            norm = radius
        u_new = np.clip(u + step, 0.0, 1.0)
        d = u_new - u
        if not np.any(d):
            break
        s, e, c = path.residuals(u_new[None, :], lam)
        r_new = s[0]
        if c[0]:
            q = float(d @ d)
            jac = jac + np.outer((r_new - r) - jac @ d, d) / q
            if grad is not None and math.isfinite(float(e[0])) and math.isfinite(energy):
                grad = grad + ((float(e[0]) - energy) - float(grad @ d)) * d / q
            fresh = False
        if c[0] and float(r_new @ r_new) < float(r @ r):
            u, r, energy = u_new, r_new, float(e[0])
            fails = 0
            radius = min(radius * 2.0, opts.max_trust_radius)
        else:
            fails += 1
            radius = 0.5 * min(radius, norm)
            if radius < 1e-5:
                break
    return False, u, r, jac, grad, energy


def _continue(
    path: _Path, u0: np.ndarray, jac0: np.ndarray | None, grad0: np.ndarray | None,
    d_lam0: np.ndarray | None = None, budget: int | None = None,
) -> _Track:
    """Follow the path from lam = 0 (the source u0) to lam = 1 (the cycle): try the whole
    way at once; when the corrector (:func:`_correct`) cannot reach the loose band
    (``corridor``) at the next lam, halve the step in lam, and double it after a success.
    The last stretch ends inside every tolerance band. The Jacobian is carried along the path
    (Broyden-updated), so the source's (shipped with the anchor) is the only one needed when
    the path is short."""
    opts, counter = path.opts, path.counter
    budget = opts.max_continuation_evaluations if budget is None else budget
    budget_end = min(counter.n_evaluations + budget, counter.budget)
    u, lam, jac, grad = u0.copy(), 0.0, jac0, grad0
    r: np.ndarray | None = None
    energy = math.nan
    step = 1.0
    previous: tuple[float, np.ndarray] | None = None
    while counter.n_evaluations < budget_end:
        target = min(1.0, lam + step)
        goal = 1.0 if target >= 1.0 else opts.corridor
        per_stretch = min(budget_end, counter.n_evaluations + opts.max_corrector_evaluations)
        # predictor: the path's tangent at the source (from the shipped t0 derivatives), then
        # the secant through the last two points of the path
        shift = None
        if previous is not None:
            shift = (u - previous[1]) * ((target - lam) / (lam - previous[0]))
        elif d_lam0 is not None and jac is not None:
            sc = opts.step_scale()
            shift = sc * _min_norm_step(jac * sc, d_lam0 * (target - lam))
        u_start = u
        if shift is not None and np.any(shift):
            big = float(np.max(np.abs(shift)))
            if big > opts.max_trust_radius:
                shift = shift * (opts.max_trust_radius / big)
            u_start = np.clip(u + shift, 0.0, 1.0)
            _, _, c = path.residuals(u_start[None, :], target)
            if not c[0]:
                u_start = u
        ok, u_new, r_new, jac_new, grad_new, e_new = _correct(
            path, target, u_start, jac, grad, goal, per_stretch
        )
        if ok:
            previous = (lam, u)
            u, lam, r, jac, grad, energy = u_new, target, r_new, jac_new, grad_new, e_new
            if lam >= 1.0:
                break
            step = min(step * 2.0, 1.0 - lam)
        else:
            step *= 0.5
            if step < opts.min_path_step:
                break
    if r is None:
        r = np.full(len(path.counter.measured), INCOMPLETE_PENALTY)
    return _Track(u, lam, r, jac, np.zeros(6), grad, energy)


def _descend_energy(path: _Path, track: _Track) -> None:
    """A few steps that lower the energy while staying in every band (at lam = 1): the energy
    gradient projected on the null space of the constraint Jacobian plus the band correction
    of :func:`_band_step` (a reduced SQP step), each accepted only if it is still feasible and
    lowers the energy; stops after two failures in a row (the descent has stalled). The best
    feasible point is remembered by the evaluator."""
    opts = path.opts
    if track.jac is None or track.grad is None or not np.all(np.isfinite(track.grad)):
        return
    u, r, jac, grad, energy = track.u, track.r, track.jac, track.grad, track.energy
    length = opts.energy_step
    fails = 0
    for _ in range(opts.max_energy_iterations):
        if path.counter.exhausted or fails >= 2:
            break
        # in the step metric's coordinates (u = sc * v; sc = 1 for the unweighted metric)
        sc = opts.step_scale()
        jac_v, grad_v = jac * sc, grad * sc
        m = jac_v @ jac_v.T
        pinv = jac_v.T @ np.linalg.solve(m + 1e-12 * np.trace(m) * np.eye(len(r)),
                                         np.eye(len(r)))
        descent = -(grad_v - pinv @ (jac_v @ grad_v))
        norm = float(np.max(np.abs(descent)))
        if norm == 0.0:
            break
        d = sc * (descent * (length / norm) + _band_step(jac_v, r, opts.aim))
        u_new = np.clip(u + d, 0.0, 1.0)
        d = u_new - u
        s, e, c = path.residuals(u_new[None, :], 1.0)
        if c[0] and float(d @ d) > 0:
            q = float(d @ d)
            jac = jac + np.outer((s[0] - r) - jac @ d, d) / q
            if math.isfinite(float(e[0])):
                grad = grad + ((float(e[0]) - energy) - float(grad @ d)) * d / q
        if c[0] and float(violation(s)[0]) == 0.0 and float(e[0]) < energy:
            u, r, energy = u_new, s[0], float(e[0])
            length *= 1.5
            fails = 0
        else:
            length *= 0.5
            fails += 1


def _sobol(d: int, n: int, seed: int) -> np.ndarray:
    """``n`` points of a seeded scrambled Sobol sequence in [0, 1]^d (the first n of the next
    power of two)."""
    if n <= 0:
        return np.zeros((0, d))
    sampler = qmc.Sobol(d=d, scramble=True, seed=seed)
    return sampler.random_base2(max(math.ceil(math.log2(max(n, 2))), 1))[:n]


def _global_candidates(box: SearchBox, n: int, seed: int) -> np.ndarray:
    """A seeded scrambled Sobol batch over the whole unit box."""
    return _sobol(len(VARIABLE_NAMES), n, seed)


NEAR_RADII = (0.01, 0.03, 0.1)
"""Radii (inf-norm, unit box) of the fallback's candidate balls around a warm start."""


def _near_candidates(u_ref: np.ndarray, n: int, seed: int) -> np.ndarray:
    """``n`` points around ``u_ref`` in its initial-condition coordinates (the first
    :data:`N_INITIAL`): a Sobol pattern in [-1, 1]^N_INITIAL, its i-th point scaled to the
    radius ``NEAR_RADII[i % 3]``, clipped to the unit box; the lumped parameters of ``u_ref``."""
    pts = np.repeat(u_ref[None, :], n, axis=0)
    if n <= 0:
        return pts
    radii = np.array([NEAR_RADII[i % len(NEAR_RADII)] for i in range(n)])
    offsets = (2.0 * _sobol(N_INITIAL, n, seed + 3) - 1.0) * radii[:, None]
    pts[:, :N_INITIAL] = np.clip(u_ref[None, :N_INITIAL] + offsets, 0.0, 1.0)
    return pts


def _initial_condition_candidates(u_ref: np.ndarray, n: int, seed: int) -> np.ndarray:
    """``n`` Sobol points over the initial-condition ranges of the unit box (the first
    :data:`N_INITIAL` coordinates) with the lumped parameters of ``u_ref``."""
    pts = np.repeat(u_ref[None, :], n, axis=0)
    pts[:, :N_INITIAL] = _sobol(N_INITIAL, n, seed + 1)
    return pts


def _nearest_first(warms: list[WarmStart], counter: _CountingEvaluator) -> list[WarmStart]:
    """Warm starts ordered by how far the cycle's targets are from them, measured by the
    linear prediction of the scaled residuals at the warm start for this cycle's t0 pitch and
    targets (``max |f + J_start (start - start_ws) - measured| / tol``); warm starts without
    features or t0 derivatives keep their order, after the others. A stable sort: ties keep
    the caller's order."""
    own = np.asarray(counter.own_start)

    def distance(w: WarmStart) -> float:
        if w.features is None or w.start is None or w.start_jacobian is None:
            return math.inf
        predicted = np.asarray(w.features) + np.asarray(w.start_jacobian) @ (
            own - np.asarray(w.start)
        )
        return float(np.max(np.abs(predicted - counter.measured) / counter.tol))

    return sorted(warms, key=distance)


def _fit_to(warm: WarmStart, m: int) -> WarmStart:
    """A warm start with ``m`` features: the first ``m`` rows when it has more (an anchor with
    the contralateral constraint, for a cycle without it); only its variables when it has fewer
    (the solver then learns the rest itself)."""
    if warm.features is None or len(warm.features) == m:
        return warm
    if len(warm.features) < m:
        return WarmStart(warm.variables)

    def rows(v: Any) -> Any:
        return None if v is None else tuple(v[:m])

    return WarmStart(warm.variables, warm.start, rows(warm.features), rows(warm.jacobian),
                     rows(warm.start_jacobian), warm.energy_gradient)


def solve_cycle_with(
    evaluate: BatchEvaluator,
    targets: CycleTargets,
    *,
    seed: int = 0,
    warm_start: Sequence[Any] | None = None,
    options: InverseOptions | None = None,
) -> InverseSolution:
    """Solve one cycle's problem (module docstring) with a given batch evaluator.

    ``warm_start``: :class:`WarmStart` objects, their dicts, or bare 14-vectors (e.g. the
    session anchor's or a previous cycle's solution), tried in order; the fallback batch runs
    only when none of them reaches feasibility. Deterministic for a given ``seed``.
    """
    opts = options or InverseOptions()
    counter = _CountingEvaluator(evaluate, targets, opts)
    box = counter.box
    tol = counter.tol
    started = time.perf_counter()
    warms = _nearest_first(
        [_fit_to(WarmStart.coerce(w), len(tol)) for w in (warm_start or ())], counter
    )
    span = box.upper_array - box.lower_array

    def feasible_now() -> bool:
        return counter.best is not None and counter.best[0] == 0.0

    def run(u0: np.ndarray, start: np.ndarray | None, m_src: np.ndarray | None,
            jac: np.ndarray | None, start_jac: np.ndarray | None,
            grad: np.ndarray | None, budget: int | None = None) -> None:
        own = np.asarray(counter.own_start)
        if start is None or m_src is None or not counter.supports_start:
            f, _, c = counter(u0[None, :])
            if not c[0]:
                return
            start, m_src = own, f[0]
        elif opts.toe_off_reading == "before_toe_off":
            # the t2 readings before the toe-off depend on the cycle's measured stance
            # (ModelEvaluator), and a warm start may have been read at another stance or at its
            # toe-off: the source's features at its own start as this cycle's evaluator
            # computes them, so that the homotopy starts on a solved point (one model run)
            f, _, c = counter(u0[None, :], (float(start[0]), float(start[1])))
            if c[0]:
                m_src = f[0]
        path = _Path(counter, np.asarray(start, dtype=float), np.asarray(m_src, dtype=float),
                     opts)
        d_lam = None
        if start_jac is not None and jac is not None:
            d_feat = start_jac @ (own - np.asarray(start)) - (counter.measured - m_src)
            d_lam = d_feat / tol
        # deterministic: a later, longer try from the same warm start replays this one's
        # model runs from the cache for free
        track = _continue(path, u0, jac, grad, d_lam, budget)
        if opts.minimize_energy and track.lam >= 1.0 and np.all(np.abs(track.r) <= 1.0):
            counter.stage = "energy"
            _descend_energy(path, track)

    # 1. continuation from the warm starts, nearest first: a short try from each, then the
    # nearest ones again with the full budget (their first runs replay from the cache)
    rounds = [(warms, opts.first_try_evaluations),
              (warms[: opts.max_warm_starts], opts.max_continuation_evaluations)]
    for w, budget in ((w, b) for ws, b in rounds for w in ws):
        if feasible_now() or counter.exhausted:
            break
        counter.stage = "warm"
        u0 = box.to_unit(np.clip(np.asarray(w.variables), box.lower_array, box.upper_array))
        jac = start_jac = grad = None
        if w.jacobian is not None:
            jac = np.asarray(w.jacobian) * span[None, :] / tol[:, None]
        if w.start_jacobian is not None:
            start_jac = np.asarray(w.start_jacobian)
        if w.energy_gradient is not None:
            grad = np.asarray(w.energy_gradient) * span
        run(u0, None if w.start is None else np.asarray(w.start),
            None if w.features is None else np.asarray(w.features), jac, start_jac, grad,
            budget)

    # 2. fallback: a batch at the cycle's own t0, continuation in the targets from the best
    if not feasible_now() and not counter.exhausted:
        counter.stage = "global"
        refs = [box.to_unit(np.clip(np.asarray(w.variables), box.lower_array, box.upper_array))
                for w in warms[:1]]
        batch = [_near_candidates(u_ref, opts.n_near, seed + 7 * k) for k, u_ref in enumerate(refs)]
        batch += [_initial_condition_candidates(u_ref, opts.n_neighbourhood, seed + 7 * k)
                  for k, u_ref in enumerate(refs)]
        batch.append(_global_candidates(box, opts.n_global, seed))
        pts = np.vstack(batch)
        if len(pts):
            f, e, c = counter(pts)
            s = scaled_residuals(f, c, targets, opts)
            order = np.lexsort((np.nan_to_num(e, nan=np.inf), violation(s)))
            starts = [i for i in order if c[i]][: opts.n_local_starts]
            for i in starts:
                if feasible_now() or counter.exhausted:
                    break
                run(pts[i], None, None, None, None, None)

    if counter.best is None:
        raise InputError("no candidates: give a warm start or n_global > 0", field="n_global")
    _, _, x_best, stage = counter.best
    f, e, c = counter(box.to_unit(x_best))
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
        stage=stage if c[0] else "none",
        message="constraints met" if feasible else _infeasibility_message(residuals, tol, c[0]),
        extra={"evaluations_by_stage": dict(counter.by_stage),
               "features": [float(v) for v in f[0]] if c[0] else None},
    )


def _infeasibility_message(residuals: np.ndarray, tol: np.ndarray, complete: bool) -> str:
    if not complete:
        return "no candidate completed a gait cycle"
    worst = int(np.argmax(np.abs(residuals) / tol))
    return (
        f"constraints not met: worst {ALL_RESIDUAL_NAMES[worst]} residual "
        f"{residuals[worst]:+.3g} (tolerance {tol[worst]:.3g})"
    )


def warm_start_at(
    solution: InverseSolution,
    evaluate: BatchEvaluator,
    *,
    options: InverseOptions | None = None,
) -> WarmStart:
    """A solved cycle as a :class:`WarmStart` for other cycles: its variables, t0 pitch and
    features, and the finite-difference derivatives of the features with respect to the
    variables, the t0 pitch and rate, and of the energy (one batch of 14 + 2 runs, plus the
    solution itself, cached). ``evaluate`` must support ``start=`` for the t0 derivatives
    (without it they are left out)."""
    opts = options or InverseOptions()
    box = _body_box(evaluate, opts.box)
    t = solution.targets
    x = np.asarray(solution.variables, dtype=float)
    u = box.to_unit(x)
    h = np.where(u + opts.fd_step <= 1.0, opts.fd_step, -opts.fd_step)
    pts = box.from_unit(np.vstack([u, u + np.diag(h)]))
    ev = evaluate(pts)
    if not np.all(ev.complete):
        return WarmStart(tuple(x.tolist()))
    span = box.upper_array - box.lower_array
    dx = h * span
    jac = (ev.features[1:] - ev.features[0]).T / dx
    grad = (ev.energy_j[1:] - ev.energy_j[0]) / dx
    start = (float(t.shank_pitch_deg[0]), float(t.shank_pitch_rate_deg_s[0]))
    start_jac = None
    if _supports_start(evaluate):
        steps = (0.05, 0.5)  # deg, deg/s: about one finite-difference step of the hip
        cols: list[np.ndarray] = []
        for k, step in enumerate(steps):
            s = list(start)
            s[k] += step
            e2 = evaluate(pts[:1], start=(s[0], s[1]))
            if not e2.complete[0]:
                cols = []
                break
            cols.append((e2.features[0] - ev.features[0]) / step)
        if cols:
            start_jac = tuple(map(tuple, np.column_stack(cols).tolist()))
    return WarmStart(
        variables=tuple(x.tolist()),
        start=start,
        features=tuple(float(v) for v in ev.features[0]),
        jacobian=tuple(map(tuple, jac.tolist())),
        start_jacobian=start_jac,
        energy_gradient=tuple(float(v) for v in grad),
    )


# --------------------------------------------------------------------------------------------
# The forward model as a batch evaluator (compiled kernel, one parameter vector per candidate)
# --------------------------------------------------------------------------------------------

HS_RATE_MODES: tuple[str, ...] = ("mean", "post", "pre")
"""Which shank state at heel strike t1 is compared with the measurement: the mean of the
states just before and just after the heel-strike impact (the default), the one just after,
or the one just before. The model's impact changes the shank rate at t1 instantly (by 15-90
deg/s on the synthetic sessions, either sign); a rate sampled or filtered at the event straddles
the jump and reads the mean of its two sides: on the ``afogait synth`` sessions the recorded
rate at the true t1 is that mean within a median 0.2-0.9 deg/s and the post-impact rate
7-18 deg/s away (1-2 tolerance bands), and the IMU pipeline's rate at its own t1 is the
mean within 1.4-4.6 deg/s (docs/inverse.md, "Heel-strike state"). The pitch itself is
continuous, so the mode changes only the rate."""

N_HS_PITCH = 4  # pitch/rate at t1 before the impact, and after
MID_SUPPORT_COLUMN = N_HS_PITCH  # then the pitch between the heel strikes (the ninth)
PRE_TOE_OFF_COLUMNS = [N_HS_PITCH + 1, N_HS_PITCH + 2]  # then pitch and rate before t2
N_FEATURE_EXTRA = N_HS_PITCH + 3


def _heel_strike_pitch(res: np.ndarray, records: tuple[np.ndarray, ...], side: int) -> np.ndarray:
    """(pitch, rate) of the start leg's shank just before and just after its heel strike t1
    (rad, rad/s), from the kernel's step records: the last record of the swing, advanced to
    t1 with its rate, and the first record of the double stance (after the impact)."""
    out = np.full(N_HS_PITCH, np.nan)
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


def _mid_support_pitch(res: np.ndarray, records: tuple[np.ndarray, ...], side: int) -> float:
    """The start (AFO) leg's shank pitch (rad) at :data:`MID_SUPPORT_FRACTION` of the way
    from its heel strike t1 to the other leg's heel strike t3 (the model's own events), from
    the kernel's step records (linear interpolation; NaN when the cycle did not get there)."""
    t1, t3 = res[_kernel.R_T + 1], res[_kernel.R_T + 3]
    rt, rth = records[0], records[1]
    n = min(int(res[_kernel.R_NREC]), rt.shape[0])
    if not (np.isfinite(t1) and np.isfinite(t3)) or n < 2:
        return math.nan
    tm = mid_support_time_s(t1, t3)
    if not rt[0] <= tm <= rt[n - 1]:
        return math.nan
    pitch = rth[:n, 3 * side + 1] - rth[:n, 3 * side]
    return float(np.interp(tm, rt[:n], pitch))


def _pre_toe_off_pitch(
    res: np.ndarray, records: tuple[np.ndarray, ...], side: int, after_heel_strike_s: float
) -> tuple[float, float]:
    """The start (AFO) leg's shank pitch and rate (rad, rad/s) ``after_heel_strike_s`` after
    its heel strike t1 (the model's own), from the kernel's step records (linear
    interpolation). Past the model's toe-off t4 they continue from its end state at constant
    rate (a model whose stance is that much shorter than the measured one is far outside the
    stance band anyway); NaN when the cycle did not get there."""
    t1, t4 = res[_kernel.R_T + 1], res[_kernel.R_T + 4]
    if not (np.isfinite(t1) and np.isfinite(t4)):
        return math.nan, math.nan
    at = t1 + after_heel_strike_s
    knee, hip = 3 * side + 1, 3 * side
    if at >= t4:
        pitch = res[_kernel.R_TH_END + knee] - res[_kernel.R_TH_END + hip]
        rate = res[_kernel.R_THD_END + knee] - res[_kernel.R_THD_END + hip]
        return float(pitch + rate * (at - t4)), float(rate)
    rt, rth, rthd = records[0], records[1], records[2]
    n = min(int(res[_kernel.R_NREC]), rt.shape[0])
    if n < 2 or not rt[0] <= at <= rt[n - 1]:
        return math.nan, math.nan
    return (float(np.interp(at, rt[:n], rth[:n, knee] - rth[:n, hip])),
            float(np.interp(at, rt[:n], rthd[:n, knee] - rthd[:n, hip])))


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
    hs_rate_mode: str = "mean"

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
        # max_phase_time_s), or past the other leg's heel strike (three phases) for the ninth
        # constraint; the kernel stops recording, not integrating, when they are full
        phases = 1.2 if self.targets.shank_pitch_mid_support_deg is None else 3.2
        if self.targets.pre_toe_off_s is not None:
            phases = 4.2  # the whole cycle: the t2 readings come from the last double stance
        nrec = int(phases * self.model_options.max_phase_time_s / self.model_options.dt_s) + 50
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

    def lumped_parameters(self, x: Sequence[float] | np.ndarray) -> Any:
        """The model's :class:`LumpedParameters` of one Eq. 3-15 vector."""
        from app.model.parameters import LumpedParameters

        seed = {n: float(v) for n, v in zip(LUMPED_NAMES, x[N_INITIAL:], strict=True)}
        return LumpedParameters.from_dict(seed_side_to_model(seed, self.afo_side))

    def search_box(self, box: SearchBox) -> SearchBox:
        """``box`` (the pilot's, as :class:`InverseOptions` gives it) for this body: scaled by
        :meth:`SearchBox.similar_to` under ``constants_scaling="similarity"`` (the default),
        as the forward model's constants and the prior are; as given under ``"none"``."""
        if self.model_options.constants_scaling == "similarity":
            return box.similar_to(self.anthropometry)
        return box

    supports_start = True
    """Evaluations may use another t0 pitch and rate than the targets' (``start=``)."""

    def initial_state(
        self, x: Sequence[float] | np.ndarray, start: tuple[float, float] | None = None
    ) -> Any:
        """The model's six-joint :class:`InitialState` of one Eq. 3-15 vector (may raise
        :class:`InputError` when the geometry is infeasible); ``start`` = (pitch deg, rate
        deg/s) at t0 instead of the measured ones."""
        from app.model.state import initial_state_from_shank_pitch

        pitch, rate = start or (self.targets.shank_pitch_deg[0],
                                self.targets.shank_pitch_rate_deg_s[0])
        return initial_state_from_shank_pitch(
            self.anthropometry,
            shank_pitch_deg=float(pitch),
            shank_pitch_rate_deg_s=float(rate),
            back_hip_deg=float(x[0]),
            back_hip_rate_deg_s=float(x[2]),
            back_ankle_deg=float(x[1]),
            back_ankle_rate_deg_s=float(x[3]),
            back_side=self.afo_side,
        )

    def raw(
        self, X: np.ndarray, start: tuple[float, float] | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Kernel results (n, NRES), shank readings (n, 7: pre angle, pre rate, post angle,
        post rate at t1; the pitch between the heel strikes when the targets have the ninth
        constraint; pitch and rate at t1 + stance - ``pre_toe_off_s`` when the targets have it;
        else NaN; rad) and whether the initial geometry was feasible (n,)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        n = X.shape[0]
        TH = np.zeros((n, 6))
        THD = np.zeros((n, 6))
        Ps = np.repeat(self._p_base[None, :], n, axis=0)
        geometry_ok = np.ones(n, dtype=bool)
        for i in range(n):
            try:
                state = self.initial_state(X[i], start)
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
        mid = self.targets.shank_pitch_mid_support_deg is not None
        pre = self.targets.pre_toe_off_s
        for j in np.flatnonzero(geometry_ok):
            _kernel.run_cycle(Ps[j], TH[j], THD[j], side, *rec, RES[j])
            HS[j, :N_HS_PITCH] = _heel_strike_pitch(RES[j], rec, side)
            if mid:
                HS[j, MID_SUPPORT_COLUMN] = _mid_support_pitch(RES[j], rec, side)
            if pre is not None:
                HS[j, PRE_TOE_OFF_COLUMNS] = _pre_toe_off_pitch(
                    RES[j], rec, side, self.targets.stance_time_s - pre)
        return RES, HS, geometry_ok

    def __call__(self, X: np.ndarray, start: tuple[float, float] | None = None) -> Evaluation:
        K = _kernel
        RES, HS, geometry_ok = self.raw(X, start)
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
        if self.targets.pre_toe_off_s is not None:  # read where the IMU's were
            p2, r2 = HS[:, PRE_TOE_OFF_COLUMNS[0]], HS[:, PRE_TOE_OFF_COLUMNS[1]]
        else:  # at the model's own toe-off t4 (the seed's Eq. 3-20, 3-21)
            p2 = th_end[:, 3 * s + 1] - th_end[:, 3 * s]
            r2 = thd_end[:, 3 * s + 1] - thd_end[:, 3 * s]
        columns = [
            t[:, 1] - t[:, 0],
            t[:, 4] - t[:, 1],
            np.degrees(p1),
            np.degrees(r1),
            np.degrees(p2),
            np.degrees(r2),
        ]
        if self.targets.double_stance_2_s is not None:
            columns.append(t[:, 4] - t[:, 3])  # the other leg's heel strike to the AFO toe-off
        if self.targets.shank_pitch_contralateral_hs_deg is not None:
            # the AFO (stance) shank's pitch at the other leg's heel strike
            columns.append(np.degrees(RES[:, K.R_HS_STANCE_PITCH + 1 - s]))
        if self.targets.shank_pitch_mid_support_deg is not None:
            columns.append(np.degrees(HS[:, MID_SUPPORT_COLUMN]))  # the AFO shank between HSs
        features = np.column_stack(columns)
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
    warm_start: Sequence[Any] | None = None,
    options: InverseOptions | None = None,
    model_options: Any = None,
) -> InverseSolution:
    """Solve one cycle's Chapter 3 problem on the forward model (module docstring).

    ``targets``: what the IMU measured (:class:`CycleTargets`); ``afo_side``: the AFO/IMU
    side, whose toe-off starts the cycle. Never raises for an infeasible cycle: see
    :attr:`InverseSolution.feasible` and :attr:`InverseSolution.residuals`.

    With a measured contralateral double stance (:attr:`CycleTargets.double_stance_2_s`) the
    options' ``contralateral`` mode decides (:class:`InverseOptions`); ``extra["contralateral"]``
    says what happened: ``"met"`` (solved with all seven or eight constraints), ``"relaxed"``
    (no point met them all; solved with the seed's six, ``extra["contralateral_residual_s"]``
    and ``extra["contralateral_pitch_residual_deg"]`` the seventh's and eighth's residuals
    there), ``"ignored"``, ``"not met"`` (required and not met) or
    ``"not measured"``. The ninth constraint (:attr:`CycleTargets.shank_pitch_mid_support_deg`)
    is used as the options' ``mid_support`` mode says; ``extra["mid_support_pitch"]`` is
    ``"met"`` / ``"not met"`` (solved with it), ``"relaxed"`` (``"cycle"`` mode, dropped first
    when no point met every constraint), ``"reported"`` (not a constraint of the cycle) or ``"not
    measured"``, with ``extra["mid_support_pitch_residual_deg"]`` its residual at the answer
    when it was not solved with it. With ``unimpaired_step_weight`` != 1 a problem that finds no
    feasible point is solved again with the plain metric (weight 1) before it is reported
    infeasible; ``extra["step_weight"]`` is the weight of the returned answer.
    """

    opts = options or InverseOptions()
    if opts.toe_off_reading == "at_toe_off":
        targets = targets.without_pre_toe_off()
    seven = targets.double_stance_2_s is not None
    nine = targets.shank_pitch_mid_support_deg is not None
    solved = targets
    if nine and opts.mid_support != "cycle":
        solved = targets.without_mid_support()  # the anchors' constraint (or none's)
    # the attempts, in order, until one is feasible: the full problem, then (for "prefer") its
    # relaxations (CycleTargets.relaxed), then (with a weighted step metric) the same with the
    # plain one
    first = targets.without_contralateral() if seven and opts.contralateral == "ignore" else solved
    problems = [first]
    if opts.contralateral == "prefer":
        problems.extend(solved.relaxed())
    weights = [opts.unimpaired_step_weight]
    if opts.unimpaired_step_weight != 1.0:
        weights.append(1.0)
    attempts = [(t, w) for w in weights for t in problems]

    def solve(t: CycleTargets, w: float) -> tuple[InverseSolution, ModelEvaluator]:
        ev = ModelEvaluator(anthropometry, t, k_afo_nm_per_deg=k_afo_nm_per_deg,
                            afo_side=afo_side, model_options=model_options)
        o = opts if w == opts.unimpaired_step_weight else replace(opts, unimpaired_step_weight=w)
        return solve_cycle_with(ev, t, seed=seed, warm_start=warm_start, options=o), ev

    spent, elapsed, by_stage = 0, 0.0, {}
    for k, (t, w) in enumerate(attempts):
        solution, evaluator = solve(t, w)
        spent += solution.n_evaluations
        elapsed += solution.wall_time_s
        stages = solution.extra.get("evaluations_by_stage", {})
        if k == 0:
            by_stage.update(stages)
        else:
            by_stage[f"retry_{k}"] = sum(stages.values())
        if solution.feasible:
            break
    solution.n_evaluations, solution.wall_time_s = spent, elapsed
    solution.extra["evaluations_by_stage"] = by_stage
    solution.extra["step_weight"] = w
    status = "not measured"
    if seven:
        used = t.double_stance_2_s is not None
        status = {"ignore": "ignored",
                  "require": "met" if solution.feasible else "not met",
                  "prefer": "met" if used else "relaxed"}[opts.contralateral]
    mid_status = "not measured"
    if nine:
        if t.shank_pitch_mid_support_deg is not None:
            mid_status = "met" if solution.feasible else "not met"
        elif opts.mid_support == "cycle" and opts.contralateral == "prefer":
            mid_status = "relaxed"
        else:
            mid_status = "reported"  # not a constraint of this cycle, its residual shown
    unsolved = [n for n, v in (("contralateral", status == "relaxed"),
                               ("mid_support", mid_status in ("relaxed", "reported"))) if v]
    if unsolved:
        # the measured constraints this answer was not solved with: their residuals there
        # (one model run)
        probe = ModelEvaluator(anthropometry, targets, k_afo_nm_per_deg=k_afo_nm_per_deg,
                               afo_side=afo_side, model_options=model_options)
        ev = probe(np.asarray(solution.variables)[None, :])
        residual = dict(zip(targets.residual_names, ev.features[0] - targets.measured(),
                            strict=True))

        def report(key: str, name: str) -> None:
            solution.extra[key] = float(residual[name]) if ev.complete[0] else None

        if "contralateral" in unsolved:
            report("contralateral_residual_s", "double_stance_2_s")
            if targets.shank_pitch_contralateral_hs_deg is not None:
                report("contralateral_pitch_residual_deg", "shank_pitch_contralateral_hs_deg")
        if "mid_support" in unsolved:
            report("mid_support_pitch_residual_deg", "shank_pitch_mid_support_deg")
    solution.extra["contralateral"] = status
    solution.extra["mid_support_pitch"] = mid_status
    solution.extra["toe_off_reading"] = (
        "before_toe_off" if targets.pre_toe_off_s is not None else "at_toe_off")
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
