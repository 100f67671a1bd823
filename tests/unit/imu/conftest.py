"""Shared builders for the IMU tests: small valid sessions made by the IMU forward model."""

from __future__ import annotations

import numpy as np
import pytest

from app.imu.synthetic import (
    ImuNoise,
    analytic_walk,
    imu_from_kinematics,
    prepend_standing,
    session_to_csv,
)

HEADER = "t_s,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2,gyr_x_deg_s,gyr_y_deg_s,gyr_z_deg_s"


def simple_csv(n: int = 600, rate_hz: float = 100.0, extra_meta: str = "") -> str:
    """A still-standing session in canonical CSV (valid: 6 s at 100 Hz)."""
    t = np.arange(n) / rate_hz
    lines = [f"# sample_rate_hz: {rate_hz:g}", *([extra_meta] if extra_meta else []), HEADER]
    lines += [f"{ti:.4f},0.10,0.00,9.81,0.20,{5 * np.sin(3 * ti):.3f},-0.10" for ti in t]
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="session")
def walk():
    """An analytic 16-cycle walk with two turning cycles, after 3 s of standing."""
    w = analytic_walk(16, rng=np.random.default_rng(7), turn_cycles=(8,))
    kin = prepend_standing(w.kinematics, standing_s=3.0)
    return w, kin


@pytest.fixture(scope="session")
def walk_csv(walk) -> bytes:
    _, kin = walk
    session = imu_from_kinematics(kin, rng=np.random.default_rng(3), noise=ImuNoise())
    return session_to_csv(session).encode()
