"""Rule 6 of app.imu.events: the toe-off timed by the end of the push-off (a step-like fall of
the resultant acceleration near the gyroscope's toe-off, before the forward swing)."""

from __future__ import annotations

import numpy as np
import pytest

from app.imu.events import EventConfig, detect_strides
from app.imu.synthetic import analytic_walk

FS = 100.0
GYRO_ONLY = EventConfig(to_push_off_window_s=None)
GYRO_TOL_S = 0.015  # the gyro rule is 11 ms early on this walk's flat-sided minimum


@pytest.fixture(scope="module")
def shank():
    """An analytic walk on a 100 Hz grid: its pitch rate, the TO times, a quiet |a|."""
    w = analytic_walk(10, jitter=0.0, dt_s=0.01, rng=np.random.default_rng(2))
    t = w.kinematics.t_s
    rate = -np.gradient(w.kinematics.shank_angle_deg, t)  # pitch rate (Eq. 3-8 sign)
    return t, rate, w.to_t_s, np.full(t.size, 9.81)


def with_push_off(t, acc, ends, fall_s, rise_s=0.08, height=15.0):
    """|a| plus a push-off bump per toe-off: a ramp up over rise_s, then down over fall_s."""
    a = acc.copy()
    for e in ends:
        up = (t > e - fall_s - rise_s) & (t <= e - fall_s)
        a[up] += height * (t[up] - (e - fall_s - rise_s)) / rise_s
        down = (t > e - fall_s) & (t < e)
        a[down] += height * (e - t[down]) / fall_s
    return a


def detected_to(t, rate, acc, cfg=None):
    ev = detect_strides(t, rate, cfg, acc_norm_m_s2=acc)
    to = ev.to_t_s[np.isfinite(ev.to_t_s)]
    return to[(to > t[0] + 0.5) & (to < t[-1] - 0.5)]  # away from the filters' edges


def nearest(a, b):
    return np.array([b[np.argmin(np.abs(b - x))] - x for x in a])


def test_without_a_push_off_transient_the_gyroscope_minimum_stays(shank):
    t, rate, to_true, acc = shank
    gyro = detected_to(t, rate, acc, GYRO_ONLY)
    assert np.max(np.abs(nearest(to_true[1:-1], gyro))) < GYRO_TOL_S
    np.testing.assert_allclose(detected_to(t, rate, acc), gyro)


@pytest.mark.parametrize("shift_s", [-0.04, 0.03])
def test_a_step_like_fall_near_the_gyroscope_toe_off_times_it(shank, shift_s):
    t, rate, to_true, acc = shank
    ends = to_true + shift_s  # the push-off ends 40 ms before / 30 ms after the gyro minimum
    a = with_push_off(t, acc, ends, fall_s=0.01)
    got = detected_to(t, rate, a)
    err = nearest(ends[1:-1], got)
    assert np.max(np.abs(err)) < 0.008, err
    # the gyroscope-only rule stays at the pitch-rate minimum
    assert np.max(np.abs(nearest(to_true[1:-1], detected_to(t, rate, a, GYRO_ONLY)))) < GYRO_TOL_S


def test_a_smooth_decline_or_a_fall_after_the_swing_began_is_not_a_push_off(shank):
    t, rate, to_true, acc = shank
    gyro = detected_to(t, rate, acc, GYRO_ONLY)
    smooth = with_push_off(t, acc, to_true + 0.03, fall_s=0.06)  # a pendulum-like decline
    np.testing.assert_allclose(detected_to(t, rate, smooth), gyro)
    # a step once the shank swings forward (s > 0 from 70 ms after this walk's toe-off)
    late = with_push_off(t, acc, to_true + 0.095, fall_s=0.01)
    assert np.all(rate[np.searchsorted(t, to_true[1:-1] + 0.09)] < 0)  # pitch falling: swing
    np.testing.assert_allclose(detected_to(t, rate, late), gyro)


