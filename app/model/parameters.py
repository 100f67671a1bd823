"""Lumped muscle parameters (seed Table 3-1, defaults Table 2-2) and model options.

Naming follows the seed: ``k_ijp`` with i = side (1 left, 2 right), j = joint (1 hip, 2 knee),
p = phase (2 double stance, 3 swing); ``r_i32`` is the push-off ankle torque per body mass
(N m/kg) in double stance.

Units. The seed states Nm/deg for ``k_ijp``. Read literally, Table 2-2's 20 Nm/deg hip spring
(1,146 Nm/rad) gives swings under 0.1-0.2 s, not the seed's 0.3-0.45 s; the same numbers read as
Nm/rad reproduce the seed's swing times (docs/model.md, "Units of the lumped parameters", with
the ablation). afogait therefore reads the fitted lumped hip/knee parameters as **N m/rad**
(``ModelOptions.lumped_unit = "nm_per_rad"``; ``"nm_per_deg"`` is the seed's literal reading,
kept as a switch). The AFO stiffness is a physical, bench-measured N m/deg (seed Appendix C)
and is always converted with 180/pi.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Protocol

from app.errors import InputError

LUMPED_NAMES = (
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
LUMPED_RANGE = (0.0, 2500.0)
"""Accepted range of every lumped parameter (k in the lumped unit, r in N m/kg). 2500 since
2026-12-24 (400 since 2026-12-13, 200 before): 2.5 times the body-scaled default double-stance hip
of the heaviest, tallest body of the Table 2-1 ratios (250 kg, 2.3 m: about 1,000 N m/rad,
:func:`default_lumped_parameters`), so that a what-if's minimal adaptation around it (up to 2.1
times, ``app.model.search.ADAPT_MAX_UNITS``) stays valid (measured links at the accepted bounds can
give up to about 1,500, whose adaptation is then clipped here); the inverse mode's box is far inside
it (``app.model.inverse``)."""


CALIBRATED_K_I12 = 200.0
"""Double-stance hip parameter shipped as default (N m/rad), against Table 2-2's 20: with 20
the back knee is straight at toe-off and no near-periodic gait exists (docs/model.md,
"Calibrated defaults"). 200 N m/rad (3.5 N m/deg, the order of the pre-swing hip flexor moment
over the hip extension angle in Winter's data) makes the pilot walk periodically at all three
Table 2-7 conditions (140 until 2026-12-24: :data:`PRIOR_LUMPED_PARAMETERS`)."""

CALIBRATED_K_I13 = 24.0
"""Swing hip parameter shipped as default (N m/rad), against Table 2-2's 20: with k_i12 = 200
it keeps the AFO-side swing of the pilot under 0.55 s at every condition (docs/model.md 4)."""


@dataclass(frozen=True)
class LumpedParameters:
    """Ten lumped muscle parameters (seed Table 3-1). The class defaults are the pilot's forward
    defaults (another body gets them scaled: :func:`default_lumped_parameters`, what ``simulate``,
    ``whatif``, the periodic search and the sensitivity grid use when no parameters are given):
    Table 2-2, except the calibrated double-stance hip k_i12 (:data:`CALIBRATED_K_I12`) and swing
    hip k_i13 (:data:`CALIBRATED_K_I13`); Table 2-2 in :data:`TABLE_2_2_LUMPED_PARAMETERS`; the
    inverse mode's prior in :data:`PRIOR_LUMPED_PARAMETERS`."""

    k_112: float = CALIBRATED_K_I12
    k_122: float = 20.0
    r_132: float = 1.5
    k_113: float = CALIBRATED_K_I13
    k_123: float = 8.0
    k_212: float = CALIBRATED_K_I12
    k_222: float = 20.0
    r_232: float = 1.5
    k_213: float = CALIBRATED_K_I13
    k_223: float = 8.0

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None,
                  defaults: LumpedParameters | None = None) -> LumpedParameters:
        """Missing keys keep their defaults (``defaults``, else the class defaults); unknown
        keys and bad values raise InputError."""
        if d is None:
            return defaults or cls()
        if not isinstance(d, dict):
            raise InputError("lumped parameters must be a JSON object", field="params")
        unknown = sorted(set(d) - set(LUMPED_NAMES))
        if unknown:
            raise InputError(
                f"unknown lumped parameter(s) {', '.join(unknown)}; allowed: "
                + ", ".join(LUMPED_NAMES),
                field=unknown[0],
            )
        values: dict[str, float] = {}
        lo, hi = LUMPED_RANGE
        for name, value in d.items():
            if isinstance(value, bool):
                value = None
            try:
                x = float(value)
            except (TypeError, ValueError):
                raise InputError(f"must be a number in [{lo:g}, {hi:g}]", field=name) from None
            if not math.isfinite(x) or not lo <= x <= hi:
                raise InputError(
                    f"{value!r} is outside the allowed range [{lo:g}, {hi:g}]", field=name
                )
            values[name] = x
        return replace(defaults, **values) if defaults is not None else cls(**values)

    def to_dict(self) -> dict[str, float]:
        """The ten parameters by their Table 3-1 names."""
        return asdict(self)

    @classmethod
    def same_on_both_sides(cls, k_i12: float, k_i22: float, r_i32: float, k_i13: float,
                           k_i23: float) -> LumpedParameters:
        """One side's five parameters for both sides (the inverse of :meth:`side`)."""
        five = (float(k_i12), float(k_i22), float(r_i32), float(k_i13), float(k_i23))
        names = ("k_{}12", "k_{}22", "r_{}32", "k_{}13", "k_{}23")
        return cls(**{n.format(i): v for i in (1, 2) for n, v in zip(names, five, strict=True)})

    def side(self, side: int) -> tuple[float, float, float, float, float]:
        """(k_i12, k_i22, r_i32, k_i13, k_i23) of side 1 (left) or 2 (right)."""
        d = self.to_dict()
        return (d[f"k_{side}12"], d[f"k_{side}22"], d[f"r_{side}32"], d[f"k_{side}13"],
                d[f"k_{side}23"])


