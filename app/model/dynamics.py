"""Equations of motion of the planar link system, compiled with numba.

Derivation (docs/model.md, "Equations of motion"). Every point of the body is written as

    p = base + sum_k a_k * e(q_{i_k} + beta_k),      e(phi) = (sin phi, -cos phi)

(x forward, y up, angles from the downward vertical, counter-clockwise positive), so its
Jacobian column i_k is a_k (cos, sin)(q + beta) and its velocity-product acceleration is
a_k qd^2 (-sin, cos)(q + beta). For uniform rods (centroid at mid-length, inertia m L^2/12),
rigid feet and a point-mass upper body at the hip, Lagrange's equations are

    M(q) qdd + h(q, qd) = Q(q, qd) + J_c^T lambda,      J_c qdd = -Jdot_c qd  (contacts)

with M = sum m J^T J + I w w^T and h = sum m J^T (Jdot qd) + m g J_y^T. One 4-coordinate
system covers every phase (``q = [phi_S of the stance/front leg, phi_T, phi_S, psi of the
other leg]``): the stance/front leg is a rigid (knee-locked) leg pivoting about its ankle (foot
flat) or its heel (heel rocker, ankle locked); the other leg hangs from the hip. Phase A (single
stance + swing, seed Eq. 2-3 + 2-5/2-6 coupled) constrains the swing ankle angle; phase B
(double stance, seed Appendix A) pins the back toe (and, while the back heel is down, the back
foot pitch). The multipliers are the contact forces; toe-off is where the back toe's vertical
force reaches zero.

Impacts use the full floating chain ``q8 = [x_hip, y_hip, phi_T1, phi_S1, psi_1, phi_T2,
phi_S2, psi_2]`` (same point machinery with the hip translation as coordinates).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from app.numba_cache import use_versioned_numba_cache

# ---- parameter vector P ----------------------------------------------------------------
P_L1, P_L2, P_M1, P_M2, P_M3, P_M4, P_H, P_LHEEL, P_LTOE, P_G, P_M0 = range(11)
P_AC, P_BC, P_IF = 11, 12, 13  # ankle->foot centroid (e-form), foot inertia about centroid
P_AT, P_BT = 14, 15  # ankle->toe
P_AHL, P_BHL = 16, 17  # ankle->heel
P_AHA, P_BHA = 18, 19  # heel->ankle
P_ATA, P_BTA = 44, 45  # toe->ankle
P_STOPRAMP = 46  # knee-stop smoothing angle (rad); 0 = hard switch
P_ANKLETARGET = 47  # swing-ankle target angle (rad, dorsiflexion positive)
P_AFOLANDING = 48  # 1: the AFO spring energy of the flat-foot landing comes from kinetic energy
P_STOPPUSHONLY = 49  # 1: the knee stop's torque is clamped at zero (it pushes, never pulls)
P_HSGUARDHIP = 50  # 1: heel strike only once the swing ankle is ahead of the hip
P_K = 20  # side s (0 left, 1 right): P_K + 5*s + (0 k_s12, 1 k_s22, 2 r_s32, 3 k_s13, 4 k_s23)
P_KAFO = 30  # + side, N m/rad
P_STOPK, P_STOPC, P_KNEEREST, P_FADE, P_TAU = 32, 33, 34, 35, 36
P_HEELROCKER, P_PLASTIC, P_HIPBETWEEN, P_MAXLEG, P_MAXT, P_DT, P_BAUM = 37, 38, 39, 40, 41, 42, 43
P_CONTHIPW = 51  # continuity map: weight (1/m^2) of the hip's velocity; 1/leg^2 = leg lengths/s
P_GASTRO = 52  # double stance: back-knee flexing torque / active push-off torque (0 = none)
P_HEELOFF = 53  # 1: the flat single-stance foot rolls onto its toe when its heel unloads
P_PUSHRISE = 54  # double stance: the active push-off rises linearly over this time (s); 0 = none
NP = 55

# ---- phase configuration C --------------------------------------------------------------
C_TYPE, C_ST, C_MODE, C_PX, C_PY, C_THK, C_THA, C_TX, C_TY, C_BFLAT, C_A0, C_AD0, C_T0 = range(13)
NC = 13
TYPE_A, TYPE_B = 0, 1  # A: single stance + swing; B: double stance
MODE_ANKLE, MODE_HEEL, MODE_TOE = 0, 1, 2

# ---- reduced term tables: 7 bodies then 9 points ----------------------------------------
NB = 7
B_ST_SHANK, B_ST_THIGH, B_ST_FOOT, B_UPPER, B_O_THIGH, B_O_SHANK, B_O_FOOT = range(7)
(PT_HIP, PT_ST_KNEE, PT_ST_ANKLE, PT_ST_HEEL, PT_ST_TOE,
 PT_O_KNEE, PT_O_ANKLE, PT_O_HEEL, PT_O_TOE) = range(7, 16)
NROW = 16
NT = 6  # max terms per row
NQ = 4


def eform(cx: float, cy: float) -> tuple[float, float]:
    """(a, beta) with a*e(psi + beta) = R(psi) (cx, cy): a body-frame offset (forward, up)."""
    return math.hypot(cx, cy), math.atan2(cx, -cy)


use_versioned_numba_cache()  # before the first @njit: one cache per version of the sources


@njit(cache=True)
def _clear_row(r, tn, base):
    tn[r] = 0
    base[r, 0] = 0.0
    base[r, 1] = 0.0


@njit(cache=True)
def _add(r, i, a, b, tidx, ta, tcb, tsb, tn):
    k = tn[r]
    tidx[r, k] = i
    ta[r, k] = a
    tcb[r, k] = math.cos(b)
    tsb[r, k] = math.sin(b)
    tn[r] = k + 1


@njit(cache=True)
def _copy_row(dst, src, tidx, ta, tcb, tsb, tn, base):
    tn[dst] = tn[src]
    base[dst, 0] = base[src, 0]
    base[dst, 1] = base[src, 1]
    for k in range(tn[src]):
        tidx[dst, k] = tidx[src, k]
        ta[dst, k] = ta[src, k]
        tcb[dst, k] = tcb[src, k]
        tsb[dst, k] = tsb[src, k]


Tables = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""The term tables of :func:`new_tables` (index, amplitude, cos beta, sin beta, count, base)."""


