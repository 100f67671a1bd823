"""Lumped parameters (Table 3-1 names, Table 2-2 defaults) and model options."""

import pytest

from app.errors import InputError
from app.model.parameters import (
    CALIBRATED_K_I12,
    CALIBRATED_K_I13,
    DEFAULT_LUMPED_PARAMETERS,
    PRIOR_LUMPED_PARAMETERS,
    TABLE_2_2_LUMPED_PARAMETERS,
    LumpedParameters,
    ModelOptions,
)


def test_table_2_2_values_are_kept_for_comparison() -> None:
    d = TABLE_2_2_LUMPED_PARAMETERS.to_dict()
    assert d == {"k_112": 20.0, "k_122": 20.0, "r_132": 1.5, "k_113": 20.0, "k_123": 8.0,
                 "k_212": 20.0, "k_222": 20.0, "r_232": 1.5, "k_213": 20.0, "k_223": 8.0}


def test_defaults_are_table_2_2_except_the_calibrated_double_stance_and_swing_hips() -> None:
    d = DEFAULT_LUMPED_PARAMETERS.to_dict()
    t = TABLE_2_2_LUMPED_PARAMETERS.to_dict()
    assert {k for k in d if d[k] != t[k]} == {"k_112", "k_212", "k_113", "k_213"}
    assert d["k_112"] == d["k_212"] == CALIBRATED_K_I12 == 200.0
    assert d["k_113"] == d["k_213"] == CALIBRATED_K_I13 == 24.0


def test_the_inverse_prior_is_table_2_2_except_its_double_stance_hip() -> None:
    p = PRIOR_LUMPED_PARAMETERS.to_dict()
    t = TABLE_2_2_LUMPED_PARAMETERS.to_dict()
    assert {k for k in p if p[k] != t[k]} == {"k_112", "k_212"}
    assert p["k_112"] == p["k_212"] == 140.0


def test_missing_keys_keep_defaults() -> None:
    p = LumpedParameters.from_dict({"k_113": 12})
    assert p.k_113 == 12.0 and p.k_213 == CALIBRATED_K_I13 and p.k_112 == CALIBRATED_K_I12


def test_unknown_key_is_rejected_listing_allowed_names() -> None:
    with pytest.raises(InputError) as exc:
        LumpedParameters.from_dict({"k_999": 1})
    assert exc.value.problems[0].field == "k_999"
    assert exc.value.problems[0].message == (
        "unknown lumped parameter(s) k_999; allowed: k_112, k_122, r_132, k_113, k_123, k_212, "
        "k_222, r_232, k_213, k_223")


@pytest.mark.parametrize(("value", "message"), [
    (-1, "-1 is outside the allowed range [0, 2500]"),
    (1e6, "1000000.0 is outside the allowed range [0, 2500]"),
    (float("inf"), "inf is outside the allowed range [0, 2500]"),
    ("x", "must be a number in [0, 2500]"),
    (None, "must be a number in [0, 2500]"),
    (True, "must be a number in [0, 2500]"),
])
def test_bad_value_is_rejected_with_range(value, message) -> None:
    with pytest.raises(InputError) as exc:
        LumpedParameters.from_dict({"r_132": value})
    assert exc.value.problems[0].field == "r_132"
    assert exc.value.problems[0].message == message


@pytest.mark.parametrize("value", [[1, 2], "k_112=20", 20.0])
def test_lumped_parameters_that_are_not_an_object_are_rejected(value) -> None:
    with pytest.raises(InputError) as exc:
        LumpedParameters.from_dict(value)
    assert exc.value.problems[0].field == "params"
    assert exc.value.problems[0].message == "lumped parameters must be a JSON object"


def test_options_reject_unknown_names_and_choices() -> None:
    with pytest.raises(InputError) as exc:
        ModelOptions.from_dict({"warp": 1})
    assert exc.value.problems[0].field == "warp"
    with pytest.raises(InputError) as exc:
        ModelOptions(lumped_unit="furlongs")
    assert exc.value.problems[0].field == "lumped_unit"


