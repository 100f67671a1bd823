"""One phase of the model as an ODE, for the accurate (adaptive) path and the physics tests.

``PhaseSystem`` wraps the compiled equations of motion of one phase configuration (see
:mod:`app.model.dynamics`) as ``f(t, y)`` for :func:`scipy.integrate.solve_ivp`, plus its
mechanical energy and contact-point positions.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from app.model import dynamics as d
from app.numba_cache import use_versioned_numba_cache

use_versioned_numba_cache()  # before the first @njit: one cache per version of the sources


@njit(cache=True)
def _rhs(P, C, t, y, tidx, ta, tcb, tsb, tn, base, bm, bI, bw, out, lam):
    ws = d.make_ws_jit()
    qdd = np.empty(d.NQ)
    tq = np.empty(6)
    ok = d.accel(P, C, t, y[: d.NQ], y[d.NQ :], tidx, ta, tcb, tsb, tn, base, bm, bI, bw, qdd,
                 lam, tq, ws)
    for i in range(d.NQ):
        out[i] = y[d.NQ + i]
        out[d.NQ + i] = qdd[i]
    return ok


@njit(cache=True)
def _energy(P, y, tidx, ta, tcb, tsb, tn, base, bm, bI, bw):
    M = np.empty((d.NQ, d.NQ))
    h = np.empty(d.NQ)
    q = y[: d.NQ].copy()
    qd = y[d.NQ :].copy()
    V = d.mass_bias(q, qd, P[d.P_G], tidx, ta, tcb, tsb, tn, base, bm, bI, bw, d.NB, False, M,
                    h, np.empty(d.NQ), np.empty(d.NQ), np.empty((2, d.NQ)), np.empty(2),
                    np.empty(2))
    T = 0.0
    for i in range(d.NQ):
        for j in range(d.NQ):
            T += 0.5 * qd[i] * M[i, j] * qd[j]
    return T + V


@njit(cache=True)
def _mass_bias(P, q, qd, tidx, ta, tcb, tsb, tn, base, bm, bI, bw, M, h):
    return d.mass_bias(q, qd, P[d.P_G], tidx, ta, tcb, tsb, tn, base, bm, bI, bw, d.NB, False,
                       M, h, np.empty(d.NQ), np.empty(d.NQ), np.empty((2, d.NQ)), np.empty(2),
                       np.empty(2))


@njit(cache=True)
def _point(r, q, tidx, ta, tcb, tsb, tn, base, out):
    J = np.empty((2, d.NQ))
    bias = np.empty(2)
    d.point_eval(r, q, np.zeros(d.NQ), np.sin(q), np.cos(q), tidx, ta, tcb, tsb, tn, base,
                 False, out, J, bias)


class PhaseSystem:
    """The reduced 4-coordinate system of one phase configuration C (see dynamics.py)."""

    def __init__(self, P: np.ndarray, C: np.ndarray) -> None:
        self.P = np.asarray(P, float).copy()
        self.C = np.asarray(C, float).copy()
        self.tables = d.new_tables()
        self.bm = np.zeros(d.NB)
        self.bI = np.zeros(d.NB)
        self.bw = np.zeros(d.NB, np.int64)
        d.build_reduced(self.P, self.C, *self.tables, self.bm, self.bI, self.bw)
        self.lam = np.zeros(3)

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        """dy/dt of y = [q (4), qd (4)] (rad, rad/s)."""
        out = np.empty(2 * d.NQ)
        _rhs(self.P, self.C, float(t), np.asarray(y, float), *self.tables, self.bm, self.bI,
             self.bw, out, self.lam)
        return out

    def energy_j(self, y: np.ndarray) -> float:
        """Kinetic + gravitational potential energy (ground datum y = 0), J."""
        return float(_energy(self.P, np.asarray(y, float), *self.tables, self.bm, self.bI,
                             self.bw))

    def mass_matrix_and_bias(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray,
                                                                          np.ndarray]:
        """M(q) and h(q, qd) (velocity products + gravity) of M qdd + h = Q."""
        M = np.empty((d.NQ, d.NQ))
        h = np.empty(d.NQ)
        _mass_bias(self.P, np.asarray(q, float), np.asarray(qd, float), *self.tables, self.bm,
                   self.bI, self.bw, M, h)
        return M, h

    def point_m(self, row: int, q: np.ndarray) -> np.ndarray:
        """Position (x, y) of table row ``row`` (dynamics.PT_* or B_*), m."""
        out = np.empty(2)
        _point(row, np.asarray(q, float), *self.tables, out)
        return out