def new_tables(nrow: int = NROW) -> Tables:
    """Allocate term tables (index, amplitude, cos beta, sin beta, count, base)."""
    return (
        np.zeros((nrow, NT), np.int64),
        np.zeros((nrow, NT)),
        np.zeros((nrow, NT)),
        np.zeros((nrow, NT)),
        np.zeros(nrow, np.int64),
        np.zeros((nrow, 2)),
    )


@njit(cache=True)
def build_reduced(P, C, tidx, ta, tcb, tsb, tn, base, bm, bI, bw):
    """Fill the term tables of the 4-coordinate phase system described by C."""
    L1 = P[P_L1]
    L2 = P[P_L2]
    thk = C[C_THK]
    tha = C[C_THA]
    heel = C[C_MODE] == MODE_HEEL
    toe = C[C_MODE] == MODE_TOE
    pivot = heel or toe
    for r in range(NROW):
        _clear_row(r, tn, base)
    px = C[C_PX]
    py = C[C_PY]
    # stance ankle
    r = PT_ST_ANKLE
    base[r, 0] = px
    base[r, 1] = py
    if heel:
        _add(r, 0, P[P_AHA], P[P_BHA] + tha, tidx, ta, tcb, tsb, tn)
    elif toe:
        _add(r, 0, P[P_ATA], P[P_BTA] + tha, tidx, ta, tcb, tsb, tn)
    _copy_row(PT_ST_KNEE, PT_ST_ANKLE, tidx, ta, tcb, tsb, tn, base)
    _add(PT_ST_KNEE, 0, -L2, 0.0, tidx, ta, tcb, tsb, tn)
    _copy_row(PT_HIP, PT_ST_KNEE, tidx, ta, tcb, tsb, tn, base)
    _add(PT_HIP, 0, -L1, thk, tidx, ta, tcb, tsb, tn)
    # stance heel and toe
    if heel:
        base[PT_ST_HEEL, 0] = px
        base[PT_ST_HEEL, 1] = py
        _copy_row(PT_ST_TOE, PT_ST_ANKLE, tidx, ta, tcb, tsb, tn, base)
        _add(PT_ST_TOE, 0, P[P_AT], P[P_BT] + tha, tidx, ta, tcb, tsb, tn)
    elif toe:
        base[PT_ST_TOE, 0] = px
        base[PT_ST_TOE, 1] = py
        _copy_row(PT_ST_HEEL, PT_ST_ANKLE, tidx, ta, tcb, tsb, tn, base)
        _add(PT_ST_HEEL, 0, P[P_AHL], P[P_BHL] + tha, tidx, ta, tcb, tsb, tn)
    else:
        base[PT_ST_HEEL, 0] = px - P[P_LHEEL]
        base[PT_ST_HEEL, 1] = py - P[P_H]
        base[PT_ST_TOE, 0] = px + P[P_LTOE]
        base[PT_ST_TOE, 1] = py - P[P_H]
    # bodies of the stance leg
    _copy_row(B_ST_SHANK, PT_ST_ANKLE, tidx, ta, tcb, tsb, tn, base)
    _add(B_ST_SHANK, 0, -0.5 * L2, 0.0, tidx, ta, tcb, tsb, tn)
    bm[B_ST_SHANK] = P[P_M2]
    bI[B_ST_SHANK] = P[P_M2] * L2 * L2 / 12.0
    bw[B_ST_SHANK] = 0
    _copy_row(B_ST_THIGH, PT_ST_KNEE, tidx, ta, tcb, tsb, tn, base)
    _add(B_ST_THIGH, 0, -0.5 * L1, thk, tidx, ta, tcb, tsb, tn)
    bm[B_ST_THIGH] = P[P_M1]
    bI[B_ST_THIGH] = P[P_M1] * L1 * L1 / 12.0
    bw[B_ST_THIGH] = 0
    _copy_row(B_ST_FOOT, PT_ST_ANKLE, tidx, ta, tcb, tsb, tn, base)
    if pivot:
        _add(B_ST_FOOT, 0, P[P_AC], P[P_BC] + tha, tidx, ta, tcb, tsb, tn)
        bm[B_ST_FOOT] = P[P_M3]
        bI[B_ST_FOOT] = P[P_IF]
        bw[B_ST_FOOT] = 0
    else:  # the flat stance foot is fixed: no kinetic energy, constant potential
        bm[B_ST_FOOT] = 0.0
        bI[B_ST_FOOT] = 0.0
        bw[B_ST_FOOT] = -1
    _copy_row(B_UPPER, PT_HIP, tidx, ta, tcb, tsb, tn, base)
    bm[B_UPPER] = P[P_M4]
    bI[B_UPPER] = 0.0
    bw[B_UPPER] = -1
    # other leg from the hip
    _copy_row(B_O_THIGH, PT_HIP, tidx, ta, tcb, tsb, tn, base)
    _add(B_O_THIGH, 1, 0.5 * L1, 0.0, tidx, ta, tcb, tsb, tn)
    bm[B_O_THIGH] = P[P_M1]
    bI[B_O_THIGH] = P[P_M1] * L1 * L1 / 12.0
    bw[B_O_THIGH] = 1
    _copy_row(PT_O_KNEE, PT_HIP, tidx, ta, tcb, tsb, tn, base)
    _add(PT_O_KNEE, 1, L1, 0.0, tidx, ta, tcb, tsb, tn)
    _copy_row(B_O_SHANK, PT_O_KNEE, tidx, ta, tcb, tsb, tn, base)
    _add(B_O_SHANK, 2, 0.5 * L2, 0.0, tidx, ta, tcb, tsb, tn)
    bm[B_O_SHANK] = P[P_M2]
    bI[B_O_SHANK] = P[P_M2] * L2 * L2 / 12.0
    bw[B_O_SHANK] = 2
    _copy_row(PT_O_ANKLE, PT_O_KNEE, tidx, ta, tcb, tsb, tn, base)
    _add(PT_O_ANKLE, 2, L2, 0.0, tidx, ta, tcb, tsb, tn)
    _copy_row(B_O_FOOT, PT_O_ANKLE, tidx, ta, tcb, tsb, tn, base)
    _add(B_O_FOOT, 3, P[P_AC], P[P_BC], tidx, ta, tcb, tsb, tn)
    bm[B_O_FOOT] = P[P_M3]
    bI[B_O_FOOT] = P[P_IF]
    bw[B_O_FOOT] = 3
    _copy_row(PT_O_HEEL, PT_O_ANKLE, tidx, ta, tcb, tsb, tn, base)
    _add(PT_O_HEEL, 3, P[P_AHL], P[P_BHL], tidx, ta, tcb, tsb, tn)
    _copy_row(PT_O_TOE, PT_O_ANKLE, tidx, ta, tcb, tsb, tn, base)
    _add(PT_O_TOE, 3, P[P_AT], P[P_BT], tidx, ta, tcb, tsb, tn)


