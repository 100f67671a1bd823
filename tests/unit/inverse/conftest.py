"""Fixtures shared by the inverse-mode tests."""

from __future__ import annotations

import pytest

from app.imu.forward import SynthConfig, SynthResult, synthesize_session


@pytest.fixture(scope="session")
def short_session() -> SynthResult:
    """A four-cycle ``afogait synth`` session (1.78 m 68.4 kg male, 3.4 N m/deg AFO on the left,
    seed 3), for the tests of what the IMU pipeline reads of the other leg."""
    return synthesize_session(
        SynthConfig(stature_m=1.78, mass_kg=68.4, sex="male", k_afo_nm_per_deg=3.4, cycles=4,
                    seed=3)
    )
