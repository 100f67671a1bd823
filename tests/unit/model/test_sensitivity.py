"""The sensitivity analysis of seed Section 2.2.7 against its Table 2-6 findings: the step
length (the seed's S_L, the initial geometry) is set by the initial angles in the seed's
proportions, and the swing time by the initial front-hip rate more than by any angle."""

import numpy as np
import pytest

from app.model.anthropometry import anthropometry_from_stature
from app.model.kinematics import body_points
from app.model.parameters import DEFAULT_LUMPED_PARAMETERS
from app.model.search import SENSITIVITY_GRID, grid_states
from app.model.sensitivity import (
    SENSITIVITY_INPUTS,
    initial_step_length_m,
    run_sensitivity_grid,
    sequential_contributions_pct,
)
from app.model.state import chapter2_arrays

TABLE_2_6_STEP_PCT = (67.0, 21.0, 12.0, 0.0, 0.0, 0.0)
"""Seed Table 2-6 (``contribution_pct_to_step_swing_stance`` of the seed's tables.json):
contributions to S_L of theta_11, theta_21, theta_22 and their rates, 918 valid gaits of the
50th-percentile male."""


def test_sequential_contributions_split_a_linear_response_by_variance() -> None:
    a, b = np.meshgrid(np.arange(5.0), np.arange(4.0), indexing="ij")
    X = np.column_stack([a.ravel(), b.ravel(), np.zeros(a.size) + 3.0])
    y = 2.0 * X[:, 0] + X[:, 1]
    got = sequential_contributions_pct(X, y)
    var_a, var_b = np.var(2.0 * X[:, 0]), np.var(X[:, 1])
    np.testing.assert_allclose(got, [100 * var_a / (var_a + var_b),
                                     100 * var_b / (var_a + var_b), 0.0], atol=1e-9)
    assert np.all(sequential_contributions_pct(X, np.ones(len(y))) == 0.0)


def test_initial_step_length_is_front_heel_minus_back_heel(pilot) -> None:
    states = np.array([[20.0, -15.0, 25.0, -150.0, 150.0, 200.0]])
    TH, _, ok = chapter2_arrays(pilot, *states.T, start_side="right")
    assert ok[0]
    pts = body_points(pilot, np.degrees(TH[0]), [0.0, 0.0])
    want = pts["heel_left"][0] - pts["heel_right"][0]
    assert initial_step_length_m(pilot, TH, "right")[0] == pytest.approx(want)
    assert 0.3 < want < 1.0  # a step of a 1.78 m walker


def test_the_seeds_step_length_contributions_are_the_initial_geometry() -> None:
    """50th-percentile male (Table 2-6's subject), every geometrically feasible state of the
    Table 2-5 sensitivity grid: the step at t0 splits 67 / 25 / 8 % over the three angles and
    0 % over the rates, as Table 2-6's S_L does (67 / 21 / 12 / 0 / 0 / 0)."""
    male50 = anthropometry_from_stature(1.763, 86.4, "male")
    states = grid_states(SENSITIVITY_GRID)
    TH, _, ok = chapter2_arrays(male50, *states.T, start_side="right")
    got = sequential_contributions_pct(states[ok], initial_step_length_m(male50, TH[ok]))
    np.testing.assert_allclose(got[:3], TABLE_2_6_STEP_PCT[:3], atol=5.0)
    assert np.all(np.abs(got[3:]) < 1e-3)