@njit(cache=True)
def point_eval(r, q, qd, sq, cq, tidx, ta, tcb, tsb, tn, base, trans, pos, J, bias):
    """Position, Jacobian (2 x n, overwritten) and velocity-product acceleration of row r."""
    n = J.shape[1]
    for i in range(n):
        J[0, i] = 0.0
        J[1, i] = 0.0
    x = base[r, 0]
    y = base[r, 1]
    bx = 0.0
    by = 0.0
    if trans:
        x += q[0]
        y += q[1]
        J[0, 0] = 1.0
        J[1, 1] = 1.0
    for k in range(tn[r]):
        i = tidx[r, k]
        a = ta[r, k]
        s = sq[i] * tcb[r, k] + cq[i] * tsb[r, k]
        c = cq[i] * tcb[r, k] - sq[i] * tsb[r, k]
        x += a * s
        y -= a * c
        J[0, i] += a * c
        J[1, i] += a * s
        w2 = qd[i] * qd[i]
        bx -= a * w2 * s
        by += a * w2 * c
    pos[0] = x
    pos[1] = y
    bias[0] = bx
    bias[1] = by


@njit(cache=True)
def mass_bias(q, qd, g, tidx, ta, tcb, tsb, tn, base, bm, bI, bw, nbody, trans, M, h, sq, cq,
              J, pos, bias):
    """M(q) and h(q, qd) (velocity products + gravity) of the bodies 0..nbody-1.

    Returns the potential energy of gravity."""
    n = M.shape[0]
    for i in range(n):
        sq[i] = math.sin(q[i])
        cq[i] = math.cos(q[i])
    for i in range(n):
        h[i] = 0.0
        for j in range(n):
            M[i, j] = 0.0
    V = 0.0
    for b in range(nbody):
        m = bm[b]
        if m == 0.0 and bI[b] == 0.0:
            continue
        point_eval(b, q, qd, sq, cq, tidx, ta, tcb, tsb, tn, base, trans, pos, J, bias)
        V += m * g * pos[1]
        for i in range(n):
            ji0 = J[0, i]
            ji1 = J[1, i]
            h[i] += m * (ji0 * bias[0] + ji1 * bias[1] + g * ji1)
            for j in range(n):
                M[i, j] += m * (ji0 * J[0, j] + ji1 * J[1, j])
        w = bw[b]
        if w >= 0:
            M[w, w] += bI[b]
    return V


