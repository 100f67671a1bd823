"""The compiled equations of motion equal an independent symbolic Lagrangian derivation
(sympy: explicit sin/cos positions, T and V, Lagrange's equations) at random states."""

import numpy as np
import pytest
import sympy as sp

from app.model import dynamics as d
from app.model.phase import PhaseSystem
from tests.unit.model.conftest import phase_config


def _sympy_model(pilot, mode: int, thk: float, tha: float):
    q = sp.symbols("q0:4")
    qd = sp.symbols("qd0:4")
    a = pilot
    L1, L2, h, lt, lh = (a.upper_leg_m, a.lower_leg_m, a.ankle_height_m, a.toe_length_m,
                         a.heel_length_m)
    M1, M2, M3, M4, g = a.upper_leg_kg, a.lower_leg_kg, a.foot_kg, a.upper_body_kg, 9.81
    cx, cy = 0.5 * (lt - lh), -0.5 * h
    If = M3 * ((lt + lh) ** 2 + h**2) / 12

    def rot(psi, x, y):
        return sp.Matrix([x * sp.cos(psi) - y * sp.sin(psi), x * sp.sin(psi) + y * sp.cos(psi)])

    def down(phi):
        return sp.Matrix([sp.sin(phi), -sp.cos(phi)])

    bodies = []  # (position, mass, inertia, angular velocity)
    if mode == d.MODE_ANKLE:
        ankle = sp.Matrix([0, h])
    else:
        # the stance foot rocks about its heel (ankle lh forward, h up of it in the foot's
        # frame) or its toe (ankle lt back, h up), pitched at q0 + tha (ankle locked)
        psi_s = q[0] + tha
        pivot_to_ankle = (lh, h) if mode == d.MODE_HEEL else (-lt, h)
        ankle = sp.Matrix([0, 0]) + rot(psi_s, *pivot_to_ankle)
        bodies.append((ankle + rot(psi_s, cx, cy), M3, If, qd[0]))
    knee = ankle - L2 * down(q[0])
    hip = knee - L1 * down(q[0] + thk)
    bodies.append((ankle - L2 / 2 * down(q[0]), M2, M2 * L2**2 / 12, qd[0]))
    bodies.append((knee - L1 / 2 * down(q[0] + thk), M1, M1 * L1**2 / 12, qd[0]))
    bodies.append((hip, M4, 0, 0))
    bodies.append((hip + L1 / 2 * down(q[1]), M1, M1 * L1**2 / 12, qd[1]))
    knee_o = hip + L1 * down(q[1])
    bodies.append((knee_o + L2 / 2 * down(q[2]), M2, M2 * L2**2 / 12, qd[2]))
    ankle_o = knee_o + L2 * down(q[2])
    bodies.append((ankle_o + rot(q[3], cx, cy), M3, If, qd[3]))
    toe_o = ankle_o + rot(q[3], lt, -h)

    def dt(expr):
        return sum(sp.diff(expr, q[i]) * qd[i] for i in range(4))

    T = 0
    V = 0
    for p, m, inertia, w in bodies:
        v = p.applyfunc(dt)
        T += sp.Rational(1, 2) * m * (v[0] ** 2 + v[1] ** 2) + sp.Rational(1, 2) * inertia * w**2
        V += m * g * p[1]
    Mm = sp.Matrix(4, 4, lambda i, j: sp.diff(T, qd[i], qd[j]))
    dTdqd = [sp.diff(T, qd[i]) for i in range(4)]
    hvec = sp.Matrix([dt(dTdqd[i]) - sp.diff(T, q[i]) + sp.diff(V, q[i]) for i in range(4)])
    Jt = toe_o.jacobian(sp.Matrix(q))
    jdot = (Jt * sp.Matrix(qd)).applyfunc(dt)
    args = (*q, *qd)
    return (sp.lambdify(args, Mm, "numpy"), sp.lambdify(args, hvec, "numpy"),
            sp.lambdify(args, Jt, "numpy"), sp.lambdify(args, jdot, "numpy"))