DEFAULT_LUMPED_PARAMETERS = LumpedParameters()
"""The forward mode's defaults: Table 2-2 except k_i12 = 200 and k_i13 = 24 N m/rad, the same on
both sides (``docs/examples/lumped_all_conditions.json`` for ``--params``): the pilot walks
periodically and plausibly at all three Table 2-7 conditions (E 0.39 / 0.35 / 1.02 at 0 / 3.4 /
6.9 N m/deg) with the seed's AFO trend and 90 % of the pilot grid's completions are plausible
(docs/model.md 4, "Calibrated defaults", 5.1, 5.3). The pilot's numbers: other bodies get them
scaled by :func:`default_lumped_parameters` (16 of 21 body-condition pairs of seven bodies
periodic, 12 unscaled; docs/model.md 4, "Body-size scaling of the defaults")."""
ALL_CONDITIONS_LUMPED_PARAMETERS = DEFAULT_LUMPED_PARAMETERS
"""The name of the defaults before they became the defaults (2026-12-24)."""
PRIOR_LUMPED_PARAMETERS = LumpedParameters(k_112=140.0, k_212=140.0, k_113=20.0, k_213=20.0)
"""Table 2-2 except k_i12 = 140 N m/rad (the defaults until 2026-12-24;
``docs/examples/lumped_prior.json`` for ``--params``): the inverse mode's
prior for the pilot (other bodies get it scaled: :func:`prior_lumped_parameters`, the lumped
half of ``app.model.inverse.prior_vector``, where every session's anchor search starts, and
the parameters ``afogait synth`` draws its cycles around). Not the forward
defaults: under them every body of the round trip walks without an AFO in a chained session
(under the defaults the no-AFO gaits of the 1.62 m and 1.70 m bodies are not periodic enough
to chain, and the round trip regressed when both roles took the defaults: docs/model.md 4), but
the pilot's AFO gaits are not periodic (E 4.74 / 12.65 at 3.4 / 6.9 N m/deg)."""
TABLE_2_2_LUMPED_PARAMETERS = LumpedParameters(k_112=20.0, k_212=20.0, k_113=20.0, k_213=20.0)
"""The seed's Table 2-2 values, for comparison and the seed-structure switch."""

REFERENCE_BODY_MASS_KG = 68.4
"""Body mass of the body the forward defaults were calibrated on: the pilot of Table 2-1."""
REFERENCE_LEG_LENGTH_M = 0.41 + 0.40 + 0.07
"""The pilot's leg, hip to ground (upper leg + lower leg + ankle height, Table 2-1, summed as
``Anthropometry.leg_length_m`` sums them, so the pilot's scale factor is exactly 1), m."""
LUMPED_SCALINGS = ("similarity", "none")
"""How the forward defaults follow the body (:func:`default_lumped_parameters`)."""