@njit(cache=True)
def solve_linear(A, b, n):
    """Gaussian elimination with partial pivoting on the leading n x n block (A, b
    overwritten); x in b[:n]. False if singular."""
    for k in range(n):
        p = k
        amax = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > amax:
                amax = abs(A[i, k])
                p = i
        if amax < 1e-14:
            return False
        if p != k:
            for j in range(n):
                tmp = A[k, j]
                A[k, j] = A[p, j]
                A[p, j] = tmp
            tmp = b[k]
            b[k] = b[p]
            b[p] = tmp
        for i in range(k + 1, n):
            f = A[i, k] / A[k, k]
            if f != 0.0:
                for j in range(k, n):
                    A[i, j] -= f * A[k, j]
                b[i] -= f * b[k]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= A[i, j] * b[j]
        b[i] = s / A[i, i]
    return True


@njit(cache=True)
def ankle_reference(C, t, tau, target=0.0):
    """Swing-ankle angle, rate and acceleration: critically damped return from the toe-off
    angle and rate to ``target`` (neutral by default)."""
    th0 = C[C_A0] - target
    thd0 = C[C_AD0]
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    s = t - C[C_T0]
    if s < 0.0:
        s = 0.0
    lam = 1.0 / tau
    ex = math.exp(-lam * s)
    b = thd0 + lam * th0
    th = target + (th0 + b * s) * ex
    thd = (b - lam * (th0 + b * s)) * ex
    thdd = (-2.0 * lam * b + lam * lam * (th0 + b * s)) * ex
    return th, thd, thdd


