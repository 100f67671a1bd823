"""A session cycle's analysis entry keeps its forward pass's clearance diagnostics (how far the
swing toe clears the ground, each heel's height just before its strike), so the API and the
dashboard state the model's own numbers rather than only what the animation's samples show."""

from __future__ import annotations

import json

import pytest

from app.analysis.session import CYCLE_DIAGNOSTICS, analyze_cycle
from app.model.cycle import simulate
from app.model.inverse import InverseOptions
from app.model.parameters import LumpedParameters
from tests.unit.inverse.ideal_imu import ideal_measurement, walking_cycle

SUBJECT = {"stature_m": 1.78, "mass_kg": 68.4, "sex": "male"}
K_AFO = 3.4


def test_a_cycle_entry_carries_the_forward_passes_clearance_diagnostics() -> None:
    anth, doc, params = walking_cycle(k_afo_nm_per_deg=K_AFO)
    m = ideal_measurement(anth, doc, params, k_afo_nm_per_deg=K_AFO)
    entry = analyze_cycle(m["targets"].to_dict(), subject=SUBJECT, k_afo_nm_per_deg=K_AFO,
                          afo_side="left", warm_start=[m["x"].tolist()],
                          options=InverseOptions(max_evaluations=150), include_trajectory=False)
    assert CYCLE_DIAGNOSTICS == ("min_swing_toe_clearance_m", "heel_height_before_strike_m")
    assert set(entry["diagnostics"]) == set(CYCLE_DIAGNOSTICS)
    # the numbers of the forward pass the entry's gait comes from: the same state and parameters
    ic = entry["initial_conditions"]
    again = simulate(anth, LumpedParameters.from_dict(entry["model_lumped_parameters"]),
                     k_afo_nm_per_deg=K_AFO, afo_side="left", start_side="left",
                     initial_state={"theta_deg": ic["theta_deg"],
                                    "thetadot_deg_s": ic["thetadot_deg_s"]}).to_dict()
    assert again["gait"]["step_length_left_m"] == pytest.approx(
        entry["gait"]["step_length_left_m"], abs=1e-9)
    clearance = entry["diagnostics"]["min_swing_toe_clearance_m"]
    assert clearance == pytest.approx(again["diagnostics"]["min_swing_toe_clearance_m"], abs=1e-9)
    assert clearance < 0  # the model's known limitation: the swing toe passes below the ground
    heels = entry["diagnostics"]["heel_height_before_strike_m"]
    assert heels == pytest.approx(again["diagnostics"]["heel_height_before_strike_m"], abs=1e-9)
    assert len(heels) == 2 and all(isinstance(h, float) for h in heels)  # [left, right]
    json.dumps(entry, allow_nan=False)
