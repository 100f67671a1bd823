"""The session summary: mean and SD over feasible cycles only; the others counted, not hidden."""

from __future__ import annotations

import math

import pytest

from app.analysis.session import summarize_cycles
from app.model.gait import symmetry_index_pct


def _cycle(index: int, feasible: bool, step_left: float, step_right: float) -> dict:
    return {
        "index": index,
        "feasible": feasible,
        "gait": {
            "step_length_left_m": step_left,
            "step_length_right_m": step_right,
            "swing_time_left_s": 0.40,
            "swing_time_right_s": 0.36,
            "walking_speed_m_s": (step_left + step_right) / 1.0,
            "si_step_length_pct": symmetry_index_pct(step_left, step_right),
        },
    }


def test_the_session_si_is_eq_3_1_and_undefined_without_a_positive_sum() -> None:
    """One SI function (app.model.gait, Eq. 3-1) for cycles and sessions; when both session
    means are 0 the SI is undefined and reported as null, not as a perfect 0 %."""
    summary = summarize_cycles([_cycle(0, True, 0.5, 0.7)])
    assert summary["si_of_means"]["si_step_length_pct"] == pytest.approx(2 * 0.2 / 1.2 * 100)
    zero = _cycle(0, True, 0.6, 0.5)
    zero["gait"]["swing_time_left_s"] = zero["gait"]["swing_time_right_s"] = 0.0
    assert summarize_cycles([zero])["si_of_means"]["si_swing_time_pct"] is None


def test_infeasible_cycles_are_excluded_from_the_statistics_and_counted() -> None:
    cycles = [
        _cycle(0, True, 0.60, 0.50),
        _cycle(1, False, 5.00, 5.00),  # absurd values must not leak into the mean
        _cycle(2, True, 0.64, 0.54),
        {"index": 3, "feasible": True, "gait": None},  # forward pass failed: excluded too
    ]
    summary = summarize_cycles(cycles)
    assert summary["n_cycles"] == 4
    assert summary["n_feasible"] == 2
    assert summary["n_excluded"] == 2
    assert summary["excluded_indices"] == [1, 3]
    step_left = summary["gait"]["step_length_left_m"]
    assert step_left["mean"] == pytest.approx(0.62)
    assert step_left["sd"] == pytest.approx(math.sqrt(2 * 0.02**2))  # sample SD, ddof = 1
    assert step_left["n"] == 2


def test_every_numeric_gait_output_is_summarised() -> None:
    summary = summarize_cycles([_cycle(0, True, 0.6, 0.5), _cycle(1, True, 0.7, 0.5)])
    assert set(summary["gait"]) == {
        "step_length_left_m",
        "step_length_right_m",
        "swing_time_left_s",
        "swing_time_right_s",
        "walking_speed_m_s",
        "si_step_length_pct",
    }
    assert summary["gait"]["swing_time_left_s"] == {"mean": pytest.approx(0.4), "sd": 0.0, "n": 2}


def test_si_of_means_applies_eq_3_1_to_the_session_means() -> None:
    summary = summarize_cycles([_cycle(0, True, 0.6, 0.5), _cycle(1, True, 0.7, 0.5)])
    assert summary["si_of_means"]["si_step_length_pct"] == pytest.approx(
        symmetry_index_pct(0.65, 0.5)
    )
    assert summary["si_of_means"]["si_swing_time_pct"] == pytest.approx(
        symmetry_index_pct(0.40, 0.36)
    )
    # the mean of per-cycle SIs is a different number when step lengths vary
    mean_si = summary["gait"]["si_step_length_pct"]["mean"]
    assert mean_si != pytest.approx(summary["si_of_means"]["si_step_length_pct"])


def test_one_cycle_has_a_mean_but_no_sd_and_none_has_neither() -> None:
    single = summarize_cycles([_cycle(0, True, 0.6, 0.5)])
    assert single["gait"]["step_length_left_m"]["mean"] == pytest.approx(0.6)
    assert single["gait"]["step_length_left_m"]["sd"] is None
    empty = summarize_cycles([_cycle(0, False, 0.6, 0.5)])
    assert empty["n_feasible"] == 0
    assert empty["gait"] == {}
    assert empty["si_of_means"] == {"si_step_length_pct": None, "si_swing_time_pct": None}


def test_non_finite_and_non_numeric_values_are_skipped_per_metric() -> None:
    a = _cycle(0, True, 0.6, 0.5)
    b = _cycle(1, True, 0.7, 0.5)
    b["gait"]["walking_speed_m_s"] = float("nan")
    a["gait"]["phase_note"] = "text"
    a["gait"]["complete"] = True
    summary = summarize_cycles([a, b])
    assert summary["gait"]["walking_speed_m_s"]["n"] == 1
    assert "phase_note" not in summary["gait"]
    assert "complete" not in summary["gait"]


SIX = ("swing_time_s", "stance_time_s", "shank_pitch_t1_deg", "shank_pitch_rate_t1_deg_s",
       "shank_pitch_t2_deg", "shank_pitch_rate_t2_deg_s")
EIGHT = (*SIX, "double_stance_2_s", "shank_pitch_contralateral_hs_deg")


def _solved(index: int, constraints: tuple[str, ...]) -> dict:
    cycle = _cycle(index, True, 0.60, 0.50)
    cycle["gait"].update(stance_time_left_s=1.1, stance_time_right_s=1.2, cycle_time_s=1.5,
                         double_stance_1_s=0.3, double_stance_2_s=0.3, energy_j=150.0)
    cycle["constraint_residuals"] = dict.fromkeys(constraints, 0.0)
    return cycle


def test_the_basis_says_what_the_imu_measured_what_it_pins_and_what_the_model_estimates(
) -> None:
    cycles = [_solved(0, EIGHT), _solved(1, EIGHT), _solved(2, SIX)]
    basis = summarize_cycles(cycles, afo_side="left")["basis"]
    assert {k for k, v in basis.items() if v == "measured"} == {
        "swing_time_left_s", "stance_time_left_s", "cycle_time_s", "double_stance_2_s"}
    assert {k for k, v in basis.items() if v == "constrained"} == {
        "step_length_left_m", "walking_speed_m_s", "step_length_right_m", "si_step_length_pct"}
    # the other leg's toe-off is not observed: its swing and stance, the first double stance
    assert {k for k, v in basis.items() if v == "model"} == {
        "swing_time_right_s", "stance_time_right_s", "double_stance_1_s", "energy_j"}
    # an AFO on the right swaps the sides
    right = summarize_cycles(cycles, afo_side="right")["basis"]
    assert right["swing_time_right_s"] == "measured" and right["swing_time_left_s"] == "model"
    assert right["step_length_left_m"] == "constrained"


def test_without_the_other_legs_heel_strike_its_step_is_the_models_estimate() -> None:
    cycles = [_solved(0, SIX), _solved(1, SIX), _solved(2, EIGHT)]  # 1 of 3 used it
    summary = summarize_cycles(cycles, afo_side="left")
    assert summary["basis"]["step_length_right_m"] == "model"
    assert summary["basis"]["si_step_length_pct"] == "model"
    assert summary["basis"]["double_stance_2_s"] == "model"
    assert set(summary["basis_notes"]) == {"measured", "constrained", "model"}
    assert "basis" not in summarize_cycles(cycles)  # no AFO side given: no basis
