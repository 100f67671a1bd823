"""The Chapter 3 problem's definition: variables (Eq. 3-15), bounds (Table 3-2), targets and
the feasibility measure of the constraints (Eq. 3-16..3-21)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.errors import InputError
from app.model.inverse import (
    RESIDUAL_NAMES,
    TABLE_3_2_BOX,
    VARIABLE_NAMES,
    CycleTargets,
    InverseOptions,
    median_targets,
    scaled_residuals,
    violation,
)

TABLES = json.loads((Path(__file__).parent / "data" / "chapter3_tables.json").read_text())


def _targets(**overrides: object) -> CycleTargets:
    base = {
        "swing_time_s": 0.40,
        "stance_time_s": 0.70,
        "shank_pitch_deg": (55.0, -10.0, 55.0),
        "shank_pitch_rate_deg_s": (160.0, 120.0, 160.0),
    }
    return CycleTargets(**{**base, **overrides})  # type: ignore[arg-type]


def test_variables_are_eq_3_15_in_order() -> None:
    assert VARIABLE_NAMES[:4] == (
        "theta_11_deg",
        "theta_13_deg",
        "thetadot_11_deg_s",
        "thetadot_13_deg_s",
    )
    lumped = ("k_112", "k_122", "r_132", "k_113", "k_123")
    assert VARIABLE_NAMES[4:] == lumped + tuple(n.replace("_1", "_2", 1) for n in lumped)


def test_bounds_are_table_3_2_with_the_interface_signs() -> None:
    box = TABLES["table_3_2_search_box"]
    bounds = TABLE_3_2_BOX.to_dict()
    # hip, ankle and their rates: Table 3-2 already reads hip flexion / dorsiflexion positive
    assert bounds["theta_11_deg"] == box["theta_11_t0"][:2]
    assert bounds["theta_13_deg"] == box["theta_13_t0"][:2]
    assert bounds["thetadot_11_deg_s"] == box["thetadot_11_t0"][:2]
    assert bounds["thetadot_13_deg_s"] == box["thetadot_13_t0"][:2]
    for side in (1, 2):
        assert bounds[f"k_{side}12"] == bounds[f"k_{side}22"] == box["k_ij2"][:2]
        assert bounds[f"k_{side}13"] == bounds[f"k_{side}23"] == box["k_ij3"][:2]
        assert bounds[f"r_{side}32"] == box["r_i32"][:2]


def test_the_measured_pitch_of_table_3_5_is_positive_at_toe_off_as_eq_3_7_says() -> None:
    # Table 3-2 prints theta(t0) in (-75, -25); Table 3-5 measures +43..+67: opposite signs.
    lo, hi = TABLES["table_3_2_search_box"]["theta_t0"][:2]
    for subject in ("subject_1", "subject_2"):
        for cell in TABLES["table_3_5"][subject]["theta_t0"]:
            assert -hi <= cell["mean"] <= -lo


def test_default_tolerances_are_the_seeds() -> None:
    tol = dict(zip(RESIDUAL_NAMES, InverseOptions().tolerances(), strict=True))
    assert tol["shank_pitch_t1_deg"] == tol["shank_pitch_t2_deg"] == 1.0  # eps_1
    assert tol["shank_pitch_rate_t1_deg_s"] == tol["shank_pitch_rate_t2_deg_s"] == 10.0  # eps_2
    assert tol["swing_time_s"] == tol["stance_time_s"] == 0.005


def test_unit_box_round_trip_and_clipping() -> None:
    x = (TABLE_3_2_BOX.lower_array + TABLE_3_2_BOX.upper_array) / 2
    u = TABLE_3_2_BOX.to_unit(x)
    assert np.allclose(u, 0.5)
    assert np.allclose(TABLE_3_2_BOX.from_unit(u), x)
    assert np.allclose(TABLE_3_2_BOX.from_unit(np.full(14, 2.0)), TABLE_3_2_BOX.upper)


def test_box_rejects_a_reversed_interval_and_an_unknown_variable() -> None:
    with pytest.raises(InputError, match="theta_11_deg"):
        TABLE_3_2_BOX.replaced(theta_11_deg=(5.0, -5.0))
    with pytest.raises(InputError, match="theta_99"):
        TABLE_3_2_BOX.replaced(theta_99=(0.0, 1.0))
    wider = TABLE_3_2_BOX.replaced(thetadot_11_deg_s=(40.0, 200.0))
    assert wider.to_dict()["thetadot_11_deg_s"] == [40.0, 200.0]


def test_targets_from_imu_cycle_constraints_dict() -> None:
    cycle = {
        "index": 7,
        "t_toe_off_s": 1.0,
        "t_heel_strike_s": 1.4,
        "t_next_toe_off_s": 2.1,
        "swing_time_s": 0.4,
        "stance_time_s": 0.7,
        "shank_pitch_deg": [55.0, -10.0, 56.0],
        "shank_pitch_rate_deg_s": [160.0, 120.0, 161.0],
        "quality": {},
    }
    targets = CycleTargets.from_mapping(cycle)
    assert targets.index == 7
    assert targets.measured().tolist() == [0.4, 0.7, -10.0, 120.0, 56.0, 161.0]


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"swing_time_s": -0.1}, "swing_time_s"),
        ({"stance_time_s": float("nan")}, "stance_time_s"),
        ({"shank_pitch_deg": (1.0, 2.0)}, "shank_pitch_deg"),
        ({"shank_pitch_deg": (500.0, 0.0, 0.0)}, "shank_pitch_deg"),
        ({"shank_pitch_rate_deg_s": (0.0, float("inf"), 0.0)}, "shank_pitch_rate_deg_s"),
    ],
)
def test_bad_targets_are_rejected_naming_the_field(overrides: dict, field: str) -> None:
    with pytest.raises(InputError) as info:
        _targets(**overrides)
    assert info.value.problems[0].field == field


def test_missing_constraint_keys_are_named() -> None:
    with pytest.raises(InputError, match="stance_time_s"):
        CycleTargets.from_mapping({"swing_time_s": 0.4})


def test_violation_is_zero_exactly_inside_every_tolerance_band() -> None:
    targets, opts = _targets(), InverseOptions()
    measured = targets.measured()
    tol = opts.tolerances()
    inside = measured + 0.99 * tol * np.array([1, -1, 1, -1, 1, -1])
    outside = inside.copy()
    outside[3] = measured[3] + 1.5 * tol[3]  # pitch rate at t1 off by 15 deg/s
    feats = np.vstack([inside, outside, measured])
    s = scaled_residuals(feats, np.array([True, True, False]), targets, opts)
    v = violation(s)
    assert v[0] == 0.0
    assert v[1] == pytest.approx(0.5**2)
    assert v[2] > 1e5  # an incomplete cycle is far from feasible, whatever its numbers


def test_median_targets_is_coordinatewise() -> None:
    a = _targets(swing_time_s=0.38)
    b = _targets(swing_time_s=0.42, shank_pitch_deg=(60.0, -5.0, 60.0))
    c = _targets(swing_time_s=0.50, shank_pitch_deg=(50.0, -20.0, 50.0))
    m = median_targets([a, b, c])
    assert m.swing_time_s == 0.42
    assert m.shank_pitch_deg == (55.0, -10.0, 55.0)


@pytest.mark.parametrize(("stature_m", "mass_kg"), [(1.25, 26.0), (1.90, 95.0)])
def test_another_body_searches_the_pilots_box_scaled_by_similarity(
    stature_m: float, mass_kg: float
) -> None:
    from app.model.anthropometry import anthropometry_from_stature, pilot_subject
    from app.model.inverse import MODEL_BOX, ModelEvaluator, prior_vector
    from app.model.parameters import ModelOptions, similarity_ratios

    pilot = pilot_subject()
    body = anthropometry_from_stature(stature_m, mass_kg, "male")
    length, mass = similarity_ratios(body)
    assert MODEL_BOX.similar_to(pilot) == MODEL_BOX
    scaled = MODEL_BOX.similar_to(body).to_dict()
    for name, (lo, hi) in MODEL_BOX.to_dict().items():
        factor = {"theta": 1.0, "thetadot": length**-0.5, "k": mass * length, "r": length}
        assert scaled[name] == pytest.approx([lo * factor[name.split("_")[0]],
                                              hi * factor[name.split("_")[0]]], rel=1e-12)
    # the body's prior sits where the pilot's does, in unit-box coordinates
    u_pilot = MODEL_BOX.to_unit(np.array(prior_vector(pilot)))
    u_body = MODEL_BOX.similar_to(body).to_unit(np.array(prior_vector(body)))
    assert np.allclose(u_body, u_pilot, atol=1e-12)

    def evaluator(scaling: str) -> ModelEvaluator:
        return ModelEvaluator(body, _targets(), k_afo_nm_per_deg=3.4, afo_side="left",
                              model_options=ModelOptions(constants_scaling=scaling))

    assert evaluator("similarity").search_box(MODEL_BOX) == MODEL_BOX.similar_to(body)
    assert evaluator("none").search_box(MODEL_BOX) == MODEL_BOX
    # unscaled, the prior is the pilot's numbers for every body
    assert prior_vector(body, ModelOptions(constants_scaling="none")) == prior_vector(pilot)
