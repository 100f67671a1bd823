"""The knee extension stop (docs/model.md 4, addition 2): with ``knee_stop_push_only`` it is a
non-adhesive contact (its torque pushes the knee out of hyperextension and never holds it);
without it the damper also resists the knee's leaving the stop."""

import numpy as np
import pytest

from app.errors import InputError
from app.model import dynamics as d
from app.model.anthropometry import anthropometry_from_stature
from app.model.cycle import simulate
from app.model.parameters import DEFAULT_LUMPED_PARAMETERS, LumpedParameters, ModelOptions
from app.model.params_vector import parameter_vector
from tests.unit.model.conftest import phase_config

ZERO = LumpedParameters.from_dict({k: 0.0 for k in LumpedParameters().to_dict()})


def _stop_torque(pilot, options: ModelOptions, knee_rad: float, knee_rate_rad_s: float) -> float:
    """The swing knee's torque from the stop alone (every spring and push-off zero)."""
    P = parameter_vector(pilot, ZERO, k_afo_nm_per_deg=0.0, afo_side="none", options=options)
    C = phase_config(pilot, kind=d.TYPE_A)
    # swing leg: thigh angle q1 = 0.3 rad, shank q2 = q1 - knee
    q = np.array([0.1, 0.3, 0.3 - knee_rad, 0.3 - knee_rad])
    qd = np.array([0.5, 2.0, 2.0 - knee_rate_rad_s, 2.0 - knee_rate_rad_s])
    Q, torques = np.zeros(d.NQ), np.zeros(6)
    d.gen_forces(P, C, 0.0, q, qd, Q, torques)
    return float(Q[1])  # the stop acts on the thigh with +stop and on the shank with -stop


@pytest.mark.parametrize("ramp_deg", [0.0, 1.0])
def test_a_push_only_stop_never_pulls_the_knee_back(pilot, ramp_deg) -> None:
    push_only = ModelOptions(knee_stop_push_only=True, knee_stop_ramp_deg=ramp_deg)
    two_way = ModelOptions(knee_stop_ramp_deg=ramp_deg)
    for knee_deg in (-0.5, -1.5, -5.0):
        for rate in (-3.0, 0.0, 1.0, 3.0):  # rad/s; > 0 flexing out of the stop
            got = _stop_torque(pilot, push_only, np.radians(knee_deg), rate)
            assert got >= 0.0
            assert got == pytest.approx(max(_stop_torque(pilot, two_way, np.radians(knee_deg),
                                                          rate), 0.0))
    # leaving the stop fast, just past straight: the two-way damper pulls (negative torque)
    assert _stop_torque(pilot, two_way, np.radians(-1.4), 2.9) < -20.0
    # the stop does nothing to a flexed knee either way
    assert _stop_torque(pilot, push_only, 0.3, -3.0) == 0.0


def test_a_back_knee_just_past_straight_at_toe_off_flexes_freely_with_a_push_only_stop() -> None:
    """A toe-off state of an ``afogait synth`` session (1.62 m, 6.9 N m/deg on the left): the
    AFO-side knee 1.4 deg hyperextended and flexing at 164 deg/s. The two-way stop holds it
    (the rate falls to a third within 10 ms: the double trough the toe-off detector met,
    docs/imu.md); the push-only stop lets the swing knee keep flexing."""
    a = anthropometry_from_stature(1.62, 56.0, "female")
    init = {"theta_deg": [-41.5, -1.4, -1.7, 26.1, 0.0, -26.1],
            "thetadot_deg_s": [107.0, 164.0, -334.0, -146.0, 0.0, 146.0]}
    rates = {}
    for push_only in (False, True):
        res = simulate(a, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=6.9, afo_side="left",
                       start_side="left", initial_state=init, output_dt_s=0.002,
                       options=ModelOptions(knee_stop_push_only=push_only))
        traj = res.to_dict()["trajectory"]
        t = np.asarray(traj["t_s"])
        rates[push_only] = np.asarray(traj["thetadot_deg_s"])[t <= 0.0301, 1]
    assert rates[False][5] < 0.5 * rates[False][0]
    assert np.all(np.diff(rates[True]) > 0.0)


def test_the_option_must_be_a_boolean() -> None:
    with pytest.raises(InputError) as err:
        ModelOptions.from_dict({"knee_stop_push_only": "yes"})
    assert err.value.problems[0].field == "knee_stop_push_only"