@njit(cache=True)
def gen_forces(P, C, t, q, qd, Q, torques):
    """Generalized joint torques Q (4) of the phase at time ``t``; ``torques`` gets (tau, rate)
    of the muscle torques [hip, knee, ankle push-off] of the other leg for the work/energy
    bookkeeping.

    In double stance the back knee's muscle torque is the k_i22 spring plus, with
    ``P_GASTRO`` > 0, a biarticular (gastrocnemius) flexing torque ``P_GASTRO`` x the active
    push-off (``ModelOptions.gastrocnemius_knee_ratio``); the knee's reported torque is their
    sum. With ``P_PUSHRISE`` > 0 the active push-off r_i32 M0 fade is scaled by
    min(1, (t - C_T0) / P_PUSHRISE), C_T0 the double stance's start (its heel strike):
    ``ModelOptions.push_off_rise_s``. The AFO spring and the knee stop are passive and not
    reported."""
    for i in range(NQ):
        Q[i] = 0.0
    for i in range(6):
        torques[i] = 0.0
    s = int(C[C_ST])
    o = 1 - s
    # AFO on the flat stance/front foot (theta_3 = -phi_S)
    kafo_s = P[P_KAFO + s]
    if C[C_MODE] == MODE_ANKLE and kafo_s != 0.0:
        Q[0] += -kafo_s * q[0]
    ko = P_K + 5 * o
    th2 = q[1] - q[2]
    th2d = qd[1] - qd[2]
    stop = 0.0
    if th2 < 0.0:
        # one-sided knee extension stop (spring-damper while hyperextended); with a ramp
        # angle eps > 0 it engages smoothly (C1 spring, damping ramped in over eps), so the
        # torque has no jump for the fixed-step integrator to straddle
        eps = P[P_STOPRAMP]
        if eps > 0.0 and th2 > -eps:
            stop = P[P_STOPK] * th2 * th2 / (2.0 * eps) - P[P_STOPC] * (-th2 / eps) * th2d
        elif eps > 0.0:
            stop = -P[P_STOPK] * (th2 + 0.5 * eps) - P[P_STOPC] * th2d
        else:
            stop = -P[P_STOPK] * th2 - P[P_STOPC] * th2d
        if stop < 0.0 and P[P_STOPPUSHONLY] != 0.0:  # a contact pushes, it never pulls
            stop = 0.0
    if C[C_TYPE] == TYPE_A:
        tau_h = -P[ko + 3] * q[1]
        tau_k = -P[ko + 4] * (th2 - P[P_KNEEREST])
        Q[1] += tau_h + tau_k + stop
        Q[2] -= tau_k + stop
        if P[P_HIPBETWEEN] != 0.0:
            Q[0] -= tau_h
            torques[1] = qd[1] - qd[0]
        else:
            torques[1] = qd[1]
        torques[0] = tau_h
        torques[2] = tau_k
        torques[3] = th2d
    else:
        tau_h = -P[ko + 0] * q[1]
        tau_k = -P[ko + 1] * th2
        th3 = q[3] - q[2]
        fade = 1.0
        if P[P_FADE] > 0.0:
            fade = 1.0 + th3 / P[P_FADE]
            if fade < 0.0:
                fade = 0.0
            elif fade > 1.0:
                fade = 1.0
        push = P[ko + 2] * P[P_M0] * fade
        if P[P_PUSHRISE] > 0.0:  # the push-off rises from the heel strike on
            rise = (t - C[C_T0]) / P[P_PUSHRISE]
            if rise < 1.0:
                push *= max(rise, 0.0)
        tau_a = -(push + P[P_KAFO + o] * th3)
        Q[1] += tau_h + tau_k + stop
        Q[2] -= tau_k + stop
        Q[3] += tau_a
        Q[2] -= tau_a
        if P[P_GASTRO] != 0.0:
            # biarticular push-off: the gastrocnemius' share flexes the back knee (knee
            # flexion th2 = q1 - q2 positive), on top of the spring k_i22
            tau_g = P[P_GASTRO] * push
            Q[1] += tau_g
            Q[2] -= tau_g
            tau_k = tau_k + tau_g
        if P[P_HIPBETWEEN] != 0.0:
            Q[0] -= tau_h
            torques[1] = qd[1] - qd[0]
        else:
            torques[1] = qd[1]
        torques[0] = tau_h
        torques[2] = tau_k
        torques[3] = th2d
        torques[4] = -push
        torques[5] = qd[3] - qd[2]


