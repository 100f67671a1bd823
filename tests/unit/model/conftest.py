"""Shared fixtures of the model tests."""

import numpy as np
import pytest

from app.model import dynamics as d
from app.model.anthropometry import pilot_subject
from app.model.parameters import LumpedParameters, ModelOptions
from app.model.params_vector import parameter_vector

ZERO_LUMPED = LumpedParameters.from_dict({k: 0.0 for k in LumpedParameters().to_dict()})
PASSIVE = ModelOptions(knee_stop_k_nm_per_rad=0.0, knee_stop_c_nms_per_rad=0.0,
                       swing_knee_rest_deg=0.0, push_off_fade_deg=0.0, swing_ankle_tau_s=0.0,
                       baumgarte_per_s=0.0)


@pytest.fixture(scope="session")
def pilot():
    return pilot_subject()


@pytest.fixture(scope="session")
def passive_P(pilot):
    """Parameter vector with every actuation off (springs, push-off, AFO, knee stop)."""
    return parameter_vector(pilot, ZERO_LUMPED, k_afo_nm_per_deg=0.0, afo_side="none",
                            options=PASSIVE)


def phase_config(pilot, *, kind: int, mode: int = d.MODE_ANKLE, bflat: float = 0.0,
                 thk: float = 0.0, tha: float = 0.0) -> np.ndarray:
    C = np.zeros(d.NC)
    C[d.C_TYPE] = kind
    C[d.C_ST] = 0
    C[d.C_MODE] = mode
    C[d.C_PX] = 0.0
    C[d.C_PY] = pilot.ankle_height_m if mode == d.MODE_ANKLE else 0.0
    C[d.C_THK] = thk
    C[d.C_THA] = tha
    C[d.C_BFLAT] = bflat
    return C
