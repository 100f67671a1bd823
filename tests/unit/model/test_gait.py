"""Gait outputs: SI (Eq. 3-1), walking speed, global error (Eq. 2-22), phase times, and the
share of the pilot's Table 2-5 sensitivity grid that walks."""

import math

import numpy as np
import pytest

from app.model import kernel as K  # noqa: N812
from app.model.cycle import run_forward, simulate
from app.model.gait import global_error, symmetry_index_pct, walking_speed_m_s
from app.model.kinematics import body_points
from app.model.parameters import DEFAULT_LUMPED_PARAMETERS, ModelOptions
from app.model.params_vector import parameter_vector
from app.model.search import SENSITIVITY_GRID, batch_errors, grid_states
from app.model.state import initial_state_front_leg_straight
from tests.unit.model.test_physics import WALKING_STATE, _record

# The pilot's periodic gait without an AFO under the default lumped parameters (the fast
# search's state, E 0.39, 2026-12-24; re-derive with ``fast_search`` if the defaults change).
PILOT_PERIODIC_NO_AFO = {
    "theta_deg": [6.977155, 0.0, -6.977155, -11.709162, 31.94193, -18.837507],
    "thetadot_deg_s": [-41.8903, 0.0, 41.8903, 359.2022, 497.3739, -614.9581],
}


def test_symmetry_index_is_eq_3_1() -> None:
    assert symmetry_index_pct(0.66, 0.60) == pytest.approx(2 * 0.06 / 1.26 * 100)
    assert symmetry_index_pct(0.5, 0.5) == 0.0
    assert symmetry_index_pct(0.4, 0.6) == symmetry_index_pct(0.6, 0.4)
    assert math.isnan(symmetry_index_pct(0.0, 0.0))


def test_walking_speed_is_stride_over_cycle_time() -> None:
    assert walking_speed_m_s(0.65, 0.60, 1.0) == pytest.approx(1.25)
    assert math.isnan(walking_speed_m_s(0.6, 0.6, 0.0))


def test_global_error_is_eq_2_22_with_f_0_1_s() -> None:
    # Table 2-7: the published error terms give E = 1.26 (printed 1.2) and 2.61 (2.6)
    e = [0.20, 0, 0.20, 0.12, 0.17, 0.13]
    ed = [5.9, 0, 5.9, 2.9, 0.12, 0.75]
    assert global_error(e, ed) == pytest.approx(1.26, abs=0.01)
    e = [0.37, 0, 0.37, 0.37, 0.35, 0.20]
    ed = [12, 0, 12, 6.0, 0.43, 4.4]
    assert global_error(e, ed) == pytest.approx(2.61, abs=0.01)


def test_gait_outputs_are_consistent_with_the_events(pilot) -> None:
    init = initial_state_front_leg_straight(pilot, **WALKING_STATE)
    r = run_forward(pilot, DEFAULT_LUMPED_PARAMETERS, init, k_afo_nm_per_deg=0.0,
                    afo_side="none", options=ModelOptions())
    assert r.complete
    t0, t1, t2, t3, t4 = r.events_s
    g = r.gait
    assert g["swing_time_right_s"] == pytest.approx(t1 - t0)
    assert g["swing_time_left_s"] == pytest.approx(t3 - t2)
    assert g["stance_time_right_s"] == pytest.approx(t4 - t1)
    assert g["cycle_time_s"] == pytest.approx(g["swing_time_right_s"]
                                              + g["stance_time_right_s"])
    assert g["walking_speed_m_s"] == pytest.approx(
        (g["step_length_left_m"] + g["step_length_right_m"]) / g["cycle_time_s"])
    assert g["si_step_length_pct"] == pytest.approx(
        symmetry_index_pct(g["step_length_right_m"], g["step_length_left_m"]))
    assert r.global_error == pytest.approx(global_error(r.e_theta_deg, r.e_thetadot_deg_s))
    assert g["energy_j"] > 0
    assert set(r.phase_labels) == {"swing_right", "double_stance_right_front", "swing_left",
                                   "double_stance_left_front"}


def test_a_share_of_the_pilot_sensitivity_grid_walks_plausibly(pilot) -> None:
    """Every 10th state of Table 2-5's 6,480 (the full grid is in docs/model.md)."""
    states = grid_states(SENSITIVITY_GRID)[::10]
    P = parameter_vector(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=0.0,
                         afo_side="none", options=ModelOptions())
    _, RES, _, _ = batch_errors(P, pilot, states, "right")
    ok = RES[:, K.R_STATUS] == 1.0
    assert ok.mean() >= 0.03
    ratio = RES[ok, K.R_SL + 1] / pilot.stature_m
    swing = RES[ok, K.R_T + 1] - RES[ok, K.R_T]
    plausible = (ratio >= 0.20) & (ratio <= 0.45) & (swing >= 0.25) & (swing <= 0.55)
    # measured on the full grid: 1,365 complete, 188 of them plausible (docs/model.md 5.1);
    # many completions are short shuffles, so only a tenth of them is required here
    assert plausible.sum() >= 10 and plausible.mean() >= 0.1
    assert np.all(np.isfinite(RES[ok, K.R_T:K.R_T + 5]))


def test_step_lengths_are_the_distances_between_the_footprints(pilot) -> None:
    """Each step is heel to heel of the two feet as they lie on the ground just after its heel
    strike (the struck foot laid flat), so the cycle's two steps add up to the stride of the
    foot that stood at t0."""
    res, (_t, th, _thd, hip, phase, _f) = _record(pilot, "right")
    assert res[K.R_STATUS] == 1.0
    pts = body_points(pilot, np.degrees(th), hip)
    first_right_front = np.flatnonzero(phase == 1)[0]  # just after the right heel strike
    first_left_front = np.flatnonzero(phase == 3)[0]  # just after the left heel strike
    for i in (first_right_front, first_left_front):  # both heels on the ground there
        assert abs(pts["heel_right"][i, 1]) <= 1e-3 and abs(pts["heel_left"][i, 1]) <= 1e-3
    step_right = pts["heel_right"][first_right_front, 0] - pts["heel_left"][first_right_front, 0]
    step_left = pts["heel_left"][first_left_front, 0] - pts["heel_right"][first_left_front, 0]
    assert res[K.R_SL + 1] == pytest.approx(step_right, abs=1e-6)
    assert res[K.R_SL] == pytest.approx(step_left, abs=1e-6)
    stride_left = pts["heel_left"][first_left_front, 0] - pts["heel_left"][0, 0]
    assert res[K.R_SL] + res[K.R_SL + 1] == pytest.approx(stride_left, abs=1e-6)


def test_a_periodic_gaits_speed_is_the_hips_travel_over_the_cycle(pilot) -> None:
    """For a periodic gait the body returns to the same posture one stride further on, so the
    walking speed (stride / cycle time) equals the hip's mean forward speed."""
    doc = simulate(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=0.0, afo_side="none",
                   initial_state=PILOT_PERIODIC_NO_AFO).to_dict()
    assert doc["status"] == "complete" and doc["global_error"] < 1.0, doc["global_error"]
    g = doc["gait"]
    hip_speed = g["hip_displacement_m"] / g["cycle_time_s"]
    assert g["walking_speed_m_s"] == pytest.approx(hip_speed, rel=0.01)
    assert g["step_length_left_m"] + g["step_length_right_m"] == pytest.approx(
        g["hip_displacement_m"], rel=0.01)
