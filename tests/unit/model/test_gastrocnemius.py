"""A biarticular (gastrocnemius) push-off, ``ModelOptions.gastrocnemius_knee_ratio``: in double
stance the back knee gets a flexing torque of ratio x the active push-off torque r_i32 M0 fade
(Neptune, Kautz & Zajac 2001: the gastrocnemius accelerates the knee into flexion in pre-swing).
Off (0) it changes no bit of the model; on, it flexes the back knee, its work is in the joint
work bookkeeping, and the kernel's hot path equals app.model.dynamics with it."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from app.errors import InputError
from app.model import dynamics as d
from app.model import kernel as K  # noqa: N812
from app.model.cycle import coerce_initial_state, run_forward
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


def _P(pilot, ratio: float, k_afo: float = 3.4, **options) -> np.ndarray:
    return parameter_vector(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=k_afo,
                            afo_side=afo_side(k_afo),
                            options=ModelOptions(gastrocnemius_knee_ratio=ratio, **options))


@pytest.mark.parametrize("name", sorted(CONDITIONS))
def test_off_it_reproduces_the_pilot_cycles_of_the_model_before_it_bit_for_bit(pilot,
                                                                             name) -> None:
    k, th, thd = CONDITIONS[name]
    got = record(_P(pilot, 0.0, k), th, thd)
    assert got["res"][K.R_STATUS] == 1.0  # a complete cycle: every phase was run
    for key in ("res", *REC_NAMES):
        want = REF[f"{name}/{key}"]
        assert got[key].shape == want.shape, key
        assert np.array_equal(got[key], want, equal_nan=True), key


def test_in_double_stance_it_is_a_flexing_back_knee_torque_of_ratio_times_the_push_off(
        pilot) -> None:
    ratio = 0.3
    off, on = _P(pilot, 0.0), _P(pilot, ratio)
    rng = np.random.default_rng(11)
    for st in (0, 1):
        C = phase_config(pilot, kind=d.TYPE_B)
        C[d.C_ST] = st
        for _ in range(20):
            y = random_state(rng)
            q, qd = y[:d.NQ], y[d.NQ:]
            Q0, tq0, Q1, tq1 = np.zeros(d.NQ), np.zeros(6), np.zeros(d.NQ), np.zeros(6)
            d.gen_forces(off, C, 0.0, q, qd, Q0, tq0)
            d.gen_forces(on, C, 0.0, q, qd, Q1, tq1)
            push = -tq0[4]  # the active push-off r M0 fade (the AFO spring is not in it)
            back = 1 - st
            assert push == pytest.approx(
                DEFAULT_LUMPED_PARAMETERS.side(back + 1)[2] * pilot.body_mass_kg
                * min(1.0, max(0.0, 1.0 + (q[3] - q[2]) / np.radians(20.0))))
            g = ratio * push
            # knee flexion th2 = q1 - q2: +g on the thigh, -g on the shank
            np.testing.assert_allclose(Q1 - Q0, [0.0, g, -g, 0.0], atol=1e-12)
            assert tq1[2] == pytest.approx(tq0[2] + g)  # the knee's reported muscle torque
            assert tq1[3] == tq0[3] == qd[1] - qd[2]
            assert np.array_equal(np.delete(tq1, 2), np.delete(tq0, 2))


def test_it_does_nothing_in_single_stance_and_swing(pilot) -> None:
    off, on = _P(pilot, 0.0), _P(pilot, 0.5)
    rng = np.random.default_rng(12)
    C = phase_config(pilot, kind=d.TYPE_A)
    for _ in range(20):
        y = random_state(rng)
        Q0, tq0, Q1, tq1 = np.zeros(d.NQ), np.zeros(6), np.zeros(d.NQ), np.zeros(6)
        d.gen_forces(off, C, 0.0, y[:d.NQ], y[d.NQ:], Q0, tq0)
        d.gen_forces(on, C, 0.0, y[:d.NQ], y[d.NQ:], Q1, tq1)
        assert np.array_equal(Q0, Q1) and np.array_equal(tq0, tq1)


@pytest.mark.parametrize("bflat", [0.0, 1.0])
def test_it_increases_the_back_knee_flexion_acceleration_with_the_toe_pinned(pilot,
                                                                             bflat) -> None:
    """The constrained mobility J-projected M^-1 is positive semi-definite, so a flexing torque
    can only raise the knee's flexion acceleration; with the toe pinned it strictly does."""
    off, on = _P(pilot, 0.0), _P(pilot, 0.3)
    rng = np.random.default_rng(13)
    tables = d.new_tables()
    bm, bI, bw = np.zeros(d.NB), np.zeros(d.NB), np.zeros(d.NB, np.int64)
    ws = d.make_ws()
    C = phase_config(pilot, kind=d.TYPE_B, bflat=bflat)
    d.build_reduced(on, C, *tables, bm, bI, bw)
    raised = []
    for _ in range(30):
        y = random_state(rng)
        # back foot heel up (pitch < 0) or flat, the ankle less than the 20 deg fade
        # plantarflexed, so the push-off acts
        y[3] = rng.uniform(-0.3, 0.0) if not bflat else 0.0
        y[2] = y[3] - rng.uniform(-0.25, 0.1)
        knee_acc = []
        for P in (off, on):
            qdd, lam, tq = np.zeros(d.NQ), np.zeros(3), np.zeros(6)
            assert d.accel(P, C, 0.0, y[:d.NQ], y[d.NQ:], *tables, bm, bI, bw, qdd, lam, tq, ws)
            knee_acc.append(qdd[1] - qdd[2])
        raised.append(knee_acc[1] - knee_acc[0])
    assert min(raised) > 0.0