def test_pilot_grid_reproduces_table_2_6_and_the_swing_follows_the_front_hip_rate(pilot) -> None:
    run = run_sensitivity_grid(pilot, DEFAULT_LUMPED_PARAMETERS)
    assert run.states.shape == (6480, 6)
    assert 0 < run.complete.sum() < run.geometric.sum() < len(run.states)
    # the seed's S_L over the geometrically feasible states: 73 / 18 / 9 % over the angles
    feasible = run.geometric
    step = sequential_contributions_pct(run.states[feasible],
                                        run.initial_step_length_m[feasible])
    np.testing.assert_allclose(step, TABLE_2_6_STEP_PCT, atol=6.0)
    # ... and over the complete cycles ("valid combinations") the angles alone (36 / 36 / 29 %
    # under the defaults; 67 / 23 / 10 under PRIOR_LUMPED_PARAMETERS' 438 completions)
    step = sequential_contributions_pct(run.states[run.complete],
                                        run.initial_step_length_m[run.complete])
    assert step[:3].sum() == pytest.approx(100.0, abs=0.5) and np.all(np.abs(step[3:]) < 0.5)
    # swing time: over every state whose first swing ended in a heel strike, the initial
    # front-hip rate explains more than any angle, and the rates more than the angles
    first = run.first_swing
    assert first.sum() > 1000
    swing = sequential_contributions_pct(run.states[first], run.swing_time_s[first])
    assert SENSITIVITY_INPUTS[int(np.argmax(swing))] == "thetadot_11"
    assert swing[3:].sum() > swing[:3].sum()
    # incomplete states carry no stance time; complete ones carry all three outputs
    assert np.all(np.isnan(run.stance_time_s[~run.complete]))
    assert np.all(np.isfinite(run.swing_time_s[run.complete]))
    assert np.all(np.isfinite(run.global_error[run.complete]))
    # plausible: complete cycles inside issue 2's bands
    ok = run.plausible
    assert 0 < ok.sum() < run.complete.sum() and np.all(run.complete[ok])
    ratio = run.step_length_m[ok] / pilot.stature_m
    assert np.all((ratio >= 0.20) & (ratio <= 0.45))
    assert np.all((run.swing_time_s[ok] >= 0.25) & (run.swing_time_s[ok] <= 0.55))


def test_the_mirrored_run_is_the_same_analysis(pilot) -> None:
    """Without an AFO the body is symmetric: the grid from the left toe-off completes the same
    cycles with the same outputs as from the right, its inputs named for the other side."""
    from app.model.sensitivity import sensitivity_table

    right = run_sensitivity_grid(pilot, DEFAULT_LUMPED_PARAMETERS, start_side="right")
    left = run_sensitivity_grid(pilot, DEFAULT_LUMPED_PARAMETERS, start_side="left")
    np.testing.assert_array_equal(left.complete, right.complete)
    np.testing.assert_allclose(left.swing_time_s[left.complete],
                               right.swing_time_s[right.complete], atol=1e-9)
    np.testing.assert_allclose(left.initial_step_length_m, right.initial_step_length_m,
                               atol=1e-12)
    t_left, t_right = sensitivity_table(left), sensitivity_table(right)
    assert t_left["inputs"][:3] == ["theta_21", "theta_11", "theta_12"]
    assert list(t_left["contribution_pct"]["swing_time"].values()) == pytest.approx(
        list(t_right["contribution_pct"]["swing_time"].values()), abs=1e-6)


def test_afogait_sensitivity_prints_table_2_6(capsys) -> None:
    import json

    from app.cli import main

    assert main(["sensitivity", "--stature", "1.763", "--mass", "86.4", "--sex", "male",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["states"] == 6480 and doc["afo_side"] == "none"
    assert isinstance(doc["complete"], int)
    assert 0 < doc["complete"] < doc["geometrically_feasible"] < 6480
    assert set(doc["error_theta_deg"]) == {"e11", "e12", "e13", "e21", "e22", "e23"}
    assert all(len(v) == 4 for v in doc["error_thetadot_deg_s"].values())  # mean sd min max
    step = doc["initial_step_length"]["over_geometrically_feasible"]["contribution_pct"]
    assert list(step.values())[:3] == pytest.approx(TABLE_2_6_STEP_PCT[:3], abs=5.0)
    for output in ("step_length", "swing_time", "stance_time", "error_theta_e21"):
        assert set(doc["contribution_pct"][output]) == set(SENSITIVITY_INPUTS)
    assert sum(doc["failures"].values()) == 6480 - doc["complete"]
    # the text form names the seed's count beside this one
    assert main(["sensitivity", "--stature", "1.763", "--mass", "86.4", "--sex", "male"]) == 0
    assert "918 (14.2 %)" in capsys.readouterr().out


def test_afogait_sensitivity_rejects_bad_input(capsys) -> None:
    from app.cli import main

    assert main(["sensitivity", "--stature", "1.763", "--mass", "86.4", "--sex", "male",
                 "--k-afo", "-1"]) == 2
    assert "k_afo" in capsys.readouterr().err
    assert main(["sensitivity", "--stature", "9", "--mass", "86.4", "--sex", "male"]) == 2
    assert "stature" in capsys.readouterr().err
