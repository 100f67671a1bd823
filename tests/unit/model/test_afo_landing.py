"""The AFO at the flat-foot heel strike (ModelOptions.afo_landing).

Laying the AFO-side foot flat at heel strike turns its ankle from the swing's neutral to
-phi_S at once. "instant" (the default) lets the AFO spring hold that energy without paying
for it; "energy_balanced" takes it from the kinetic energy at the strike."""

import pytest

from app.model.anthropometry import pilot_subject
from app.model.cycle import run_forward
from app.model.parameters import LumpedParameters, ModelOptions
from app.model.state import initial_state_front_leg_straight

A = pilot_subject()
# the lumped parameters this state was chosen under (the defaults before 2026-12-13)
PARAMS = LumpedParameters(k_112=140.0, k_122=20.0, k_113=20.0, k_123=8.0,
                          k_212=140.0, k_222=20.0, k_213=20.0, k_223=8.0)
# a state that completes a cycle with the AFO (left) under both landings
INIT = initial_state_front_leg_straight(
    A, front_hip_deg=0.54, back_hip_deg=-7.04, back_knee_deg=36.52,
    front_hip_rate_deg_s=-48.5, back_hip_rate_deg_s=338.18, back_knee_rate_deg_s=423.72,
)


def _run(k_afo: float, landing: str):
    return run_forward(A, PARAMS, INIT, k_afo_nm_per_deg=k_afo, afo_side="left",
                       options=ModelOptions(afo_landing=landing))


def test_without_an_afo_the_landing_rule_changes_nothing() -> None:
    instant, balanced = _run(0.0, "instant"), _run(0.0, "energy_balanced")
    assert instant.to_dict() | {"options": None} == balanced.to_dict() | {"options": None}


def test_the_balanced_landing_differs_only_from_the_afo_side_heel_strike_on() -> None:
    instant, balanced = _run(3.4, "instant"), _run(3.4, "energy_balanced")
    assert instant.complete and balanced.complete
    # toe-off right, heel strike right, toe-off left, heel strike left (AFO side): identical
    assert balanced.events_s[:4] == pytest.approx(instant.events_s[:4], abs=1e-12)
    # after it the body has paid the spring energy: it reaches the next toe-off later, slower
    assert balanced.events_s[4] > instant.events_s[4] + 0.05
    assert balanced.gait["walking_speed_m_s"] < instant.gait["walking_speed_m_s"]


def test_a_landing_the_kinetic_energy_cannot_pay_for_ends_the_gait_with_its_reason() -> None:
    r = _run(8.2, "energy_balanced")
    assert r.status == "incomplete"
    assert r.reason == "the kinetic energy at heel strike cannot lay the foot flat against the AFO"


def test_unknown_landing_rule_is_rejected_with_the_choices() -> None:
    from app.errors import InputError

    with pytest.raises(InputError, match="instant, energy_balanced"):
        ModelOptions(afo_landing="soft")