def test_the_reported_joint_power_is_the_rate_of_change_of_the_mechanical_energy(pilot) -> None:
    """With the springs, the AFO, the knee stop and the Baumgarte terms off and only the push-off
    and its knee share acting, dE/dt = sum of the reported (tau, rate) products: the knee torque
    is in the work bookkeeping (leaving it out misses its power, which is not small here)."""
    params = replace(ZERO_LUMPED, r_132=1.5, r_232=1.5)
    P = parameter_vector(pilot, params, k_afo_nm_per_deg=0.0, afo_side="none",
                         options=replace(PASSIVE, gastrocnemius_knee_ratio=0.4))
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
    f = system.rhs(0.0, y)
    h = 1e-6
    dE_dt = (system.energy_j(y + h * f) - system.energy_j(y - h * f)) / (2 * h)
    Q, tq = np.zeros(d.NQ), np.zeros(6)
    d.gen_forces(P, C, 0.0, q0, qd0, Q, tq)
    power = tq[0] * tq[1] + tq[2] * tq[3] + tq[4] * tq[5]
    knee_power = tq[2] * tq[3]
    assert abs(knee_power) > 0.2 * abs(power)
    assert dE_dt == pytest.approx(power, rel=1e-5)


@pytest.mark.parametrize("name", sorted(CONDITIONS))
def test_on_the_back_knee_is_more_flexed_at_toe_off_from_the_same_state(pilot, name) -> None:
    """The first double stance (right foot in front) ends with the left toe-off; its knee is
    more flexed with the gastrocnemius' share than without, from the same initial state."""
    k, th, thd = CONDITIONS[name]
    init = coerce_initial_state(pilot, {"theta_deg": th, "thetadot_deg_s": thd}, "right")
    knee = {}
    for ratio in (0.0, 0.1):
        r = run_forward(pilot, DEFAULT_LUMPED_PARAMETERS, init, k_afo_nm_per_deg=k,
                        afo_side=afo_side(k), output_dt_s=0.001,
                        options=ModelOptions(gastrocnemius_knee_ratio=ratio))
        t2 = r.events_s[2]
        assert t2 is not None
        knee[ratio] = float(np.interp(t2, r.t_s, r.theta_deg[:, 1]))  # left knee, deg
    assert knee[0.1] > knee[0.0] + 2.0


@pytest.mark.parametrize("ratio", [0.0, 0.3])
def test_the_kernel_equals_dynamics_with_the_option(pilot, ratio) -> None:
    assert_kernel_forces_equal_dynamics(_P(pilot, ratio), np.random.default_rng(17))


@pytest.mark.parametrize(("value", "message"), [
    (1.5, "1.5 is outside [0, 1]"),
    (-0.1, "-0.1 must be a finite number >= 0"),
])
def test_a_ratio_outside_0_to_1_is_rejected(value, message) -> None:
    with pytest.raises(InputError) as err:
        ModelOptions.from_dict({"gastrocnemius_knee_ratio": value})
    assert err.value.problems[0].field == "gastrocnemius_knee_ratio"
    assert err.value.problems[0].message == message
    assert ModelOptions.from_dict({"gastrocnemius_knee_ratio": 1}).gastrocnemius_knee_ratio == 1.0