@pytest.mark.parametrize("mode", [d.MODE_ANKLE, d.MODE_HEEL, d.MODE_TOE])
def test_mass_matrix_and_bias_equal_the_symbolic_lagrangian(pilot, passive_P, mode) -> None:
    thk, tha = 0.05, -0.1
    Mf, hf, _, _ = _sympy_model(pilot, mode, thk, tha)
    system = PhaseSystem(passive_P, phase_config(pilot, kind=d.TYPE_A, mode=mode, thk=thk,
                                                 tha=tha))
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = rng.uniform(-0.8, 0.8, 4)
        qd = rng.uniform(-4, 4, 4)
        M, h = system.mass_matrix_and_bias(q, qd)
        assert np.allclose(M, np.array(Mf(*q, *qd), float), rtol=1e-10, atol=1e-12)
        assert np.allclose(h, np.array(hf(*q, *qd), float).ravel(), rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize(("mode", "back_flat"), [
    (d.MODE_ANKLE, False), (d.MODE_ANKLE, True), (d.MODE_HEEL, False), (d.MODE_HEEL, True),
    (d.MODE_TOE, False), (d.MODE_TOE, True)])
def test_double_stance_accelerations_equal_the_symbolic_constrained_system(
        pilot, passive_P, mode, back_flat) -> None:
    """Double stance, the front foot flat (ankle) or rocking on its heel or toe, the back toe
    pinned; with the back foot flat (heel down) its pitch q3 = 0 is a third constraint. The
    compiled accelerations and multipliers equal the solution of the symbolic constrained
    Lagrangian system M qdd + h = J^T lambda, J qdd = -Jdot qd."""
    thk, tha = (0.0, 0.0) if mode == d.MODE_ANKLE else (0.05, -0.1)
    Mf, hf, Jf, jdf = _sympy_model(pilot, mode, thk, tha)
    rng = np.random.default_rng(2 + 10 * mode + back_flat)
    for _ in range(5):
        q = np.array([0.3, -0.3, -0.7, -0.4]) + rng.uniform(-0.1, 0.1, 4)
        if back_flat:
            q[3] = 0.0
        C = phase_config(pilot, kind=d.TYPE_B, mode=mode, bflat=float(back_flat), thk=thk,
                         tha=tha)
        system = PhaseSystem(passive_P, C)
        toe = system.point_m(d.PT_O_TOE, q)
        C[d.C_TX], C[d.C_TY] = toe
        system = PhaseSystem(passive_P, C)
        Jt = np.array(Jf(*q, *np.zeros(4)), float)
        qd = np.zeros(4)
        if back_flat:  # consistent with the pin and the flat back foot (qd3 = 0)
            qd[0] = rng.uniform(-2, 2)
            qd[1:3] = np.linalg.solve(Jt[:, 1:3], -Jt[:, 0] * qd[0])
        else:  # consistent with the pin
            qd[:2] = rng.uniform(-2, 2, 2)
            qd[2:] = np.linalg.solve(Jt[:, 2:], -Jt[:, :2] @ qd[:2])
        M = np.array(Mf(*q, *qd), float)
        h = np.array(hf(*q, *qd), float).ravel()
        jd = np.array(jdf(*q, *qd), float).ravel()
        J, rhs = Jt, -jd
        if back_flat:
            J = np.vstack([Jt, [0.0, 0.0, 0.0, 1.0]])
            rhs = np.concatenate([-jd, [0.0]])
        nc = len(J)
        kkt = np.block([[M, -J.T], [J, np.zeros((nc, nc))]])
        sol = np.linalg.solve(kkt, np.concatenate([-h, rhs]))
        y = np.concatenate([q, qd])
        qdd = system.rhs(0.0, y)[4:]
        assert np.allclose(qdd, sol[:4], rtol=1e-8, atol=1e-8)
        assert np.allclose(system.lam[:nc], sol[4:], rtol=1e-8, atol=1e-6)
        if not back_flat:
            assert system.lam[2] == 0.0