def test_seed_structure_switches_every_addition_off() -> None:
    s = ModelOptions.seed_structure()
    assert s.lumped_unit == "nm_per_deg"
    assert s.knee_stop_k_nm_per_rad == 0 and s.swing_knee_rest_deg == 0
    assert s.push_off_fade_deg == 0 and s.heel_strike == "foot_flat"


def test_same_on_both_sides_is_the_inverse_of_side() -> None:
    p = LumpedParameters.same_on_both_sides(200, 20, 1.5, 24, 8)
    assert p.side(1) == p.side(2) == (200.0, 20.0, 1.5, 24.0, 8.0)
    assert LumpedParameters.same_on_both_sides(*DEFAULT_LUMPED_PARAMETERS.side(1)) == (
        DEFAULT_LUMPED_PARAMETERS)


def test_the_inverse_search_starts_from_the_prior_not_the_forward_defaults() -> None:
    from app.model.anthropometry import pilot_subject
    from app.model.inverse import N_INITIAL, PRIOR_INITIAL_CONDITIONS, prior_vector
    from app.model.parameters import LUMPED_NAMES

    pilot = prior_vector(pilot_subject())
    lumped = dict(zip(LUMPED_NAMES, pilot[N_INITIAL:], strict=True))
    assert lumped == PRIOR_LUMPED_PARAMETERS.to_dict() != DEFAULT_LUMPED_PARAMETERS.to_dict()
    assert tuple(pilot[:N_INITIAL]) == PRIOR_INITIAL_CONDITIONS


@pytest.mark.parametrize("stature_m, mass_kg", [(1.25, 26.0), (1.90, 95.0)])
def test_another_bodys_prior_is_the_pilots_scaled_by_similarity(stature_m, mass_kg) -> None:
    """The prior follows the body as the forward constants do (ModelOptions.constants_scaling):
    the springs x mu lambda, the push-off x lambda, the rates / sqrt(lambda), the angles as
    they are; with ``constants_scaling="none"`` the pilot's numbers for every body."""
    import math

    from app.model.anthropometry import anthropometry_from_stature
    from app.model.inverse import N_INITIAL, PRIOR_INITIAL_CONDITIONS, VARIABLE_NAMES, prior_vector
    from app.model.parameters import similarity_ratios

    assert ModelOptions().constants_scaling == "similarity"  # the default since 2026-12-24
    body = anthropometry_from_stature(stature_m, mass_kg, "male")
    lam, mu = similarity_ratios(body)
    pilot = dict(zip(VARIABLE_NAMES, [*PRIOR_INITIAL_CONDITIONS,
                                      *PRIOR_LUMPED_PARAMETERS.to_dict().values()], strict=True))
    scaled = dict(zip(VARIABLE_NAMES, prior_vector(body), strict=True))
    for name, value in pilot.items():
        factor = {"theta": 1.0, "thetadot": 1 / math.sqrt(lam), "k": mu * lam, "r": lam}[
            name.split("_")[0]]
        assert scaled[name] == pytest.approx(value * factor, rel=1e-12), name
    unscaled = prior_vector(body, ModelOptions(constants_scaling="none"))
    assert unscaled == [*PRIOR_INITIAL_CONDITIONS, *PRIOR_LUMPED_PARAMETERS.to_dict().values()]
    assert len(unscaled) == N_INITIAL + 10


def test_the_example_parameter_files_are_the_named_sets() -> None:
    import json
    from pathlib import Path

    examples = Path(__file__).resolve().parents[3] / "docs" / "examples"
    assert LumpedParameters.from_dict(json.loads(
        (examples / "lumped_all_conditions.json").read_text())) == DEFAULT_LUMPED_PARAMETERS
    assert LumpedParameters.from_dict(json.loads(
        (examples / "lumped_prior.json").read_text())) == PRIOR_LUMPED_PARAMETERS