class _Body(Protocol):
    """What the scaling reads of an ``Anthropometry`` (frozen: read-only attributes)."""

    @property
    def body_mass_kg(self) -> float: ...
    @property
    def leg_length_m(self) -> float: ...


def similarity_ratios(body: _Body) -> tuple[float, float]:
    """(lambda, mu): the body's leg (hip to ground) and mass over the pilot's, the reference of
    the calibrated defaults; exactly (1, 1) for the pilot."""
    return (body.leg_length_m / REFERENCE_LEG_LENGTH_M,
            body.body_mass_kg / REFERENCE_BODY_MASS_KG)


def default_lumped_parameters(body: _Body, scaling: str = "similarity") -> LumpedParameters:
    """The forward mode's default lumped parameters for ``body`` (an ``Anthropometry``).

    ``"similarity"`` (the default since 2026-12-24): :data:`DEFAULT_LUMPED_PARAMETERS`, which
    were calibrated on the pilot, scaled to the body by dynamic similarity
    (:func:`similar_lumped_parameters`). A body that is the pilot scaled by (lambda, mu) then
    walks the pilot's joint angles on a time axis stretched by sqrt(lambda)
    (``tests/unit/model/test_body_scaling.py``). The pilot gets the defaults exactly.
    ``"none"``: the same numbers for every body, as the seed applied Table 2-2 (docs/model.md
    4, "Body-size scaling of the defaults").

    Derivation note: the seed gives one set (Table 2-2) and fits a set per cycle in the inverse
    mode; the scaling is afogait's (the inverse prior follows the body the same way:
    :func:`prior_lumped_parameters`)."""
    return similar_lumped_parameters(DEFAULT_LUMPED_PARAMETERS, body, scaling)


def prior_lumped_parameters(body: _Body, scaling: str = "similarity") -> LumpedParameters:
    """The inverse mode's prior lumped parameters for ``body``: :data:`PRIOR_LUMPED_PARAMETERS`
    (the pilot's) scaled by :func:`similar_lumped_parameters` (``"similarity"``, the default
    since 2026-12-24, with ``ModelOptions.constants_scaling``) or as given (``"none"``). The
    lumped half of ``app.model.inverse.prior_vector`` and what ``afogait synth`` draws its
    cycles around."""
    return similar_lumped_parameters(PRIOR_LUMPED_PARAMETERS, body, scaling)


def similar_lumped_parameters(params: LumpedParameters, body: _Body,
                              scaling: str = "similarity") -> LumpedParameters:
    """``params`` (the pilot's) for ``body`` under ``scaling`` (:data:`LUMPED_SCALINGS`).

    ``"similarity"``: gravity's torque on a link scales as m g L, so springs that keep the
    pilot's motion for a body with mu times the mass and lambda times the leg
    (:func:`similarity_ratios`) scale as mu lambda (k_ijp, N m/rad) and the push-off torque
    r_i32 M0 too, i.e. r_i32 (N m/kg) as lambda. ``"none"``: ``params`` unchanged."""
    if scaling not in LUMPED_SCALINGS:
        raise InputError(f"{scaling!r} is not one of {', '.join(LUMPED_SCALINGS)}",
                         field="lumped_scaling")
    if scaling == "none":
        return params
    length, mass = similarity_ratios(body)
    torque = mass * length
    return LumpedParameters(**{
        name: value * (length if name.startswith("r") else torque)
        for name, value in params.to_dict().items()
    })


def lumped_parameters_for(body: _Body, values: dict[str, Any] | None = None, *,
                          scaling: str = "similarity") -> LumpedParameters:
    """``values`` (Table 3-1 names, as ``--params`` or an API request gives them) over the
    body's defaults (:func:`default_lumped_parameters`): a missing key keeps the body's
    default."""
    return LumpedParameters.from_dict(values, defaults=default_lumped_parameters(body, scaling))