@njit(cache=True)
def stance_heel_force(P, C, q, qd, qdd, tidx, ta, tcb, tsb, tn, base, bm, sq, cq, J, pos, bias):
    """Ground forces under the flat stance foot of single stance (type A, ``MODE_ANKLE``):
    (N, F_x, N_heel), the vertical and horizontal ground force on the foot and the vertical
    force its heel carries (N), at the state q, qd with the accelerations qdd of
    :func:`accel` (sq, cq, J, pos, bias: scratch arrays of point_eval's shapes).
    ``ModelOptions.stance_heel_off``'s heel-off is where N_heel reaches 0.

    The ground force on the body is its momentum rate minus gravity, summed over the moving
    bodies (the flat foot is fixed: it adds its weight m_3 g to N, nothing to F_x)::

        N = sum_b m_b (a_b,y + g) + m_3 g,      F_x = sum_b m_b a_b,x
        a_b = J_b qdd + (velocity-product term)  (point_eval's rows of the bodies)

    The fixed foot is in static equilibrium. With the ankle at (x_a, h) over the sole, heel
    at x_a - l_heel and toe at x_a + l_toe, the forces on it are the vertical contact forces
    N_heel, N_toe = N - N_heel at heel and toe, the friction F_x at the sole (h below the
    ankle), its weight at the centroid (x_a + (l_toe - l_heel) / 2, h / 2), and from the shank
    the joint force (no moment about the ankle) and the AFO's torque. The AFO spring's energy
    is k_AFO theta_3^2 / 2 with theta_3 = psi - phi_S (psi = 0 for the flat foot), so its
    torque on the foot is -dV/dpsi = -k_AFO theta_3 = k_AFO q_0 (counter-clockwise positive;
    its torque on the shank, -k_AFO q_0, is :func:`gen_forces`' Q_0). Moments about the
    ankle::

        -l_heel N_heel + l_toe (N - N_heel) + h F_x - m_3 g (l_toe - l_heel) / 2 + k_AFO q_0 = 0
        N_heel = (l_toe N + h F_x - m_3 g (l_toe - l_heel) / 2 + k_AFO q_0) / (l_heel + l_toe)

    The centre of pressure reaches the toe where N_heel = 0. A dorsiflexed ankle (q_0 < 0,
    theta_3 > 0) against the AFO unloads the heel; without an AFO the ankle carries no torque
    here and N_heel is the share of the body's weight that the ankle's position over the foot
    gives the heel (plus h F_x / (l_heel + l_toe)): it stays positive in walking."""
    g = P[P_G]
    N = 0.0
    Fx = 0.0
    for i in range(NQ):  # sq, cq, J, pos, bias are scratch
        sq[i] = math.sin(q[i])
        cq[i] = math.cos(q[i])
    for b in range(NB):
        m = bm[b]
        if m == 0.0:
            continue
        point_eval(b, q, qd, sq, cq, tidx, ta, tcb, tsb, tn, base, False, pos, J, bias)
        ay = bias[1]
        ax = bias[0]
        for i in range(NQ):
            ay += J[1, i] * qdd[i]
            ax += J[0, i] * qdd[i]
        N += m * (ay + g)
        Fx += m * ax
    N += P[P_M3] * g
    lh = P[P_LHEEL]
    lt = P[P_LTOE]
    moment = lt * N + P[P_H] * Fx - 0.5 * (lt - lh) * P[P_M3] * g
    moment += P[P_KAFO + int(C[C_ST])] * q[0]
    return N, Fx, moment / (lh + lt)


