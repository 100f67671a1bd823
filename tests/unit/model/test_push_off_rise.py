"""A push-off that rises over the double stance, ``ModelOptions.push_off_rise_s``: the active
push-off r_i32 M0 fade goes linearly from zero at the heel strike that starts the double stance
to its full value ``push_off_rise_s`` later; the AFO's passive spring is not ramped. Off (0) it
changes no bit of the model; on, the kernel ramps from the strike (not from the toe-off before
it), the push-off's work stays in the bookkeeping, and the kernel equals app.model.dynamics."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from app.errors import InputError
from app.model import dynamics as d
from app.model import kernel as K  # noqa: N812
from app.model.anthropometry import anthropometry_from_stature
from app.model.parameters import DEFAULT_LUMPED_PARAMETERS, ModelOptions
from app.model.params_vector import parameter_vector
from app.model.phase import PhaseSystem
from tests.unit.model.conftest import PASSIVE, ZERO_LUMPED, phase_config
from tests.unit.model.data.make_gastrocnemius_reference import (
    CONDITIONS,
    REC_NAMES,
    afo_side,
    record,
)
from tests.unit.model.test_kernel_fast_path import (
    assert_kernel_forces_equal_dynamics,
    random_state,
)

REF = np.load(Path(__file__).parent / "data" / "gastrocnemius_off_reference.npz")
RISE_S = 0.1


def _P(pilot, rise_s: float, k_afo: float = 3.4) -> np.ndarray:
    return parameter_vector(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=k_afo,
                            afo_side=afo_side(k_afo),
                            options=ModelOptions(push_off_rise_s=rise_s))


@pytest.mark.parametrize("name", sorted(CONDITIONS))
def test_off_it_reproduces_the_pilot_cycles_of_the_model_before_it_bit_for_bit(pilot,
                                                                             name) -> None:
    k, th, thd = CONDITIONS[name]
    got = record(_P(pilot, 0.0, k), th, thd)
    assert got["res"][K.R_STATUS] == 1.0
    for key in ("res", *REC_NAMES):
        want = REF[f"{name}/{key}"]
        assert got[key].shape == want.shape, key
        assert np.array_equal(got[key], want, equal_nan=True), key


def test_in_double_stance_the_active_push_off_rises_linearly_from_the_strike(pilot) -> None:
    off, on = _P(pilot, 0.0), _P(pilot, RISE_S)
    rng = np.random.default_rng(21)
    for st in (0, 1):
        C = phase_config(pilot, kind=d.TYPE_B)
        C[d.C_ST] = st
        C[d.C_T0] = 0.37  # the double stance's heel strike
        for since_s, share in ((-0.01, 0.0), (0.0, 0.0), (0.025, 0.25), (0.07, 0.7),
                               (0.1, 1.0), (0.4, 1.0)):
            y = random_state(rng)
            q, qd = y[:d.NQ], y[d.NQ:]
            t = 0.37 + since_s
            Q0, tq0, Q1, tq1 = np.zeros(d.NQ), np.zeros(6), np.zeros(d.NQ), np.zeros(6)
            d.gen_forces(off, C, t, q, qd, Q0, tq0)
            d.gen_forces(on, C, t, q, qd, Q1, tq1)
            push = -tq0[4]  # the full active push-off r M0 fade
            assert push > 0.0 or (q[3] - q[2]) <= -np.radians(20.0)
            assert -tq1[4] == pytest.approx(share * push, abs=1e-12)
            # the missing part of the push-off is the only change: the back ankle's torque
            # acts on the back foot (+) and the back shank (-); the AFO spring is untouched
            lost = (1.0 - share) * push
            np.testing.assert_allclose(Q1 - Q0, [0.0, 0.0, -lost, lost], atol=1e-9)
            assert np.array_equal(np.delete(tq1, 4), np.delete(tq0, 4))


def test_it_does_nothing_in_single_stance_and_swing(pilot) -> None:
    off, on = _P(pilot, 0.0), _P(pilot, 0.5)
    rng = np.random.default_rng(22)
    C = phase_config(pilot, kind=d.TYPE_A)
    for _ in range(20):
        y = random_state(rng)
        t = float(rng.uniform(0.0, 0.3))
        Q0, tq0, Q1, tq1 = np.zeros(d.NQ), np.zeros(6), np.zeros(d.NQ), np.zeros(6)
        d.gen_forces(off, C, t, y[:d.NQ], y[d.NQ:], Q0, tq0)
        d.gen_forces(on, C, t, y[:d.NQ], y[d.NQ:], Q1, tq1)
        assert np.array_equal(Q0, Q1) and np.array_equal(tq0, tq1)


def test_the_reported_joint_power_is_the_rate_of_change_of_the_mechanical_energy(pilot) -> None:
    """Springs, AFO, knee stop and Baumgarte off, only the (ramping) push-off acting: dE/dt is
    the reported push-off power, the ramped torque's, not the full one's."""
    params = replace(ZERO_LUMPED, r_132=1.5, r_232=1.5)
    P = parameter_vector(pilot, params, k_afo_nm_per_deg=0.0, afo_side="none",
                         options=replace(PASSIVE, push_off_rise_s=RISE_S))
    C = phase_config(pilot, kind=d.TYPE_B)
    q0 = np.array([0.3, -0.35, -0.7, -0.3])
    C[d.C_TX], C[d.C_TY] = PhaseSystem(P, C).point_m(d.PT_O_TOE, q0)
    system = PhaseSystem(P, C)
    eps = 1e-7
    J = np.stack([(system.point_m(d.PT_O_TOE, q0 + eps * e) - system.point_m(d.PT_O_TOE, q0))
                  / eps for e in np.eye(4)], axis=1)
    free = np.array([-1.0, 0.5, -1.5, 2.0])
    qd0 = free - np.linalg.pinv(J) @ (J @ free)  # rates that keep the toe pinned
    y = np.concatenate([q0, qd0])
    t = 0.04  # 40 % of the rise
    f = system.rhs(t, y)
    h = 1e-6
    dE_dt = (system.energy_j(y + h * f) - system.energy_j(y - h * f)) / (2 * h)
    Q, tq = np.zeros(d.NQ), np.zeros(6)
    d.gen_forces(P, C, t, q0, qd0, Q, tq)
    power = tq[0] * tq[1] + tq[2] * tq[3] + tq[4] * tq[5]
    full = np.zeros(6)
    d.gen_forces(replace_rise(P, 0.0), C, t, q0, qd0, np.zeros(d.NQ), full)
    assert tq[4] == pytest.approx(0.4 * full[4])
    assert abs(power) > 1.0
    assert dE_dt == pytest.approx(power, rel=1e-5)


def replace_rise(P: np.ndarray, rise_s: float) -> np.ndarray:
    out = P.copy()
    out[d.P_PUSHRISE] = rise_s
    return out


@pytest.mark.parametrize("name", ["k3.4", "k6.9"])
def test_the_kernel_ramps_from_each_heel_strike(pilot, name) -> None:
    """From the same state: in the first 20 ms of each double stance the back toe carries less
    with the ramp (less push-off), and the first single stance, before any double stance, is
    the same to the bit. Were the ramp timed from the toe-off before (the phase start the
    kernel kept until then), it would be over long before the strike and change nothing."""
    k, th, thd = CONDITIONS[name]
    off = record(_P(pilot, 0.0, k), th, thd)
    on = record(_P(pilot, RISE_S, k), th, thd)
    t_hs = off["res"][K.R_T + 1]
    n = int((off["t"] < t_hs).sum())
    assert n > 20 and on["res"][K.R_T + 1] == t_hs
    assert np.array_equal(on["t"][:n], off["t"][:n])
    assert np.array_equal(on["th"][:n], off["th"][:n])
    for k_phase in (1, 3):  # the two double stances
        t_off = off["res"][K.R_T + k_phase]
        t_on = on["res"][K.R_T + k_phase]
        early_off = (off["phase"] == k_phase) & (off["t"] > t_off) & (off["t"] < t_off + 0.02)
        early_on = (on["phase"] == k_phase) & (on["t"] > t_on) & (on["t"] < t_on + 0.02)
        assert early_off.sum() >= 5 and early_on.sum() >= 5
        back_off = off["f"][early_off, 1].mean()
        back_on = on["f"][early_on, 1].mean()
        assert back_on < back_off - 100.0, (k_phase, back_on, back_off)


@pytest.mark.parametrize("rise_s", [0.0, 0.08])
def test_the_kernel_equals_dynamics_with_the_option(pilot, rise_s) -> None:
    """Over the rise: each phase's double stance started at a random C_T0, the states at
    -0.02..0.12 s from it."""
    def started(rng: np.random.Generator, C: np.ndarray) -> None:
        C[d.C_T0] = float(rng.uniform(0.0, 0.5))

    assert_kernel_forces_equal_dynamics(
        _P(pilot, rise_s), np.random.default_rng(23), states_per_phase=6, prepare=started,
        time_of=lambda rng, C: C[d.C_T0] + float(rng.uniform(-0.02, 0.12)))


def test_the_rise_and_swing_ankle_times_follow_the_body_clock_under_similarity_scaling() -> None:
    body = anthropometry_from_stature(1.95, 95.0, "male")
    for scaling, factor in (("similarity", np.sqrt(body.leg_length_m / (0.41 + 0.40 + 0.07))),
                            ("none", 1.0)):
        P = parameter_vector(body, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=0.0,
                             afo_side="none",
                             options=ModelOptions(push_off_rise_s=0.1, swing_ankle_tau_s=0.05,
                                                 constants_scaling=scaling))
        assert P[d.P_PUSHRISE] == pytest.approx(0.1 * factor)
        assert P[d.P_TAU] == pytest.approx(0.05 * factor)
        assert P[d.P_DT] == pytest.approx(0.002 * factor)


@pytest.mark.parametrize(("value", "message"), [
    (0.6, "0.6 is outside [0, 0.5] s"),
    (-0.1, "-0.1 must be a finite number >= 0"),
])
def test_a_rise_time_outside_0_to_half_a_second_is_rejected(value, message) -> None:
    with pytest.raises(InputError) as err:
        ModelOptions.from_dict({"push_off_rise_s": value})
    assert err.value.problems[0].field == "push_off_rise_s"
    assert err.value.problems[0].message == message
    assert ModelOptions.from_dict({"push_off_rise_s": 0.5}).push_off_rise_s == 0.5