@dataclass(frozen=True)
class ModelOptions:
    """Mechanisms added to the seed's printed structure, each with a switch back.

    Defaults are the walking model of docs/model.md; :meth:`seed_structure` turns every
    addition off (the seed's literal reading).
    """

    lumped_unit: str = "nm_per_rad"
    """"nm_per_rad" (default) or "nm_per_deg" (seed literal) for k_ijp; AFO stays N m/deg."""
    knee_stop_k_nm_per_rad: float = 1000.0
    """One-sided knee extension stop (swing and double-stance back knee); 0 = none (seed)."""
    knee_stop_c_nms_per_rad: float = 20.0
    """Damping of the knee extension stop (acts only while the knee is hyperextended)."""
    knee_stop_ramp_deg: float = 0.0
    """The stop engages over this hyperextension angle (spring quadratic, damping ramped in)
    so its torque is continuous; 0 = the hard switch (the damping torque jumps at 0 deg)."""
    knee_stop_push_only: bool = False
    """True: the stop's spring-damper torque is clamped at zero, so it pushes the knee out of
    hyperextension and never holds it there (a non-adhesive contact, as a physical stop is).
    False (the default until it is re-validated, docs/model.md 4, addition 2): while the knee
    is hyperextended the damper also resists its leaving the stop, and a knee flexing out at
    150-200 deg/s (a back knee at toe-off, just past straight) is pulled back by up to 60 N m
    for the first 10-20 ms of the swing."""
    swing_knee_rest_deg: float = 0.0
    """Rest angle of the swing knee spring k_i23; 0 = the seed (default since 2026-12-13; 30 deg
    was tried for foot clearance and keeps the gait from being periodic, docs/model.md 5.5)."""
    push_off_fade_deg: float = 20.0
    """Push-off torque r*M0*max(0, 1 + theta_3/fade); 0 = constant r*M0 (seed Eq. 2-4)."""
    gastrocnemius_knee_ratio: float = 0.0
    """A biarticular (gastrocnemius) share of the push-off: in double stance the back knee gets
    a FLEXING torque equal to this ratio times the active push-off torque r_i32 M0 fade (seed
    Eq. 2-4 with the fade of ``push_off_fade_deg``; not the AFO's passive spring, which spans
    only the ankle), added to the back knee's k_i22 spring, so the knee torque reported for the
    work and impulse bookkeeping is their sum. In [0, 1]; 0 = off (the seed, the default).
    Evidence for the mechanism: in pre-swing the gastrocnemius accelerates the knee into
    flexion and initiates swing while the soleus supports the trunk (Neptune, Kautz & Zajac
    2001, J Biomech 34:1387); with its knee moment arm about half its ankle moment arm and a
    large share of the plantar-flexor force, 0.1-0.5 is the plausible range."""
    push_off_rise_s: float = 0.0
    """The active push-off r_i32 M0 fade rises linearly from zero at the heel strike that
    starts the double stance to its full value this many seconds later (then stays), instead
    of acting in full from the strike's first instant; the AFO spring, passive, is not ramped.
    In [0, 0.5] s; 0 = off (seed Eq. 2-4, the default). Scaled with the body's clock like the
    other time constants (``constants_scaling``). Evidence for trying it: the back toe carries
    about the back ankle's torque over the toe lever, so the full push-off from the strike on
    puts 0.9 body weights on the back toe at once and the front foot must pull
    (docs/model.md 6); the plantar flexors' force builds up over tens of ms (activation), and
    the front leg needs the loading response's time to take the weight. Tried on 2026-12-25
    and not kept: 30 ms costs the no-AFO gait its periodicity and takes 9-33 N off the AFO
    conditions' worst front-foot force (docs/model.md 4, addition 13)."""
    swing_ankle_tau_s: float = 0.0
    """Swing ankle returns to neutral, critically damped, with this time constant (from its
    toe-off angle and rate, so no jump); 0 = the seed's instant neutral ankle (a jump), the
    default since 2026-12-13. Scaled with the body's clock like the other time constants
    (``constants_scaling``; it was not until 2026-12-25)."""
    swing_ankle_target_deg: float = 0.0
    """Swing-ankle angle the return converges to (dorsiflexion positive; 0 = neutral, the
    seed). A dorsiflexed target lifts the toe in mid-swing (foot clearance)."""
    heel_strike: str = "foot_flat"
    """"foot_flat" (default, the seed's flat front foot in double stance): heel strike when
    the swing ankle comes down to ankle height after mid-swing, i.e. when the foot, laid flat,
    touches; the foot pitch is then set flat (a foot-pitch jump, reported as a transition
    residual). "heel_rocker": heel contact, the leg rolls over the heel (ankle locked) until
    the foot is flat, then a plastic forefoot impact (evaluated, walks less: docs/model.md)."""
    impact: str = "continuity"
    """Heel-strike / foot-flat velocity map: "plastic" (momentum projection onto the new
    contact constraints) or "continuity" (joint rates kept, only constraint-violating rates
    removed: the seed's continuity assumption Eq. 2-11 as far as the constraints allow; the
    default since 2026-12-13, under which the pilot's no-AFO gait is periodic)."""
    continuity_hip_metric: str = "leg_lengths"
    """How the continuity map (``impact="continuity"``) weighs the hip's velocity change
    against the segments' rate changes in the one norm it minimises. "leg_lengths" (the default
    since 2026-12-24): the hip's velocity in leg lengths per second (hip to ground), the norm in
    1/s throughout and the map the same for a dynamically similar body. "metres" (the map until
    then): the hip's velocity in m/s added to rates in rad/s, so the map depends on the unit of
    length and differs for a body of another size (docs/model.md 3, "Events and
    transitions")."""
    heel_strike_guard: str = "past_stance_ankle"
    """When a swing foot reaching the ground counts as a heel strike. "past_stance_ankle"
    (default, the prototype's "after mid-swing"): once the swing ankle is ahead of the stance
    ankle. "ahead_of_hip": once it is ahead of the hip, as at a human initial contact; a foot
    that reaches the ground under or behind the body is a scuff (reported as negative
    clearance), not a strike (docs/model.md 4, addition 10)."""
    afo_landing: str = "instant"
    """How the AFO spring meets the flat-foot heel strike. The swing ankle is neutral, and
    laying the foot flat at heel strike turns the AFO-side ankle to -phi_S (about 20 deg of
    plantarflexion) in no time, so "instant" (the seed's flat front foot, taken literally)
    creates the spring energy k_AFO theta**2 / 2 from nothing: about 12 J per AFO-side step at
    3.4 N m/deg and 24 J at 6.9 for a 20 deg landing (33 J measured at the pilot's 6.9 N m/deg
    search state, docs/model.md 4, addition 9). "energy_balanced" takes that energy from the
    kinetic energy at the strike (all rates scaled by one factor, which keeps the contacts):
    the loading response, in which the body's forward motion lowers the foot against the AFO,
    condensed into the impact. A landing the kinetic energy cannot pay for ends the gait."""
    stance_heel_off: bool = False
    """True: in single stance the flat stance foot rolls onto its toe (heel off) when its heel's
    vertical ground force reaches zero, i.e. when the ankle's torque has moved the centre of
    pressure to the toe (``app.model.dynamics.stance_heel_force``); the leg then goes on over
    the toe with the ankle locked at its heel-off angle, and the double stance that the other
    heel's strike starts has the back heel up. The ankle's only torque in single stance is the
    AFO's, so without an AFO the heel does not come off. False (the default, the seed): the
    stance foot stays flat until the other heel strikes (docs/model.md 6)."""
    hip_torque: str = "world"
    """"world": hip springs act against the vertical (seed Eq. 2-5); "between_legs": the
    reaction acts on the other thigh (a massless pelvis)."""
    max_leg_angle_deg: float = 70.0
    """The stance/front leg falling past this angle from the vertical ends the gait (fall)."""
    max_phase_time_s: float = 1.0
    """A phase lasting longer than this ends the gait (no event). 1.0 s since 2026-12-13 (was
    1.5): no swing or double stance of a walking gait lasts a second (the periodic gait's
    longest phase is 0.5 s), and cutting hopeless states sooner makes the grid 27 % faster."""
    dt_s: float = 0.002
    """Fixed step of the compiled RK4 integrator (events located by regula falsi)."""
    baumgarte_per_s: float = 40.0
    """Constraint stabilisation rate (Baumgarte)."""
    constants_scaling: str = "similarity"
    """How the dimensional constants above follow the body. "similarity" (the default since
    2026-12-24: docs/model.md 4, "The model's own constants scaled too"): they are the pilot's
    and are scaled to the body as dynamic similarity asks (with lambda, mu =
    :func:`similarity_ratios`: the knee stop's spring x mu lambda, its damper x mu
    lambda^1.5, the integrator step and the phase-time cap x sqrt(lambda), the Baumgarte rate
    / sqrt(lambda)), and the periodic-state search's rate bounds, coarse batch and step units
    (``app.model.search``) / sqrt(lambda), the swing-ankle return's and the push-off rise's
    times x sqrt(lambda); with the body-scaled lumped defaults a body that is
    the pilot scaled is then exactly the pilot on a clock stretched by sqrt(lambda). The
    inverse mode follows the same switch: its prior (``app.model.inverse.prior_vector``,
    :func:`prior_lumped_parameters`) and its search box (``SearchBox.similar_to``) are the
    pilot's scaled to the body, and ``afogait synth`` draws around the scaled prior.
    "none" (the default until 2026-12-24): every constant, prior and box as given, for every
    body. The pilot's results are the same under both."""

    def __post_init__(self) -> None:
        choices = {
            "lumped_unit": ("nm_per_rad", "nm_per_deg"),
            "heel_strike": ("heel_rocker", "foot_flat"),
            "impact": ("plastic", "continuity"),
            "continuity_hip_metric": ("leg_lengths", "metres"),
            "afo_landing": ("instant", "energy_balanced"),
            "heel_strike_guard": ("past_stance_ankle", "ahead_of_hip"),
            "hip_torque": ("world", "between_legs"),
            "constants_scaling": ("none", "similarity"),
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise InputError(
                    f"{getattr(self, name)!r} is not one of {', '.join(allowed)}", field=name
                )
        for name in ("knee_stop_push_only", "stance_heel_off"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"{getattr(self, name)!r} must be true or false", field=name)
        for f in fields(self):
            if f.type in ("float",) or isinstance(getattr(self, f.name), float):
                v = getattr(self, f.name)
                if not math.isfinite(v) or v < 0:
                    raise InputError(f"{v!r} must be a finite number >= 0", field=f.name)
        if not 0.0 <= self.gastrocnemius_knee_ratio <= 1.0:
            raise InputError(f"{self.gastrocnemius_knee_ratio!r} is outside [0, 1]",
                             field="gastrocnemius_knee_ratio")
        if not self.push_off_rise_s <= 0.5:
            raise InputError(f"{self.push_off_rise_s!r} is outside [0, 0.5] s",
                             field="push_off_rise_s")
        if not 1e-5 <= self.dt_s <= 0.005:
            raise InputError(f"{self.dt_s!r} is outside [1e-05, 0.005] s", field="dt_s")

    @classmethod
    def seed_continuity(cls, **overrides: Any) -> ModelOptions:
        """The defaults: the walking model with the seed's own swing and heel-strike choices
        (swing-knee rest 0, the neutral swing ankle applied at toe-off, the continuity map
        Eq. 2-11 at heel strike); the lumped units, knee stop and push-off fade stay. Under it
        the pilot's no-AFO gait is periodic (E 0.5, docs/model.md 5.5); with an AFO it is not
        (E 5 at 3.4 N m/deg, 15 at 6.9)."""
        base = cls(swing_knee_rest_deg=0.0, swing_ankle_tau_s=0.0, impact="continuity")
        return replace(base, **overrides)

    @classmethod
    def plastic_walker(cls, **overrides: Any) -> ModelOptions:
        """The defaults before 2026-12-13 (swing-knee rest 30 deg, 50 ms swing-ankle return,
        plastic heel-strike impact): kept for comparison; no periodic gait (docs/model.md 5.3)."""
        base = cls(swing_knee_rest_deg=30.0, swing_ankle_tau_s=0.05, impact="plastic",
                   max_phase_time_s=1.5)
        return replace(base, **overrides)

    @classmethod
    def seed_structure(cls, **overrides: Any) -> ModelOptions:
        """Every addition switched off: the seed's printed structure, consistently derived."""
        base = cls(
            lumped_unit="nm_per_deg",
            knee_stop_k_nm_per_rad=0.0,
            knee_stop_c_nms_per_rad=0.0,
            swing_knee_rest_deg=0.0,
            push_off_fade_deg=0.0,
            swing_ankle_tau_s=0.0,
            heel_strike="foot_flat",
            impact="continuity",
        )
        return replace(base, **overrides)

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> ModelOptions:
        """Options by field name (a JSON object); unknown names, and values of the wrong JSON
        type (a number option given a string, ``true`` or null; a choice given a non-string),
        raise InputError naming the option."""
        if d is None:
            return cls()
        if not isinstance(d, dict):
            raise InputError("model options must be a JSON object of options by name",
                             field="options")
        if not d:
            return cls()
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(map(str, d)) - names)
        if unknown:
            raise InputError(
                f"unknown model option(s) {', '.join(unknown)}; allowed: "
                + ", ".join(sorted(names)),
                field=unknown[0],
            )
        values = dict(d)
        for f in fields(cls):
            if f.name not in values:
                continue
            v = values[f.name]
            if f.type == "float":
                if isinstance(v, bool) or not isinstance(v, int | float):
                    raise InputError(f"{json.dumps(v, default=repr)} is not a number", field=f.name)
                values[f.name] = float(v)
            elif f.type == "str" and not isinstance(v, str):
                raise InputError(f"{json.dumps(v, default=repr)} is not a string", field=f.name)
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


DEFAULT_OPTIONS = ModelOptions()