def make_ws():
    """Scratch arrays of the hot path (no allocation per evaluation)."""
    return (
        np.zeros((NQ, NQ)),  # 0 M
        np.zeros(NQ),  # 1 h
        np.zeros(NQ),  # 2 Q
        np.zeros((NQ + 3, NQ + 3)),  # 3 A
        np.zeros(NQ + 3),  # 4 b
        np.zeros((2, NQ)),  # 5 J
        np.zeros(2),  # 6 pos
        np.zeros(2),  # 7 bias
        np.zeros(NQ),  # 8 sq
        np.zeros(NQ),  # 9 cq
        np.zeros(NQ),  # 10 qdd
        np.zeros(2 * NQ),  # 11 k2
        np.zeros(2 * NQ),  # 12 k3
        np.zeros(2 * NQ),  # 13 k4
        np.zeros(2 * NQ),  # 14 yt
        np.zeros(3),  # 15 lam
        np.zeros(6),  # 16 torques
        np.zeros(2),  # 17 pos b
        np.zeros(2),  # 18 vel b
        np.zeros(2),  # 19 pos c
        np.zeros(2),  # 20 vel c
        np.zeros((NQ, NQ)),  # 21 Cholesky factor of M
        np.zeros((3, NQ)),  # 22 constraint Jacobian rows
        np.zeros((3, NQ)),  # 23 M^-1 J^T (rows)
        np.zeros(NQ),  # 24 M^-1 (Q - h)
        np.zeros(3),  # 25 constraint right-hand side
        np.zeros((3, 3)),  # 26 Schur complement J M^-1 J^T
        np.zeros(3),  # 27 its right-hand side / multipliers
    )


make_ws_jit = njit(cache=True)(make_ws)


@njit(cache=True)
def _chol_solve(L, x):
    """x <- (L L^T)^-1 x for the NQ x NQ lower factor L."""
    for i in range(NQ):
        acc = x[i]
        for k in range(i):
            acc -= L[i, k] * x[k]
        x[i] = acc / L[i, i]
    for i in range(NQ - 1, -1, -1):
        acc = x[i]
        for k in range(i + 1, NQ):
            acc -= L[k, i] * x[k]
        x[i] = acc / L[i, i]


@njit(cache=True)
def _chol_solve_row(L, Y, r):
    """Row r of Y <- (L L^T)^-1 (row r of Y)."""
    for i in range(NQ):
        acc = Y[r, i]
        for k in range(i):
            acc -= L[i, k] * Y[r, k]
        Y[r, i] = acc / L[i, i]
    for i in range(NQ - 1, -1, -1):
        acc = Y[r, i]
        for k in range(i + 1, NQ):
            acc -= L[k, i] * Y[r, k]
        Y[r, i] = acc / L[i, i]


