"""Link lengths and masses of the planar link system (seed Section 2.2, Eq. 2-1, 2-2).

Male ratios: seed Table 2-1 (lengths from ANSUR II, masses from Drillis and Contini).
Female ratios: the Table 2-1 male ratios scaled, segment by segment, by the female/male ratio
of de Leva (1996), "Adjustments to Zatsiorsky-Seluyanov's segment inertia parameters",
J. Biomech. 29(9):1223-1230, Table 4 (lengths as a fraction of stature: thigh 0.2124 vs 0.2425,
shank 0.2492 vs 0.2493, foot 0.1316 vs 0.1482; mass fractions: thigh 14.78 vs 14.16 %, shank
4.81 vs 4.33 %, foot 1.29 vs 1.37 %). The upper body (point mass at the hip) takes the rest of
the body mass, as Table 2-1's 0.62 does for males. See docs/model.md, "Anthropometry".

Foot geometry (seed Fig. 2-2b, rocker model): the ankle sits ``ankle_height_m`` above the sole;
the heel is ``heel_length_m`` behind the ankle's ground projection and the toe
``midfoot_m + forefoot_m`` in front of it; ``foot_length_m`` is heel + mid-foot + forefoot.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from app.errors import InputError

MALE_LENGTH_RATIOS: dict[str, float] = {
    "upper_leg": 0.257,
    "lower_leg": 0.229,
    "ankle_height": 0.042,
    "forefoot": 0.026,
    "midfoot": 0.1,
    "heel": 0.03,
}
"""Seed Table 2-1, l_i (fraction of stature)."""

MALE_MASS_RATIOS: dict[str, float] = {
    "upper_leg": 0.132,
    "lower_leg": 0.044,
    "foot": 0.014,
    "upper_body": 0.62,
}
"""Seed Table 2-1, m_i (fraction of body mass)."""

_DE_LEVA_FEMALE_OVER_MALE_LENGTH = {
    "upper_leg": (368.5 / 1735.0) / (422.2 / 1741.0),
    "lower_leg": (432.3 / 1735.0) / (434.0 / 1741.0),
    "foot": (228.3 / 1735.0) / (258.1 / 1741.0),
}
_DE_LEVA_FEMALE_OVER_MALE_MASS = {
    "upper_leg": 14.78 / 14.16,
    "lower_leg": 4.81 / 4.33,
    "foot": 1.29 / 1.37,
}

FEMALE_LENGTH_RATIOS: dict[str, float] = {
    "upper_leg": MALE_LENGTH_RATIOS["upper_leg"] * _DE_LEVA_FEMALE_OVER_MALE_LENGTH["upper_leg"],
    "lower_leg": MALE_LENGTH_RATIOS["lower_leg"] * _DE_LEVA_FEMALE_OVER_MALE_LENGTH["lower_leg"],
    "ankle_height": MALE_LENGTH_RATIOS["ankle_height"],
    "forefoot": MALE_LENGTH_RATIOS["forefoot"] * _DE_LEVA_FEMALE_OVER_MALE_LENGTH["foot"],
    "midfoot": MALE_LENGTH_RATIOS["midfoot"] * _DE_LEVA_FEMALE_OVER_MALE_LENGTH["foot"],
    "heel": MALE_LENGTH_RATIOS["heel"] * _DE_LEVA_FEMALE_OVER_MALE_LENGTH["foot"],
}
"""Table 2-1 male ratios scaled by de Leva (1996) female/male ratios (ankle height unscaled)."""

_f_thigh = MALE_MASS_RATIOS["upper_leg"] * _DE_LEVA_FEMALE_OVER_MALE_MASS["upper_leg"]
_f_shank = MALE_MASS_RATIOS["lower_leg"] * _DE_LEVA_FEMALE_OVER_MALE_MASS["lower_leg"]
_f_foot = MALE_MASS_RATIOS["foot"] * _DE_LEVA_FEMALE_OVER_MALE_MASS["foot"]
FEMALE_MASS_RATIOS: dict[str, float] = {
    "upper_leg": _f_thigh,
    "lower_leg": _f_shank,
    "foot": _f_foot,
    "upper_body": 1.0 - 2.0 * (_f_thigh + _f_shank + _f_foot),
}

STATURE_RANGE_M = (1.0, 2.3)
BODY_MASS_RANGE_KG = (20.0, 250.0)
SEXES = ("male", "female")
# measured link lengths as a fraction of stature, and link masses as a fraction of body mass
_LENGTH_FRACTION_RANGE = {
    "upper_leg_m": (0.15, 0.35),
    "lower_leg_m": (0.15, 0.35),
    "ankle_height_m": (0.02, 0.09),
    "heel_length_m": (0.01, 0.06),
    "forefoot_m": (0.005, 0.06),
    "midfoot_m": (0.04, 0.16),
    "foot_length_m": (0.08, 0.22),
}
_MASS_FRACTION_RANGE = {
    "upper_leg_kg": (0.05, 0.25),
    "lower_leg_kg": (0.02, 0.10),
    "foot_kg": (0.005, 0.04),
    "upper_body_kg": (0.40, 0.80),
}
MASS_SUM_TOLERANCE = 0.05
"""Measured segment masses (two legs + upper body) must add to the body mass within 5 %."""
FOOT_LENGTH_TOLERANCE_M = 0.005
"""A measured foot length given with all three of its parts must equal their sum within this."""
MEASURED_LENGTHS: tuple[str, ...] = (
    "upper_leg_m", "lower_leg_m", "ankle_height_m", "heel_length_m", "forefoot_m", "midfoot_m",
)
"""The link lengths of :meth:`Anthropometry.from_measured`; a missing one is the sex's Table
2-1 ratio times stature."""
_FOOT_PARTS = ("heel_length_m", "midfoot_m", "forefoot_m")


def _check_range(field: str, value: Any, lo: float, hi: float, unit: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"must be a number in [{lo:g}, {hi:g}] {unit}", field=field) from None
    if not math.isfinite(x) or not lo <= x <= hi:
        raise InputError(
            f"{value!r} is outside the allowed range [{lo:g}, {hi:g}] {unit}", field=field
        )
    return x


def _check_sex(sex: Any) -> str:
    s = str(sex).strip().lower() if sex is not None else ""
    if s in ("m", "f"):
        s = {"m": "male", "f": "female"}[s]
    if s not in SEXES:
        raise InputError(f"{sex!r} is not one of 'male', 'female'", field="sex")
    return s


@dataclass(frozen=True)
class Anthropometry:
    """Link lengths (m) and masses (kg) of one subject (seed Table 2-1 / Table 3-4)."""

    stature_m: float
    body_mass_kg: float
    sex: str
    upper_leg_m: float
    lower_leg_m: float
    ankle_height_m: float
    foot_length_m: float
    heel_length_m: float
    forefoot_m: float
    midfoot_m: float
    upper_leg_kg: float
    lower_leg_kg: float
    foot_kg: float
    upper_body_kg: float
    source: str = "ratios"

    @property
    def toe_length_m(self) -> float:
        """Ankle ground projection to toe (mid-foot + forefoot), m."""
        return self.midfoot_m + self.forefoot_m

    @property
    def leg_length_m(self) -> float:
        """Hip to ground with the foot flat (upper leg + lower leg + ankle height), m."""
        return self.upper_leg_m + self.lower_leg_m + self.ankle_height_m

    @classmethod
    def from_measured(
        cls,
        *,
        stature_m: float,
        body_mass_kg: float,
        sex: str,
        upper_leg_m: float | None = None,
        lower_leg_m: float | None = None,
        ankle_height_m: float | None = None,
        heel_length_m: float | None = None,
        forefoot_m: float | None = None,
        midfoot_m: float | None = None,
        foot_length_m: float | None = None,
        upper_leg_kg: float | None = None,
        lower_leg_kg: float | None = None,
        foot_kg: float | None = None,
        upper_body_kg: float | None = None,
    ) -> Anthropometry:
        """Measured link lengths (and optionally masses), the seed's Table 3-4 form.

        A length left out is the sex's Table 2-1 ratio times stature (as
        :func:`anthropometry_from_stature`), so a partial measurement (say upper leg, lower
        leg and ankle height) is completed; ``source`` is then ``"measured+ratios"``. A
        measured ``foot_length_m`` (heel to toe) is split into the foot parts not given, in
        their Table 2-1 proportions; given with all three it must equal their sum within
        :data:`FOOT_LENGTH_TOLERANCE_M`. Missing masses come from the sex's mass ratios. Every
        value is range-checked against stature/body mass; the masses must add up to the body
        mass within 5 %.
        """
        stature = _check_range("stature_m", stature_m, *STATURE_RANGE_M, "m")
        mass = _check_range("body_mass_kg", body_mass_kg, *BODY_MASS_RANGE_KG, "kg")
        sex_n = _check_sex(sex)
        length_ratios = MALE_LENGTH_RATIOS if sex_n == "male" else FEMALE_LENGTH_RATIOS

        def ratio(name: str) -> float:
            return length_ratios[name.removesuffix("_m").removesuffix("_length")]

        def check_length(name: str, value: Any) -> float:
            lo, hi = _LENGTH_FRACTION_RANGE[name]
            unit = f"m ({lo:g}-{hi:g} x stature_m {stature:g} m)"
            return _check_range(name, value, lo * stature, hi * stature, unit)

        lengths = {
            "upper_leg_m": upper_leg_m,
            "lower_leg_m": lower_leg_m,
            "ankle_height_m": ankle_height_m,
            "heel_length_m": heel_length_m,
            "forefoot_m": forefoot_m,
            "midfoot_m": midfoot_m,
        }
        checked: dict[str, float] = {
            name: check_length(name, value) for name, value in lengths.items() if value is not None
        }
        if foot_length_m is not None:
            foot = check_length("foot_length_m", foot_length_m)
            parts = [k for k in _FOOT_PARTS if k not in checked]
            rest = foot - sum(checked.get(k, 0.0) for k in _FOOT_PARTS)
            if not parts:
                if abs(rest) > FOOT_LENGTH_TOLERANCE_M:
                    raise InputError(
                        f"foot_length_m {foot:g} m differs from heel_length_m + midfoot_m + "
                        f"forefoot_m = {foot - rest:.3f} m by more than "
                        f"{FOOT_LENGTH_TOLERANCE_M * 1000:g} mm",
                        field="foot_length_m",
                    )
            else:
                weight = sum(ratio(k) for k in parts)
                for k in parts:
                    share = rest * ratio(k) / weight
                    lo, hi = _LENGTH_FRACTION_RANGE[k]
                    if not lo * stature <= share <= hi * stature:
                        raise InputError(
                            f"foot_length_m {foot:g} m leaves {share:.3f} m for {k} (the foot "
                            f"parts not given share heel to toe in their Table 2-1 "
                            f"proportions), outside its allowed range "
                            f"[{lo * stature:.3g}, {hi * stature:.3g}] m",
                            field="foot_length_m",
                        )
                    checked[k] = share
        completed = [k for k in MEASURED_LENGTHS if k not in checked]
        for name in completed:
            checked[name] = ratio(name) * stature
        checked = {name: checked[name] for name in MEASURED_LENGTHS}
        ratios = MALE_MASS_RATIOS if sex_n == "male" else FEMALE_MASS_RATIOS
        masses = {
            "upper_leg_kg": upper_leg_kg,
            "lower_leg_kg": lower_leg_kg,
            "foot_kg": foot_kg,
            "upper_body_kg": upper_body_kg,
        }
        for name, given in masses.items():
            value = ratios[name[:-3]] * mass if given is None else given
            lo, hi = _MASS_FRACTION_RANGE[name]
            checked[name] = _check_range(name, value, lo * mass, hi * mass, "kg")
        total = checked["upper_body_kg"] + 2.0 * (
            checked["upper_leg_kg"] + checked["lower_leg_kg"] + checked["foot_kg"]
        )
        if abs(total - mass) > MASS_SUM_TOLERANCE * mass:
            raise InputError(
                f"segment masses add up to {total:.1f} kg (upper body + 2 x (upper leg + lower "
                f"leg + foot)); must be within 5 % of body_mass_kg = {mass:g} kg, i.e. "
                f"[{(1 - MASS_SUM_TOLERANCE) * mass:.1f}, {(1 + MASS_SUM_TOLERANCE) * mass:.1f}]",
                field="upper_body_kg",
            )
        return cls(
            stature_m=stature,
            body_mass_kg=mass,
            sex=sex_n,
            foot_length_m=checked["heel_length_m"] + checked["midfoot_m"] + checked["forefoot_m"],
            source="measured+ratios" if completed else "measured",
            **checked,
        )

    def to_dict(self) -> dict[str, Any]:
        """All fields (the ``simulate`` JSON ``anthropometry`` object)."""
        d = asdict(self)
        d["toe_length_m"] = self.toe_length_m
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Anthropometry:
        """Inverse of :meth:`to_dict` (re-validated as measured values)."""
        keys = [
            "stature_m", "body_mass_kg", "sex", "upper_leg_m", "lower_leg_m", "ankle_height_m",
            "heel_length_m", "forefoot_m", "midfoot_m", "upper_leg_kg", "lower_leg_kg",
            "foot_kg", "upper_body_kg",
        ]
        missing = [k for k in keys[:9] if k not in d]
        if missing:
            raise InputError(f"missing {', '.join(missing)}", field=missing[0])
        return cls.from_measured(**{k: d[k] for k in keys if k in d})


def anthropometry_from_stature(stature_m: float, mass_kg: float, sex: str) -> Anthropometry:
    """Link lengths and masses from stature and body mass (seed Eq. 2-1, 2-2, Table 2-1)."""
    stature = _check_range("stature_m", stature_m, *STATURE_RANGE_M, "m")
    mass = _check_range("mass_kg", mass_kg, *BODY_MASS_RANGE_KG, "kg")
    sex_n = _check_sex(sex)
    lr = MALE_LENGTH_RATIOS if sex_n == "male" else FEMALE_LENGTH_RATIOS
    mr = MALE_MASS_RATIOS if sex_n == "male" else FEMALE_MASS_RATIOS
    heel = lr["heel"] * stature
    mid = lr["midfoot"] * stature
    fore = lr["forefoot"] * stature
    return Anthropometry(
        stature_m=stature,
        body_mass_kg=mass,
        sex=sex_n,
        upper_leg_m=lr["upper_leg"] * stature,
        lower_leg_m=lr["lower_leg"] * stature,
        ankle_height_m=lr["ankle_height"] * stature,
        foot_length_m=heel + mid + fore,
        heel_length_m=heel,
        forefoot_m=fore,
        midfoot_m=mid,
        upper_leg_kg=mr["upper_leg"] * mass,
        lower_leg_kg=mr["lower_leg"] * mass,
        foot_kg=mr["foot"] * mass,
        upper_body_kg=mr["upper_body"] * mass,
        source="ratios",
    )


def pilot_subject() -> Anthropometry:
    """The pilot male of seed Table 2-1 (measured lengths, 178 cm, 68.4 kg)."""
    return Anthropometry.from_measured(
        stature_m=1.78,
        body_mass_kg=68.4,
        sex="male",
        upper_leg_m=0.41,
        lower_leg_m=0.40,
        ankle_height_m=0.07,
        heel_length_m=0.05,
        forefoot_m=0.04,
        midfoot_m=0.13,
        upper_leg_kg=9.0,
        lower_leg_kg=3.0,
        foot_kg=1.0,
        upper_body_kg=42.4,
    )