def test_a_terminal_swing_knock_larger_than_the_heel_strike_impact_is_not_taken(shank):
    """Rule 5 looks for the impact only once the shank has stopped swinging forward."""
    t, rate, _, acc = shank
    w = analytic_walk(10, jitter=0.0, dt_s=0.01, rng=np.random.default_rng(2))
    a = acc.copy()
    for hs in w.hs_t_s:
        k = int(np.searchsorted(t, hs))
        a[k] += 30.0  # heel-strike impact
        knock = int(np.searchsorted(t, hs - 0.15))
        assert rate[knock] < -50.0  # the shank still swings forward there (s > 0)
        a[knock] += 45.0  # a knee-stop knock, larger
    ev = detect_strides(t, rate, acc_norm_m_s2=a)
    hs = ev.hs_t_s[np.isfinite(ev.hs_t_s)]
    hs = hs[(hs > t[0] + 0.5) & (hs < t[-1] - 0.5)]
    assert hs.size >= 8
    assert np.max(np.abs(nearest(hs, w.hs_t_s))) < 0.011


def test_a_push_off_end_up_to_150_ms_before_the_gyroscope_toe_off_times_it(shank):
    """A stiff AFO can hold the shank still at toe-off, so the pitch-rate minimum comes up to
    0.12 s after the toe leaves (docs/imu.md); the push-off end still times it, once the other
    leg's heel strike (0.3 s before the toe-off here) says where the double stance began."""
    t, rate, to_true, acc = shank
    ends = to_true - 0.12
    r, a = with_contralateral_heel_strike(t, rate, acc, to_true - 0.3)
    got = detected_to(t, r, with_push_off(t, a, ends, fall_s=0.01))
    assert np.max(np.abs(nearest(ends[1:-1], got))) < 0.008
    # without that heel strike the search reaches back 0.1 s only: the gyroscope's toe-off
    gyro = detected_to(t, rate, acc, GYRO_ONLY)
    np.testing.assert_allclose(detected_to(t, rate, with_push_off(t, acc, ends, fall_s=0.01)),
                               gyro)


def with_contralateral_heel_strike(t, rate, acc, strikes, drop_deg_s=100.0):
    """The other leg's heel strike as the AFO shank sees it: its pitch rate cut by
    ``drop_deg_s`` within one sample (recovering over 0.1 s) and a sharp 30 m/s^2 spike of
    |a|."""
    r, a = rate.copy(), acc.copy()
    for hs in strikes:
        after = t >= hs
        r[after] -= drop_deg_s * np.clip(1.0 - (t[after] - hs) / 0.1, 0.0, None)
        k = int(np.searchsorted(t, hs))
        a[k : k + 2] += (30.0, 12.0)
    return r, a


def test_the_other_legs_heel_strike_impact_is_not_a_push_off_end(shank):
    """Its spike falls as steeply as a push-off ends, 0.13 s before the toe-off here (a short
    double stance): rule 6 looks only from 80 ms after that impact (the pitch-rate step)."""
    t, rate, to_true, acc = shank
    r, a = with_contralateral_heel_strike(t, rate, acc, to_true - 0.13)
    gyro = detected_to(t, r, a, GYRO_ONLY)  # the rate's recovery moves it 4 ms earlier
    assert np.max(np.abs(nearest(to_true[1:-1], gyro))) < GYRO_TOL_S + 0.005
    np.testing.assert_allclose(detected_to(t, r, a), gyro)
    # without the bound the spike's fall is taken: the toe-off ~0.13 s early
    unbounded = detected_to(t, r, a, EventConfig(to_push_off_after_contralateral_s=None))
    assert np.median(nearest(to_true[1:-1], unbounded)) < -0.1
    # and a real push-off end after it is still found
    ends = to_true - 0.02
    got = detected_to(t, r, with_push_off(t, a, ends, fall_s=0.01))
    assert np.max(np.abs(nearest(ends[1:-1], got))) < 0.008


@pytest.mark.parametrize("drop_deg_s", [25.0, 0.0])
def test_a_soft_contralateral_heel_strike_leaves_the_window_where_it_was(shank, drop_deg_s):
    """When the other leg's heel strike leaves no pitch-rate step to bound the search (a soft
    strike, or none seen), rule 6 looks only 0.1 s back, as before the widening: the spike
    0.13 s before the toe-off is out of reach."""
    t, rate, to_true, acc = shank
    r, a = with_contralateral_heel_strike(t, rate, acc, to_true - 0.13, drop_deg_s=drop_deg_s)
    gyro = detected_to(t, r, a, GYRO_ONLY)
    np.testing.assert_allclose(detected_to(t, r, a), gyro)
    assert np.max(np.abs(nearest(to_true[1:-1], gyro))) < GYRO_TOL_S + 0.005
