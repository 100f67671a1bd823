"""Initial-state builders: Eq. 2-16..2-21 and Eq. 3-4..3-10 (corrected) put the feet on the
ground; infeasible geometry is rejected with the numbers."""

import numpy as np
import pytest

from app.errors import InputError
from app.model.anthropometry import pilot_subject
from app.model.kinematics import body_points
from app.model.search import SENSITIVITY_GRID, grid_states
from app.model.state import (
    MAX_JOINT_RATE_DEG_S,
    chapter2_arrays,
    complete_state,
    foot_pitch_coordinates,
    initial_state_from_shank_pitch,
    initial_state_front_leg_straight,
    reduced_from_foot_pitch,
)

A = pilot_subject()


def _hip_height(theta_deg):
    # front (left) leg straight, foot flat: hip at h + (L1 + L2) cos theta_11
    return A.ankle_height_m + (A.upper_leg_m + A.lower_leg_m) * np.cos(np.radians(theta_deg[0]))


def test_chapter2_state_has_front_foot_flat_and_back_toe_on_ground() -> None:
    s = initial_state_front_leg_straight(
        A, front_hip_deg=20, back_hip_deg=-15, back_knee_deg=35, front_hip_rate_deg_s=-150,
        back_hip_rate_deg_s=150, back_knee_rate_deg_s=200,
    )
    th = s.theta_deg
    assert th[1] == 0 and th[2] == pytest.approx(-20)  # Eq. 2-17, 2-18
    assert s.thetadot_deg_s[2] == pytest.approx(150)  # Eq. 2-19
    pts = body_points(A, th, [0.0, _hip_height(th)])
    assert pts["toe_right"][1] == pytest.approx(0.0, abs=1e-9)
    assert pts["heel_left"][1] == pytest.approx(0.0, abs=1e-9)
    assert pts["toe_left"][1] == pytest.approx(0.0, abs=1e-9)


def test_chapter2_back_ankle_rate_keeps_the_back_toe_on_the_ground() -> None:
    kw = dict(front_hip_deg=22, back_hip_deg=-12, back_knee_deg=38, front_hip_rate_deg_s=-150,
              back_hip_rate_deg_s=100, back_knee_rate_deg_s=250)
    s0 = initial_state_front_leg_straight(A, **kw)
    dt = 1e-6
    th1 = np.array(s0.theta_deg) + dt * np.array(s0.thetadot_deg_s)
    toe = body_points(A, th1, [0.0, _hip_height(th1)])["toe_right"][1]
    assert abs(toe) / dt < 1e-4  # vertical toe velocity ~ 0 (m/s)


def test_table_2_7_no_afo_state_is_geometrically_infeasible() -> None:
    with pytest.raises(InputError) as exc:
        initial_state_front_leg_straight(
            A, front_hip_deg=19, back_hip_deg=-19, back_knee_deg=32, front_hip_rate_deg_s=-150,
            back_hip_rate_deg_s=150, back_knee_rate_deg_s=200,
        )
    assert "0.196 m" in str(exc.value) and "0.184 m" in str(exc.value)


def test_state_near_the_vertical_ankle_toe_line_is_rejected_not_given_a_huge_rate() -> None:
    # The back ankle is 0.181 m up, the ankle-toe reach 0.184 m: the toe constraint is nearly
    # singular and would need a back-ankle rate far beyond any walking ankle's.
    kw = dict(front_hip_deg=5, back_hip_deg=-5, back_knee_deg=39, front_hip_rate_deg_s=-100,
              back_hip_rate_deg_s=100, back_knee_rate_deg_s=300)
    with pytest.raises(InputError) as exc:
        initial_state_front_leg_straight(A, **kw)
    message = str(exc.value)
    assert "back-ankle rate" in message and "1500 deg/s bound" in message
    _, _, ok = chapter2_arrays(A, *[[v] for v in kw.values()])
    assert not ok[0]


def test_every_feasible_grid_state_has_bounded_rates() -> None:
    _, THD, ok = chapter2_arrays(A, *grid_states(SENSITIVITY_GRID).T)
    assert ok.sum() > 2000
    assert np.degrees(np.abs(THD[ok])).max() <= MAX_JOINT_RATE_DEG_S


def test_left_start_mirrors_the_sides() -> None:
    kw = dict(front_hip_deg=20, back_hip_deg=-15, back_knee_deg=35, front_hip_rate_deg_s=-150,
              back_hip_rate_deg_s=150, back_knee_rate_deg_s=200)
    r = initial_state_front_leg_straight(A, start_side="right", **kw)
    l_ = initial_state_front_leg_straight(A, start_side="left", **kw)
    assert np.allclose(l_.theta_deg, r.theta_deg[3:] + r.theta_deg[:3])


def test_chapter3_state_puts_both_feet_on_the_ground_and_matches_shank_pitch() -> None:
    s = initial_state_from_shank_pitch(
        A, shank_pitch_deg=50, shank_pitch_rate_deg_s=166, back_hip_deg=-10,
        back_hip_rate_deg_s=120, back_ankle_deg=-20, back_ankle_rate_deg_s=-300,
        back_side="left",
    )
    th = s.theta_deg
    assert th[1] - th[0] == pytest.approx(50)  # Eq. 3-7
    assert th[4] == 0 and th[5] == pytest.approx(-th[3])  # Eq. 3-4, 3-5
    hip_y = A.ankle_height_m + (A.upper_leg_m + A.lower_leg_m) * np.cos(np.radians(th[3]))
    pts = body_points(A, th, [0.0, hip_y])
    assert pts["toe_left"][1] == pytest.approx(0.0, abs=1e-9)
    assert pts["heel_right"][1] == pytest.approx(0.0, abs=1e-9)
    dt = 1e-6
    th1 = np.array(th) + dt * np.array(s.thetadot_deg_s)
    hip1 = A.ankle_height_m + (A.upper_leg_m + A.lower_leg_m) * np.cos(np.radians(th1[3]))
    assert abs(body_points(A, th1, [0.0, hip1])["toe_left"][1]) / dt < 1e-4


