"""The forward defaults follow the body by dynamic similarity (docs/model.md 4, "Body-size
scaling of the defaults"): k_ijp scale as m L, r_i32 as L, from the pilot they were calibrated on.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from app.errors import InputError
from app.model.anthropometry import Anthropometry, anthropometry_from_stature, pilot_subject
from app.model.cycle import run_forward, simulate
from app.model.parameters import (
    DEFAULT_LUMPED_PARAMETERS,
    LUMPED_NAMES,
    ModelOptions,
    default_lumped_parameters,
    lumped_parameters_for,
)
from app.model.search import fast_search
from app.model.state import complete_state

PILOT = pilot_subject()


def similar_body(length_factor: float, mass_factor: float) -> Anthropometry:
    """The pilot with every length times ``length_factor`` and every mass times ``mass_factor``."""
    lam, mu = length_factor, mass_factor
    return Anthropometry.from_measured(
        stature_m=PILOT.stature_m * lam, body_mass_kg=PILOT.body_mass_kg * mu, sex="male",
        upper_leg_m=PILOT.upper_leg_m * lam, lower_leg_m=PILOT.lower_leg_m * lam,
        ankle_height_m=PILOT.ankle_height_m * lam, heel_length_m=PILOT.heel_length_m * lam,
        forefoot_m=PILOT.forefoot_m * lam, midfoot_m=PILOT.midfoot_m * lam,
        upper_leg_kg=PILOT.upper_leg_kg * mu, lower_leg_kg=PILOT.lower_leg_kg * mu,
        foot_kg=PILOT.foot_kg * mu, upper_body_kg=PILOT.upper_body_kg * mu,
    )


def similar_options(base: ModelOptions, lam: float, mu: float) -> ModelOptions:
    """``base`` with the model's own dimensional constants scaled as similarity asks: the knee
    stop's spring as a torque (mu lambda) and its damper as torque x time, the integrator step,
    the phase-time cap, the options' time constants and the Baumgarte rate on the stretched
    clock sqrt(lambda)."""
    clock = math.sqrt(lam)
    return replace(
        base,
        knee_stop_k_nm_per_rad=base.knee_stop_k_nm_per_rad * mu * lam,
        knee_stop_c_nms_per_rad=base.knee_stop_c_nms_per_rad * mu * lam * clock,
        dt_s=base.dt_s * clock,
        baumgarte_per_s=base.baumgarte_per_s / clock,
        max_phase_time_s=base.max_phase_time_s * clock,
        swing_ankle_tau_s=base.swing_ankle_tau_s * clock,
        push_off_rise_s=base.push_off_rise_s * clock,
    )


def test_the_pilot_gets_the_calibrated_defaults_exactly() -> None:
    assert default_lumped_parameters(PILOT) == DEFAULT_LUMPED_PARAMETERS


def test_springs_scale_with_mass_times_leg_and_push_off_per_kg_with_leg() -> None:
    body = similar_body(1.1, 1.5)
    scaled = default_lumped_parameters(body).to_dict()
    for name, value in DEFAULT_LUMPED_PARAMETERS.to_dict().items():
        factor = 1.1 if name.startswith("r") else 1.1 * 1.5
        assert scaled[name] == pytest.approx(value * factor, rel=1e-12), name


def test_a_lighter_shorter_body_gets_weaker_springs() -> None:
    small = default_lumped_parameters(anthropometry_from_stature(1.55, 48.0, "female"))
    assert small.k_112 < DEFAULT_LUMPED_PARAMETERS.k_112
    assert small.r_132 < DEFAULT_LUMPED_PARAMETERS.r_132


def test_the_largest_ratio_body_keeps_its_defaults_and_their_adaptation_in_range() -> None:
    from app.model.parameters import LUMPED_RANGE
    from app.model.search import ADAPT_MAX_UNITS, ADAPT_SCALE

    largest = default_lumped_parameters(anthropometry_from_stature(2.3, 250.0, "male"))
    assert max(largest.to_dict().values()) * math.exp(ADAPT_MAX_UNITS * ADAPT_SCALE) <= (
        LUMPED_RANGE[1])


def test_scaling_none_gives_every_body_the_pilot_numbers() -> None:
    body = anthropometry_from_stature(1.90, 95.0, "male")
    assert default_lumped_parameters(body, "none") == DEFAULT_LUMPED_PARAMETERS


def test_the_continuity_map_in_metres_is_not_the_same_for_a_similar_body() -> None:
    """The continuity map until 2026-12-24 added the hip's m/s to the rates' rad/s: a similar
    body's first double stance then ends off the stretched pilot's clock (by 3.7 ms for these
    factors; docs/model.md 3, "Events and transitions"), which is why it is no longer the
    default."""
    lam, mu = 1.12, 1.35
    clock = math.sqrt(lam)
    base = ModelOptions(continuity_hip_metric="metres", constants_scaling="none")
    options = similar_options(base, lam, mu)
    body = similar_body(lam, mu)
    found = fast_search(PILOT, DEFAULT_LUMPED_PARAMETERS, options=base)
    state = found.initial_state.to_dict()
    pilot = run_forward(PILOT, DEFAULT_LUMPED_PARAMETERS, found.initial_state,
                        k_afo_nm_per_deg=0.0, afo_side="none", options=base)
    scaled = run_forward(body, default_lumped_parameters(body),
                         complete_state(body, list(state["theta_deg"]),
                                        [v / clock for v in state["thetadot_deg_s"]]),
                         k_afo_nm_per_deg=0.0, afo_side="none", options=options)
    assert pilot.status == scaled.status == "complete"
    assert scaled.events_s[2] - pilot.events_s[2] * clock == pytest.approx(-3.7e-3, abs=0.5e-3)


def test_an_unknown_scaling_is_rejected_by_name() -> None:
    with pytest.raises(InputError) as err:
        default_lumped_parameters(PILOT, "per_kg")
    assert err.value.problems[0].field == "lumped_scaling"


def test_given_values_win_and_missing_keys_keep_the_bodys_defaults() -> None:
    body = anthropometry_from_stature(1.62, 56.0, "female")
    params = lumped_parameters_for(body, {"k_112": 150.0, "r_232": 1.2})
    body_defaults = default_lumped_parameters(body).to_dict()
    for name in LUMPED_NAMES:
        expected = {"k_112": 150.0, "r_232": 1.2}.get(name, body_defaults[name])
        assert getattr(params, name) == expected, name
    assert lumped_parameters_for(body, None) == default_lumped_parameters(body)


def test_simulate_without_parameters_uses_the_bodys_defaults() -> None:
    body = anthropometry_from_stature(1.62, 56.0, "female")
    found = fast_search(body, default_lumped_parameters(body), max_evaluations=0)
    result = simulate(body, initial_state=found.initial_state)
    assert result.to_dict(include_trajectory=False)["lumped_parameters"] == (
        default_lumped_parameters(body).to_dict())


@pytest.mark.parametrize("constants", ["by_hand", "constants_scaling"])
@pytest.mark.parametrize("map_options", [
    {"impact": "plastic"}, {}, {"swing_ankle_tau_s": 0.02, "push_off_rise_s": 0.03}],
    ids=["plastic", "continuity_default", "timed_options"])
def test_a_similar_body_with_scaled_defaults_walks_the_pilots_gait_on_a_stretched_clock(
    map_options: dict[str, Any], constants: str,
) -> None:
    """Dynamic similarity: lengths x lambda, masses x mu, torques x mu lambda make the equations
    of motion those of the pilot in the time t / sqrt(lambda). The model's own dimensional
    constants (knee stop, step size, Baumgarte rate, phase-time cap, the swing-ankle return's
    and the push-off rise's times) are scaled alike here, so the two passes must agree to the
    event locator's tolerance, under the plastic heel-strike map, under the default continuity
    map (the hip's velocity in leg lengths per second) and with the timed options on."""
    lam, mu = 1.12, 1.35
    clock = math.sqrt(lam)
    base = ModelOptions(constants_scaling="none", **map_options)
    options = (similar_options(base, lam, mu) if constants == "by_hand"
               else replace(base, constants_scaling="similarity"))
    body = similar_body(lam, mu)
    found = fast_search(PILOT, DEFAULT_LUMPED_PARAMETERS, options=base)
    pilot_state = found.initial_state.to_dict()
    pilot = run_forward(PILOT, DEFAULT_LUMPED_PARAMETERS, found.initial_state,
                        k_afo_nm_per_deg=0.0, afo_side="none", output_dt_s=0.005, options=base)
    state = complete_state(body, list(pilot_state["theta_deg"]),
                           [v / clock for v in pilot_state["thetadot_deg_s"]])
    scaled = run_forward(body, default_lumped_parameters(body), state, k_afo_nm_per_deg=0.0,
                         afo_side="none", output_dt_s=0.005 * clock, options=options)

    assert pilot.status == scaled.status == "complete"
    np.testing.assert_allclose(np.array(scaled.events_s, dtype=float),
                               np.array(pilot.events_s, dtype=float) * clock, atol=1e-6)
    n = min(len(pilot.theta_deg), len(scaled.theta_deg))
    np.testing.assert_allclose(scaled.theta_deg[:n], pilot.theta_deg[:n], atol=1e-3)
    for side in ("left", "right"):
        assert scaled.gait[f"step_length_{side}_m"] == pytest.approx(
            pilot.gait[f"step_length_{side}_m"] * lam, rel=1e-5)
    assert scaled.gait["walking_speed_m_s"] == pytest.approx(
        pilot.gait["walking_speed_m_s"] * clock, rel=1e-5)
    assert scaled.gait["energy_j"] == pytest.approx(pilot.gait["energy_j"] * mu * lam, rel=1e-5)


def test_scaling_the_constants_changes_nothing_for_the_pilot() -> None:
    from app.model.params_vector import parameter_vector
    from app.model.search import search_units

    similar = ModelOptions(constants_scaling="similarity")
    kwargs = {"k_afo_nm_per_deg": 3.4, "afo_side": "left"}
    assert np.array_equal(
        parameter_vector(PILOT, DEFAULT_LUMPED_PARAMETERS, options=similar, **kwargs),
        parameter_vector(PILOT, DEFAULT_LUMPED_PARAMETERS,
                         options=ModelOptions(constants_scaling="none"), **kwargs))
    assert np.array_equal(search_units(PILOT, similar), np.ones(6))
    child = anthropometry_from_stature(1.10, 20.0, "male")
    units = search_units(child, similar)
    assert np.array_equal(units[:3], np.ones(3)) and np.all(units[3:] > 1.1)
    assert np.array_equal(search_units(child, ModelOptions(constants_scaling="none")),
                          np.ones(6))
    with pytest.raises(InputError) as err:
        ModelOptions(constants_scaling="per_kg")
    assert err.value.problems[0].field == "constants_scaling"


def test_a_childs_periodic_gait_needs_the_constants_and_the_search_scaled() -> None:
    """A 1.10 m, 20 kg body walks the pilot's gait faster (rates x 1 / sqrt(lambda), about
    1.23 here): with the search's rate bounds in the pilot's deg/s (``constants_scaling=
    "none"``, the default until 2026-12-24) no cycle the search tries completes; with the
    constants and the search scaled (``constants_scaling="similarity"``) it finds a periodic,
    plausible gait (docs/model.md 4, "The model's own constants")."""
    child = anthropometry_from_stature(1.10, 20.0, "male")
    params = default_lumped_parameters(child)
    absolute = fast_search(child, params, options=ModelOptions(constants_scaling="none"))
    similar = ModelOptions(constants_scaling="similarity")
    scaled = fast_search(child, params, options=similar)
    assert absolute.global_error > 3.0
    assert scaled.global_error <= 3.0
    walked = run_forward(child, params, scaled.initial_state, k_afo_nm_per_deg=0.0,
                         afo_side="none", options=similar)
    assert walked.status == "complete"
    assert 0.20 <= walked.gait["step_length_left_m"] / child.stature_m <= 0.45
    assert 0.25 <= walked.gait["swing_time_left_s"] <= 0.55


def test_the_cli_takes_the_constants_scaling_from_its_options_file(tmp_path, capsys) -> None:
    """The child walks by default (the constants scaled since 2026-12-24); an options file
    with ``"none"`` gives the model's constants as they are, echoed in the result."""
    import json

    from app.cli import main

    child = ["--stature", "1.10", "--mass", "20", "--sex", "male"]
    assert main(["simulate", *child, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["status"] == "complete" and doc["global_error"] <= 3.0
    assert doc["options"]["constants_scaling"] == "similarity"
    path = tmp_path / "options.json"
    path.write_text(json.dumps({"constants_scaling": "none"}))
    main(["simulate", *child, "--options", str(path), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert doc["options"]["constants_scaling"] == "none"
    assert doc["global_error"] is None or doc["global_error"] > 3.0