@njit(cache=True)
def accel(P, C, t, q, qd, tidx, ta, tcb, tsb, tn, base, bm, bI, bw, qdd, lam, torques, ws):
    """Accelerations qdd (4) and contact multipliers lam (3) of the phase. False if singular.

    Type A: lam[0] = swing-ankle constraint torque. Type B: lam[0:2] = back-toe force (x, y),
    lam[2] = back-foot pitch constraint torque (back heel down)."""
    M = ws[0]
    h = ws[1]
    Q = ws[2]
    sq = ws[8]
    cq = ws[9]
    J = ws[5]
    pos = ws[6]
    bias = ws[7]
    mass_bias(q, qd, P[P_G], tidx, ta, tcb, tsb, tn, base, bm, bI, bw, NB, False, M, h, sq, cq,
              J, pos, bias)
    gen_forces(P, C, t, q, qd, Q, torques)
    alpha = P[P_BAUM]
    if C[C_TYPE] == TYPE_A:
        nc = 1
    elif C[C_BFLAT] != 0.0:
        nc = 3
    else:
        nc = 2
    Jc = ws[22]
    rc = ws[25]
    for k in range(3):
        rc[k] = 0.0
        for j in range(NQ):
            Jc[k, j] = 0.0
    if C[C_TYPE] == TYPE_A:
        th, thd, thdd = ankle_reference(C, t, P[P_TAU], P[P_ANKLETARGET])
        if P[P_TAU] <= 0.0:
            th = C[C_A0]  # seed: neutral ankle applied at toe-off (C_A0 is 0 after the jump)
        Jc[0, 2] = -1.0
        Jc[0, 3] = 1.0
        err = q[3] - q[2] - th
        errd = qd[3] - qd[2] - thd
        rc[0] = thdd - 2.0 * alpha * errd - alpha * alpha * err
    else:
        point_eval(PT_O_TOE, q, qd, sq, cq, tidx, ta, tcb, tsb, tn, base, False, pos, J, bias)
        for k in range(2):
            v = 0.0
            for j in range(NQ):
                Jc[k, j] = J[k, j]
                v += J[k, j] * qd[j]
            target = C[C_TX] if k == 0 else C[C_TY]
            rc[k] = -bias[k] - 2.0 * alpha * v - alpha * alpha * (pos[k] - target)
        if nc == 3:
            Jc[2, 3] = 1.0
            rc[2] = -2.0 * alpha * qd[3] - alpha * alpha * q[3]
    # Schur complement: M qdd = Q - h + Jc^T lam, Jc qdd = rc
    #   x0 = M^-1 (Q - h), Y_k = M^-1 Jc_k^T, (Jc Y^T) lam = rc - Jc x0, qdd = x0 + Y^T lam
    L = ws[21]
    for i in range(NQ):
        for j in range(i + 1):
            acc = M[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                if acc <= 1e-14:
                    return False
                L[i, i] = math.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    x0 = ws[24]
    for i in range(NQ):
        x0[i] = Q[i] - h[i]
    _chol_solve(L, x0)
    Y = ws[23]
    for k in range(nc):
        for i in range(NQ):
            Y[k, i] = Jc[k, i]
        _chol_solve_row(L, Y, k)
    S = ws[26]
    sb = ws[27]
    for k in range(nc):
        acc = rc[k]
        for i in range(NQ):
            acc -= Jc[k, i] * x0[i]
        sb[k] = acc
        for m in range(nc):
            v = 0.0
            for i in range(NQ):
                v += Jc[k, i] * Y[m, i]
            S[k, m] = v
    ok = solve_linear(S, sb, nc)
    for i in range(NQ):
        v = x0[i]
        for k in range(nc):
            v += Y[k, i] * sb[k]
        qdd[i] = v
    for k in range(3):
        lam[k] = 0.0
    for k in range(nc):
        lam[k] = sb[k]
    return ok
