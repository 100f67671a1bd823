"""The IMU forward model against closed-form kinematics."""

from __future__ import annotations

import numpy as np
import pytest

from app.errors import InputError
from app.imu.io import load_session
from app.imu.synthetic import (
    G_M_S2,
    ImuNoise,
    SegmentKinematics,
    imu_from_kinematics,
    prepend_standing,
    session_to_csv,
)


def pendulum(r_m: float = 0.3, amp_deg: float = 30.0, f_hz: float = 1.0, dt: float = 0.0005):
    """A shank swinging about a fixed knee, the sensor r_m below it on the shank axis."""
    t = np.arange(0, 4, dt)
    w = 2 * np.pi * f_hz
    theta = np.radians(amp_deg) * np.sin(w * t)  # pitch
    knee = np.array([0.0, 0.9])
    z_dir = np.column_stack([np.sin(theta), np.cos(theta)])
    sensor = knee - r_m * z_dir
    kin = SegmentKinematics(t_s=t, shank_angle_deg=-np.degrees(theta), sensor_xy_m=sensor)
    return kin, t, theta, w, r_m


def test_pendulum_accelerometer_is_gravity_plus_tangential_and_centripetal_terms():
    kin, t, theta, w, r = pendulum()
    s = imu_from_kinematics(kin, sample_rate_hz=100, noise=ImuNoise.none(), orientation=None)
    th = np.interp(s.t_s, t, theta)
    thd = np.interp(s.t_s, t, np.gradient(theta, t))
    thdd = -(w**2) * th
    # a = -r thdd x_s + r thd^2 z_s for a point r below the pivot; specific force adds +g up
    expected_x = -r * thdd - G_M_S2 * np.sin(th)
    expected_z = r * thd**2 + G_M_S2 * np.cos(th)
    inner = slice(2, -2)
    assert np.max(np.abs(s.acc_m_s2[inner, 0] - expected_x[inner])) < 1e-3
    assert np.max(np.abs(s.acc_m_s2[inner, 2] - expected_z[inner])) < 1e-3
    assert np.max(np.abs(s.acc_m_s2[:, 1])) == 0.0


def test_gyroscope_y_is_the_pitch_rate_and_positive_when_the_top_moves_forward():
    kin, t, theta, w, _ = pendulum()
    s = imu_from_kinematics(kin, sample_rate_hz=100, noise=ImuNoise.none())
    rate = np.degrees(np.interp(s.t_s, t, np.radians(30.0) * w * np.cos(w * t)))
    assert np.max(np.abs(s.gyr_deg_s[2:-2, 1] - rate[2:-2])) < 0.01
    assert np.max(np.abs(s.euler_deg[:, 1] - np.degrees(np.interp(s.t_s, t, theta)))) < 1e-9


def test_turning_shows_on_gyro_x_and_z_by_the_pitch():
    t = np.arange(0, 2, 0.001)
    pitch = np.full_like(t, 30.0)
    kin = SegmentKinematics(
        t_s=t, shank_angle_deg=-pitch, sensor_xy_m=np.zeros((t.size, 2)), heading_deg=90.0 * t
    )
    s = imu_from_kinematics(kin, noise=ImuNoise.none())
    assert s.gyr_deg_s[5, 0] == pytest.approx(-90.0 * np.sin(np.radians(30)))
    assert s.gyr_deg_s[5, 2] == pytest.approx(90.0 * np.cos(np.radians(30)))


def test_standing_reads_plus_g_on_z_and_nothing_on_the_gyro():
    t = np.arange(0, 1, 0.01)
    kin = SegmentKinematics(
        t_s=t, shank_angle_deg=np.zeros_like(t), sensor_xy_m=np.tile([0.0, 0.35], (t.size, 1))
    )
    s = imu_from_kinematics(kin, noise=ImuNoise.none())
    assert np.allclose(s.acc_m_s2, [0.0, 0.0, G_M_S2])
    assert np.allclose(s.gyr_deg_s, 0.0)


def test_noise_and_bias_have_the_requested_size():
    t = np.arange(0, 60, 0.01)
    kin = SegmentKinematics(
        t_s=t, shank_angle_deg=np.zeros_like(t), sensor_xy_m=np.tile([0.0, 0.35], (t.size, 1))
    )
    noise = ImuNoise(
        acc_noise_m_s2=0.2,
        gyr_noise_deg_s=1.0,
        acc_bias_m_s2=0.0,
        gyr_bias_deg_s=0.0,
        gyr_bias_walk_deg_s_per_sqrt_s=0.0,
        quantize=False,
    )
    s = imu_from_kinematics(kin, noise=noise, rng=np.random.default_rng(1))
    assert np.std(s.acc_m_s2[:, 0]) == pytest.approx(0.2, rel=0.05)
    assert np.std(s.gyr_deg_s[:, 1]) == pytest.approx(1.0, rel=0.05)


def test_standing_lead_in_joins_the_walk_without_a_jump(walk):
    w, kin = walk
    assert kin.t_s[0] == pytest.approx(w.kinematics.t_s[0] - 4.0, abs=0.01)
    rate = np.gradient(kin.shank_angle_deg, kin.t_s)
    j = int(np.searchsorted(kin.t_s, w.kinematics.t_s[0]))
    assert np.max(np.abs(np.diff(rate[j - 20 : j + 3]))) < 5.0  # deg/s per 2 ms: no jump
    assert rate[j] == pytest.approx(rate[j - 1], abs=2.0)
    assert np.all(kin.shank_angle_deg[:100] == 0.0)


def test_written_csv_reloads_to_the_same_samples(walk):
    _, kin = walk
    s = imu_from_kinematics(kin, rng=np.random.default_rng(5))
    back = load_session(session_to_csv(s).encode(), source_name="w.csv")
    assert back.n_samples == s.n_samples
    assert np.allclose(back.gyr_deg_s, s.gyr_deg_s, atol=1e-4)
    assert np.allclose(back.euler_deg, s.euler_deg, atol=1e-4)


def test_bad_kinematics_are_rejected():
    t = np.arange(5.0)
    with pytest.raises(InputError, match="must increase"):
        SegmentKinematics(t_s=t[::-1], shank_angle_deg=t, sensor_xy_m=np.zeros((5, 2)))
    with pytest.raises(InputError, match="share the time base"):
        SegmentKinematics(t_s=t, shank_angle_deg=t[:4], sensor_xy_m=np.zeros((5, 2)))
    kin = SegmentKinematics(t_s=t, shank_angle_deg=t, sensor_xy_m=np.zeros((5, 2)))
    with pytest.raises(InputError, match="orientation"):
        imu_from_kinematics(kin, orientation="matrix")
    with pytest.raises(InputError, match="standing_s"):
        prepend_standing(kin, standing_s=-1.0)
