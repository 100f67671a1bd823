"""The kernel's scalar hot path equals the reference implementation in app.model.dynamics
bit for bit (point_eval, accel, gen_forces, solve_linear), in every phase configuration."""

import itertools
from collections.abc import Callable

import numpy as np
import pytest

from app.model import dynamics as d
from app.model import kernel as K  # noqa: N812
from app.model.parameters import DEFAULT_LUMPED_PARAMETERS, ModelOptions
from app.model.params_vector import parameter_vector

OPTIONS = {
    "default": ModelOptions(),
    "heel_rocker_between": ModelOptions(heel_strike="heel_rocker", hip_torque="between_legs"),
    "seed": ModelOptions.seed_structure(),
    "knee_stop_ramp": ModelOptions(knee_stop_ramp_deg=3.0),
}
CONFIGS = list(itertools.product(
    (d.TYPE_A, d.TYPE_B), (0, 1), (d.MODE_ANKLE, d.MODE_HEEL, d.MODE_TOE), (0.0, 1.0)))


def _phase(rng, kind, st, mode, bflat) -> np.ndarray:
    C = np.zeros(d.NC)
    C[d.C_TYPE] = kind
    C[d.C_ST] = st
    C[d.C_MODE] = mode
    C[d.C_PX] = rng.uniform(-0.5, 0.5)
    C[d.C_PY] = rng.uniform(0.0, 0.1)
    C[d.C_THK] = rng.uniform(-0.1, 0.2)
    C[d.C_THA] = rng.uniform(-0.3, 0.3)
    C[d.C_TX] = rng.uniform(-0.8, 0.0)
    C[d.C_TY] = rng.uniform(-0.01, 0.01)
    C[d.C_BFLAT] = bflat
    C[d.C_A0] = rng.uniform(-0.3, 0.3)
    C[d.C_AD0] = rng.uniform(-3, 3)
    C[d.C_T0] = rng.uniform(0.0, 0.5)
    return C


def random_state(rng) -> np.ndarray:
    """Four coordinates (rad) and their rates (rad/s) for the kernel-against-dynamics checks."""
    return np.concatenate([rng.uniform(-0.9, 0.9, d.NQ), rng.uniform(-5, 5, d.NQ)])


class KernelAndReference:
    """The kernel's tables and app.model.dynamics' tables and work arrays, for checks of the
    one against the other in one phase configuration at a time (:meth:`build`)."""

    def __init__(self) -> None:
        self.T = K.make_tables()
        self.KS = np.zeros(K.NKS)
        self.tables = d.new_tables()
        self.bm, self.bI, self.bw = np.zeros(d.NB), np.zeros(d.NB), np.zeros(d.NB, np.int64)
        self.ws = d.make_ws()
        self.qdd, self.lam, self.tq = np.zeros(d.NQ), np.zeros(3), np.zeros(6)

    def build(self, P: np.ndarray, C: np.ndarray) -> None:
        K._build(P, C, self.T, self.KS)
        d.build_reduced(P, C, *self.tables, self.bm, self.bI, self.bw)

    def assert_accel_equal(self, P: np.ndarray, C: np.ndarray, t: float, y: np.ndarray,
                           label: object = None) -> bool:
        """The kernel's accelerations, multipliers and joint torques at (t, y) equal
        dynamics.accel's bit for bit (left in ``qdd``, ``lam``, ``tq``); whether it solved."""
        ok = d.accel(P, C, t, y[:d.NQ], y[d.NQ:], *self.tables, self.bm, self.bI, self.bw,
                     self.qdd, self.lam, self.tq, self.ws)
        r = K._accel(self.KS, t, tuple(float(v) for v in y))
        assert (r[0] == 0.0) == ok
        assert np.array_equal(r[1:5], self.qdd), label
        assert np.array_equal(r[5:8], self.lam)
        assert np.array_equal(r[8:14], self.tq)
        return ok

    def assert_gen_forces_equal(self, P: np.ndarray, C: np.ndarray, t: float,
                                y: np.ndarray) -> None:
        """The kernel's generalised forces and joint torques equal dynamics.gen_forces'."""
        Q = np.zeros(d.NQ)
        d.gen_forces(P, C, t, y[:d.NQ], y[d.NQ:], Q, self.tq)
        got = K._gen_forces(self.KS, t, tuple(float(v) for v in y))
        assert np.array_equal(got, np.concatenate([Q, self.tq]))