def test_chapter3_infeasible_pitch_is_rejected() -> None:
    with pytest.raises(InputError) as exc:
        initial_state_from_shank_pitch(
            A, shank_pitch_deg=0, shank_pitch_rate_deg_s=0, back_hip_deg=0,
            back_hip_rate_deg_s=0, back_ankle_deg=-60, back_ankle_rate_deg_s=0,
        )
    assert exc.value.problems[0].field == "shank_pitch_deg"


def test_complete_state_recomputes_dependent_entries() -> None:
    s = complete_state(A, [20, 7, 3, -15, 35, 99], [-150, 5, 0, 150, 200, 0])
    assert s.theta_deg[1] == 0 and s.theta_deg[2] == pytest.approx(-20)
    assert s.theta_deg[5] != 99


@pytest.mark.parametrize(
    ("theta", "thetadot", "field", "message"),
    [
        ([20, 0, -20, -15, 35], [0] * 6, "theta_deg",
         "must be a list of six numbers (theta_11 .. theta_23)"),
        ([20, 0, -20, -15, 35, 0], {"a": 1}, "thetadot_deg_s",
         "must be a list of six numbers (theta_11 .. theta_23)"),
        ([20, 0, -20, -15, 35, "x"], [0] * 6, "theta_deg", "must be a list of six finite numbers"),
        ([20, 0, -20, -15, 35, True], [0] * 6, "theta_deg", "must be a list of six finite numbers"),
        ([20, 0, -20, -15, 35, 0], [0, 0, float("nan"), 0, 0, 0], "thetadot_deg_s",
         "must be a list of six finite numbers"),
        ([80, 0, -20, -15, 35, 0], [0] * 6, "theta_deg[0]",
         "hip angle 80 deg is outside [-60, 60] deg"),
        ([20, 0, -20, -61.5, 35, 0], [0] * 6, "theta_deg[3]",
         "hip angle -61.5 deg is outside [-60, 60] deg"),
        ([20, 0, -20, -15, 120, 0], [0] * 6, "theta_deg[4]",
         "back knee angle 120 deg is outside [-5, 90] deg"),
        ([20, 0, -20, -15, -6, 0], [0] * 6, "theta_deg[4]",
         "back knee angle -6 deg is outside [-5, 90] deg"),
        ([20, 0, -20, -15, 35, 0], [0, 0, 0, 9000, 0, 0], "thetadot_deg_s[3]",
         "rate 9000 deg/s is outside [-1500, 1500] deg/s"),
        ([20, 0, -20, -15, 35, 0], [0, 0, 0, 0, 0, -1500.5], "thetadot_deg_s[5]",
         "rate -1500.5 deg/s is outside [-1500, 1500] deg/s"),
    ],
)
def test_complete_state_rejects_bad_vectors(theta, thetadot, field, message) -> None:
    with pytest.raises(InputError) as exc:
        complete_state(A, theta, thetadot)
    assert exc.value.problems[0].field == field
    assert exc.value.problems[0].message == message


def test_complete_state_range_limits_are_inclusive() -> None:
    """The rate bound itself is allowed (the message's closed interval): +-1500 deg/s in the
    entries that are recomputed from the geometry (front knee and ankle, back ankle) pass the
    check."""
    assert MAX_JOINT_RATE_DEG_S == 1500.0
    s = complete_state(A, [20, 0, -20, -15, 35, 0], [-150, 1500, -1500, 150, 200, 1500])
    assert s.thetadot_deg_s[3] == 150


def test_foot_pitch_coordinates_round_trip_every_feasible_grid_state() -> None:
    X = grid_states(SENSITIVITY_GRID)
    _, _, ok = chapter2_arrays(A, *X.T)
    Z = foot_pitch_coordinates(A, X)
    assert np.isnan(Z[~ok]).all() and np.isfinite(Z[ok]).all()
    back, inside = reduced_from_foot_pitch(A, Z[ok])
    assert inside.all()
    assert np.allclose(back, X[ok], atol=1e-9)


def test_in_foot_pitch_coordinates_the_back_knee_is_well_conditioned_at_toe_off() -> None:
    # the pilot's periodic no-AFO toe-off state: the back foot pitched ~60 deg, near the
    # vertical ankle-toe line, where the seed's coordinates amplify the back knee
    x = np.array([4.3824, -16.4101, 24.5715, -42.2459, 286.1270, 449.6712])
    z = foot_pitch_coordinates(A, x)[0]
    assert -62 < z[2] < -58
    third = np.array([0, 0, 0.05, 0, 0, 0])  # 0.05 deg on the third coordinate
    nudged = x + third
    ankle_rate_shift = abs(foot_pitch_coordinates(A, nudged)[0, 5] - z[5])
    assert ankle_rate_shift > 30  # deg/s of foot-pitch rate per 0.05 deg of back knee
    knee_shift = abs(reduced_from_foot_pitch(A, z + third)[0][0, 2] - x[2])
    assert knee_shift < 0.01  # deg of back knee per 0.05 deg of foot pitch
