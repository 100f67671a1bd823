"""Anthropometry: Table 2-1 ratios, de Leva female ratios, measured form, input rejection."""

import pytest

from app.errors import InputError
from app.model.anthropometry import (
    FEMALE_MASS_RATIOS,
    Anthropometry,
    anthropometry_from_stature,
    pilot_subject,
)


def test_male_ratios_follow_table_2_1() -> None:
    a = anthropometry_from_stature(1.78, 68.4, "male")
    assert a.upper_leg_m == pytest.approx(0.257 * 1.78)
    assert a.lower_leg_m == pytest.approx(0.229 * 1.78)
    assert a.ankle_height_m == pytest.approx(0.042 * 1.78)
    assert a.upper_body_kg == pytest.approx(0.62 * 68.4)
    assert a.foot_length_m == pytest.approx((0.03 + 0.1 + 0.026) * 1.78)


def test_segment_masses_add_up_to_body_mass_for_both_sexes() -> None:
    for sex in ("male", "female"):
        a = anthropometry_from_stature(1.65, 60.0, sex)
        total = a.upper_body_kg + 2 * (a.upper_leg_kg + a.lower_leg_kg + a.foot_kg)
        assert total == pytest.approx(60.0)


def test_female_ratios_differ_as_de_leva_reports() -> None:
    m = anthropometry_from_stature(1.70, 60.0, "male")
    f = anthropometry_from_stature(1.70, 60.0, "female")
    assert f.upper_leg_m < m.upper_leg_m  # de Leva: female thigh 0.212 vs male 0.243 of stature
    assert f.lower_leg_m == pytest.approx(m.lower_leg_m, rel=1e-3)
    assert f.upper_leg_kg > m.upper_leg_kg
    assert FEMALE_MASS_RATIOS["upper_body"] == pytest.approx(0.6002, abs=1e-3)


def test_pilot_subject_is_the_measured_table_2_1_column() -> None:
    a = pilot_subject()
    assert (a.upper_leg_m, a.lower_leg_m, a.ankle_height_m) == (0.41, 0.40, 0.07)
    assert a.toe_length_m == pytest.approx(0.17)
    assert a.to_dict()["upper_body_kg"] == 42.4


def test_measured_table_3_4_subjects_are_accepted() -> None:
    s1 = Anthropometry.from_measured(
        stature_m=1.96, body_mass_kg=113, sex="male", upper_leg_m=0.47, lower_leg_m=0.45,
        midfoot_m=0.2, ankle_height_m=0.11, heel_length_m=0.06, forefoot_m=0.05,
        upper_leg_kg=15, lower_leg_kg=5, foot_kg=1.6, upper_body_kg=70,
    )
    assert s1.source == "measured"
    assert Anthropometry.from_dict(s1.to_dict()) == s1


@pytest.mark.parametrize(
    ("kwargs", "field", "text"),
    [
        ({"stature_m": 0.5, "mass_kg": 70, "sex": "male"}, "stature_m", "[1, 2.3] m"),
        ({"stature_m": 1.7, "mass_kg": 900, "sex": "male"}, "mass_kg", "[20, 250] kg"),
        ({"stature_m": 1.7, "mass_kg": 70, "sex": "x"}, "sex", "'male', 'female'"),
        ({"stature_m": "tall", "mass_kg": 70, "sex": "male"}, "stature_m", "number"),
        ({"stature_m": float("nan"), "mass_kg": 70, "sex": "male"}, "stature_m", "range"),
    ],
)
def test_bad_stature_mass_or_sex_is_rejected_naming_field_and_range(kwargs, field, text) -> None:
    with pytest.raises(InputError) as exc:
        anthropometry_from_stature(**kwargs)
    assert exc.value.problems[0].field == field
    assert text in str(exc.value)


def test_measured_link_out_of_range_names_the_link() -> None:
    with pytest.raises(InputError) as exc:
        Anthropometry.from_measured(
            stature_m=1.78, body_mass_kg=68.4, sex="male", upper_leg_m=0.9, lower_leg_m=0.4,
            ankle_height_m=0.07, heel_length_m=0.05, forefoot_m=0.04, midfoot_m=0.13,
        )
    assert exc.value.problems[0].field == "upper_leg_m"
    assert "allowed range" in str(exc.value)


def test_inconsistent_segment_masses_are_rejected() -> None:
    with pytest.raises(InputError) as exc:
        Anthropometry.from_measured(
            stature_m=1.78, body_mass_kg=68.4, sex="male", upper_leg_m=0.41, lower_leg_m=0.4,
            ankle_height_m=0.07, heel_length_m=0.05, forefoot_m=0.04, midfoot_m=0.13,
            upper_leg_kg=9, lower_leg_kg=3, foot_kg=1, upper_body_kg=30,
        )
    assert exc.value.problems[0].field == "upper_body_kg"
    assert "within 5 %" in str(exc.value)


def test_a_dict_missing_measured_keys_names_them_all() -> None:
    """``Anthropometry.from_dict`` needs at least stature, mass and sex (the segment masses may
    be left out); the message lists every missing key in the document's order and the field is
    the first of them."""
    d = pilot_subject().to_dict()
    for key in ("sex", "body_mass_kg"):
        del d[key]
    with pytest.raises(InputError) as exc:
        Anthropometry.from_dict(d)
    assert exc.value.problems[0].field == "body_mass_kg"
    assert exc.value.problems[0].message == "missing body_mass_kg, sex"
    d = pilot_subject().to_dict()
    for key in ("upper_leg_kg", "lower_leg_kg", "foot_kg", "upper_body_kg"):
        del d[key]
    assert Anthropometry.from_dict(d).upper_leg_m == pilot_subject().upper_leg_m