def assert_kernel_forces_equal_dynamics(
    P: np.ndarray, rng: np.random.Generator, *, states_per_phase: int = 4,
    prepare: Callable[[np.random.Generator, np.ndarray], None] | None = None,
    time_of: Callable[[np.random.Generator, np.ndarray], float] | None = None,
) -> None:
    """In every phase configuration of :data:`CONFIGS` at ``states_per_phase`` random states,
    the hot path's accelerations, multipliers, joint torques and generalised forces equal
    app.model.dynamics' bit for bit. ``prepare(rng, C)`` may set entries of the phase
    configuration after it is drawn; ``time_of(rng, C)`` draws each state's time (default
    uniform in [0, 0.8] s)."""
    work = KernelAndReference()
    for kind, st, mode, bflat in CONFIGS:
        C = _phase(rng, kind, st, mode, bflat)
        if prepare is not None:
            prepare(rng, C)
        work.build(P, C)
        for _ in range(states_per_phase):
            y = random_state(rng)
            t = float(rng.uniform(0.0, 0.8)) if time_of is None else time_of(rng, C)
            work.assert_accel_equal(P, C, t, y, (kind, st, mode, bflat))
            work.assert_gen_forces_equal(P, C, t, y)


def _params(pilot, name: str) -> np.ndarray:
    return parameter_vector(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=3.4,
                            afo_side="left" if name != "seed" else "right",
                            options=OPTIONS[name])


@pytest.mark.parametrize("name", sorted(OPTIONS))
def test_kinematics_and_accel_equal_dynamics_bit_for_bit(pilot, name) -> None:
    P = _params(pilot, name)
    rng = np.random.default_rng(7)
    work = KernelAndReference()
    J, pos, bias = np.zeros((2, d.NQ)), np.zeros(2), np.zeros(2)
    for kind, st, mode, bflat in CONFIGS:
        C = _phase(rng, kind, st, mode, bflat)
        work.build(P, C)
        for _ in range(4):
            y = random_state(rng)
            t = float(rng.uniform(0.0, 0.8))
            K._kin(work.KS, tuple(float(v) for v in y))
            sq, cq = np.sin(y[:d.NQ]), np.cos(y[:d.NQ])
            for r in range(d.NROW):
                d.point_eval(r, y[:d.NQ], y[d.NQ:], sq, cq, *work.tables, False, pos, J, bias)
                o = K.O_KV + K.KW * r
                got = work.KS[o:o + K.KW]
                want = np.concatenate([pos, bias, J[0], J[1]])
                assert np.array_equal(got, want), (kind, st, mode, bflat, r)
                px, py, vx, vy = K._ppv(work.KS, r, y)
                assert (px, py) == (pos[0], pos[1])
                vel = [0.0, 0.0]
                for i in range(d.NQ):  # _point_pos_vel's sums
                    vel[0] += J[0, i] * y[d.NQ + i]
                    vel[1] += J[1, i] * y[d.NQ + i]
                assert [vx, vy] == vel
            work.assert_accel_equal(P, C, t, y, (kind, st, mode, bflat))
            work.assert_gen_forces_equal(P, C, t, y)


def test_unrolled_solves_equal_solve_linear_including_pivoting_and_failures() -> None:
    rng = np.random.default_rng(3)
    cases = []
    for n in (2, 3):
        for _ in range(300):
            A = rng.normal(size=(n, n)) * rng.choice([1e-16, 1e-3, 1.0, 1e3], size=(n, n))
            if rng.random() < 0.2:
                A[rng.integers(n)] = 0.0  # singular
            if rng.random() < 0.2:
                A[:, 0] = 0.0
            cases.append((A, rng.normal(size=n)))
    for A, b in cases:
        n = len(b)
        A_, b_ = A.copy(), b.copy()
        ok = d.solve_linear(A_, b_, n)
        got = K._solve2(*A.ravel(), *b) if n == 2 else K._solve3(*A.ravel(), *b)
        assert got[0] == ok
        assert np.array_equal(np.array(got[1:]), b_)


@pytest.mark.parametrize("ramp_deg", [0.0, 3.0])
def test_gen_forces_equals_dynamics_across_the_knee_stop(pilot, ramp_deg) -> None:
    P = parameter_vector(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=3.4,
                         afo_side="left", options=ModelOptions(knee_stop_ramp_deg=ramp_deg))
    rng = np.random.default_rng(5)
    T = K.make_tables()
    KS = np.zeros(K.NKS)
    Q, tq = np.zeros(d.NQ), np.zeros(6)
    for kind, st, mode, bflat in CONFIGS:
        C = _phase(rng, kind, st, mode, bflat)
        K._build(P, C, T, KS)
        for th2 in np.linspace(-0.1, 0.02, 25):  # through the ramp band (3 deg = 0.052 rad)
            y = np.concatenate([rng.uniform(-0.9, 0.9, d.NQ), rng.uniform(-5, 5, d.NQ)])
            y[2] = y[1] - th2
            d.gen_forces(P, C, 0.0, y[:d.NQ], y[d.NQ:], Q, tq)
            got = K._gen_forces(KS, 0.0, tuple(float(v) for v in y))
            assert np.array_equal(got, np.concatenate([Q, tq]))
