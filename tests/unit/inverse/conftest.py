"""Fixtures shared by the inverse-mode tests."""

from __future__ import annotations

from typing import Any

import pytest

from app.imu.forward import SynthConfig, SynthResult, synthesize_session
from tests.unit.inverse.ideal_imu import walking_cycle


@pytest.fixture(scope="session")
def short_session() -> SynthResult:
    """A four-cycle ``afogait synth`` session (1.78 m 68.4 kg male, 3.4 N m/deg AFO on the left,
    seed 3), for the tests of what the IMU pipeline reads of the other leg."""
    return synthesize_session(
        SynthConfig(stature_m=1.78, mass_kg=68.4, sex="male", k_afo_nm_per_deg=3.4, cycles=4,
                    seed=3)
    )


@pytest.fixture(scope="session")
def walked_cycle() -> tuple[Any, dict, dict[str, float]]:
    """The cycle the model walks from the AFO (left) toe-off at 3.4 N m/deg
    (:func:`~tests.unit.inverse.ideal_imu.walking_cycle`, trajectory every 1 ms): the
    anthropometry, the ``simulate`` document and the lumped parameters. Read-only."""
    return walking_cycle(k_afo_nm_per_deg=3.4, output_dt_s=0.001)
