"""The compiled forward pass over one gait cycle (seed Fig. 2-3: SW, DS, SS, DS).

Fixed-step RK4 (``P_DT``) with the acceleration of the accepted step reused as the next
step's first stage; events are located inside a step by regula falsi (Illinois) on the step
length, to 1e-9 s. One cycle from the start leg's toe-off (t0) to its next toe-off (t4):

    k = 0  A: start leg swings, other leg in single stance      -> heel strike (t1)
    k = 1  B: double stance, start leg in front                  -> other leg toe-off (t2)
    k = 2  A: other leg swings                                   -> heel strike (t3)
    k = 3  B: double stance, other leg in front                  -> start leg toe-off (t4)

``run_batch`` runs many initial states on all cores (threads sharing out the states of small
batches, the compiled parallel region for large ones). The hot path (the "fast hot path"
section) is a scalar, bit-identical rewrite of app.model.dynamics' equations for speed.
"""

from __future__ import annotations

import itertools
import math
import os
import queue
import threading
import time

import numba
import numpy as np
from numba import njit, prange

from app.model.dynamics import (
    B_O_FOOT,
    B_O_SHANK,
    B_O_THIGH,
    B_ST_FOOT,
    B_ST_SHANK,
    B_ST_THIGH,
    B_UPPER,
    C_A0,
    C_AD0,
    C_BFLAT,
    C_MODE,
    C_PX,
    C_PY,
    C_ST,
    C_T0,
    C_THA,
    C_THK,
    C_TX,
    C_TY,
    C_TYPE,
    MODE_ANKLE,
    MODE_HEEL,
    MODE_TOE,
    NB,
    NC,
    NP,
    NQ,
    NROW,
    NT,
    P_AC,
    P_AFOLANDING,
    P_AHL,
    P_ANKLETARGET,
    P_AT,
    P_BAUM,
    P_BC,
    P_BHL,
    P_BT,
    P_CONTHIPW,
    P_DT,
    P_FADE,
    P_G,
    P_GASTRO,
    P_H,
    P_HEELOFF,
    P_HEELROCKER,
    P_HIPBETWEEN,
    P_HSGUARDHIP,
    P_IF,
    P_K,
    P_KAFO,
    P_KNEEREST,
    P_L1,
    P_L2,
    P_LHEEL,
    P_LTOE,
    P_M0,
    P_M1,
    P_M2,
    P_M3,
    P_M4,
    P_MAXLEG,
    P_MAXT,
    P_PLASTIC,
    P_PUSHRISE,
    P_STOPC,
    P_STOPK,
    P_STOPPUSHONLY,
    P_STOPRAMP,
    P_TAU,
    PT_HIP,
    PT_O_ANKLE,
    PT_O_HEEL,
    PT_O_KNEE,
    PT_O_TOE,
    PT_ST_ANKLE,
    PT_ST_HEEL,
    PT_ST_KNEE,
    PT_ST_TOE,
    TYPE_A,
    TYPE_B,
    build_reduced,
    mass_bias,
    point_eval,
    solve_linear,
)
from app.numba_cache import use_versioned_numba_cache

# ---- result vector ----------------------------------------------------------------------
R_STATUS, R_PHASE, R_REASON = 0, 1, 2
R_T = 3  # 5 event times
R_TH_END = 8  # 6
R_THD_END = 14  # 6
R_SL = 20  # step length left, right (heel to heel just after the strike, the struck foot flat)
R_HIPDX = 22
R_WORK = 23
R_IMPULSE = 24
R_MINCLEAR = 25
R_MINFRONT = 26
R_RESID_TH = 27
R_RESID_THD = 28
R_NREC = 29
R_TFF = 30  # foot-flat time in the two double stances (nan if none)
R_MAXKNEE = 32  # max knee flexion left, right
R_STEPFRONTMIN = 34  # min front vertical force in each double stance (2)
R_HS_STANCE_PITCH = 36  # stance shank pitch (knee - hip, rad) at the heel strike of left, right
# the landing leg's own shank at its heel strike (left, right): pitch (angles are continuous
# across the impact) and its rate just before and just after the impact (rad, rad/s); and the
# back leg's shank at its toe-off (left, right): pitch and rate. What an IMU on that shank
# reads at its events (seed Eq. 3-18..3-21), for a periodic gait matched to a session
R_HS_SWING_PITCH = 38
R_HS_SWING_RATE_PRE = 40
R_HS_SWING_RATE_POST = 42
R_TO_PITCH = 44
R_TO_RATE = 46
# height of the striking foot's heel just before the strike's map (left, right; m, < 0 below
# the ground): the strike is timed when the laid-flat foot touches (the ankle at ankle height),
# so the still-tilted foot's heel may be under the ground by then (docs/model.md 3)
R_HS_HEEL_PRE = 48
NRES = 50

REASONS = {
    0: "",
    1: "initial geometry: the back toe is not on the ground",
    2: "fall: the stance/front leg passed the maximum leg angle",
    3: "no event within the maximum phase time",
    4: "the back heel went into the ground",
    5: "the back knee hyperextended past the knee stop",
    6: "numerical: singular constraint system",
    7: "collapse: the hip dropped below half the leg length",
    8: "the stance foot was still on its heel at heel strike",
    9: "the swing leg moved backwards past the stance leg",
    10: "the kinetic energy at heel strike cannot lay the foot flat against the AFO",
}

# full floating-chain rows: 0 upper body; side s: 1+3s thigh, 2+3s shank, 3+3s foot;
# points 7+4s knee, 8+4s ankle, 9+4s heel, 10+4s toe
NROW_FULL = 15


use_versioned_numba_cache()  # before the first @njit: one cache per version of the sources


@njit(cache=True)
def _add(r, i, a, b, tidx, ta, tcb, tsb, tn):
    k = tn[r]
    tidx[r, k] = i
    ta[r, k] = a
    tcb[r, k] = math.cos(b)
    tsb[r, k] = math.sin(b)
    tn[r] = k + 1


@njit(cache=True)
def build_full(P, tidx, ta, tcb, tsb, tn, base, bm, bI, bw):
    """Term tables of the floating chain q8 = [x, y, phi_T1, phi_S1, psi_1, phi_T2, ...]."""
    L1 = P[P_L1]
    L2 = P[P_L2]
    for r in range(NROW_FULL):
        tn[r] = 0
        base[r, 0] = 0.0
        base[r, 1] = 0.0
    bm[0] = P[P_M4]
    bI[0] = 0.0
    bw[0] = -1
    for s in range(2):
        iT = 2 + 3 * s
        iS = iT + 1
        iF = iT + 2
        r = 1 + 3 * s
        _add(r, iT, 0.5 * L1, 0.0, tidx, ta, tcb, tsb, tn)
        bm[r] = P[P_M1]
        bI[r] = P[P_M1] * L1 * L1 / 12.0
        bw[r] = iT
        r = 2 + 3 * s
        _add(r, iT, L1, 0.0, tidx, ta, tcb, tsb, tn)
        _add(r, iS, 0.5 * L2, 0.0, tidx, ta, tcb, tsb, tn)
        bm[r] = P[P_M2]
        bI[r] = P[P_M2] * L2 * L2 / 12.0
        bw[r] = iS
        r = 3 + 3 * s
        _add(r, iT, L1, 0.0, tidx, ta, tcb, tsb, tn)
        _add(r, iS, L2, 0.0, tidx, ta, tcb, tsb, tn)
        _add(r, iF, P[P_AC], P[P_BC], tidx, ta, tcb, tsb, tn)
        bm[r] = P[P_M3]
        bI[r] = P[P_IF]
        bw[r] = iF
        k = 7 + 4 * s
        _add(k, iT, L1, 0.0, tidx, ta, tcb, tsb, tn)
        for j in range(3):
            _add(k + 1 + j, iT, L1, 0.0, tidx, ta, tcb, tsb, tn)
            _add(k + 1 + j, iS, L2, 0.0, tidx, ta, tcb, tsb, tn)
        _add(k + 2, iF, P[P_AHL], P[P_BHL], tidx, ta, tcb, tsb, tn)
        _add(k + 3, iF, P[P_AT], P[P_BT], tidx, ta, tcb, tsb, tn)


@njit(cache=True)
def _point_pos_vel_full(r, q, qd, tidx, ta, tcb, tsb, tn, base, trans, pos, vel):
    n = q.shape[0]
    sq = np.sin(q)
    cq = np.cos(q)
    J = np.empty((2, n))
    bias = np.empty(2)
    point_eval(r, q, qd, sq, cq, tidx, ta, tcb, tsb, tn, base, trans, pos, J, bias)
    vel[0] = 0.0
    vel[1] = 0.0
    for i in range(n):
        vel[0] += J[0, i] * qd[i]
        vel[1] += J[1, i] * qd[i]


@njit(cache=True)
def joint_state(C, q, qd, th, thd):
    """Seed-order joint angles and rates (rad) from the reduced state of phase C."""
    s = int(C[C_ST])
    o = 1 - s
    thk = C[C_THK]
    th[3 * s] = q[0] + thk
    th[3 * s + 1] = thk
    thd[3 * s] = qd[0]
    thd[3 * s + 1] = 0.0
    if C[C_MODE] != MODE_ANKLE:
        th[3 * s + 2] = C[C_THA]
        thd[3 * s + 2] = 0.0
    else:
        th[3 * s + 2] = -q[0]
        thd[3 * s + 2] = -qd[0]
    th[3 * o] = q[1]
    th[3 * o + 1] = q[1] - q[2]
    th[3 * o + 2] = q[3] - q[2]
    thd[3 * o] = qd[1]
    thd[3 * o + 1] = qd[1] - qd[2]
    thd[3 * o + 2] = qd[3] - qd[2]


@njit(cache=True)
def reduced_to_full(C, q, qd, hip, hipv, q8, qd8):
    s = int(C[C_ST])
    o = 1 - s
    q8[0] = hip[0]
    q8[1] = hip[1]
    qd8[0] = hipv[0]
    qd8[1] = hipv[1]
    i = 2 + 3 * s
    q8[i] = q[0] + C[C_THK]
    q8[i + 1] = q[0]
    qd8[i] = qd[0]
    qd8[i + 1] = qd[0]
    if C[C_MODE] != MODE_ANKLE:
        q8[i + 2] = q[0] + C[C_THA]
        qd8[i + 2] = qd[0]
    else:
        q8[i + 2] = 0.0
        qd8[i + 2] = 0.0
    j = 2 + 3 * o
    for k in range(3):
        q8[j + k] = q[1 + k]
        qd8[j + k] = qd[1 + k]


@njit(cache=True)
def full_tables(P):
    """The floating chain's term tables and body masses (:func:`build_full`), allocated."""
    tidx = np.zeros((NROW_FULL, NT), np.int64)
    ta = np.zeros((NROW_FULL, NT))
    tcb = np.zeros((NROW_FULL, NT))
    tsb = np.zeros((NROW_FULL, NT))
    tn = np.zeros(NROW_FULL, np.int64)
    base = np.zeros((NROW_FULL, 2))
    bm = np.zeros(7)
    bI = np.zeros(7)
    bw = np.zeros(7, np.int64)
    build_full(P, tidx, ta, tcb, tsb, tn, base, bm, bI, bw)
    return tidx, ta, tcb, tsb, tn, base, bm, bI, bw


@njit(cache=True)
def full_impact(P, q8, qd8, Cn, plastic, out):
    """Post-event rates of the floating chain under the contacts of the new phase Cn.

    plastic: qd+ minimises the kinetic-energy distance to qd- subject to J qd+ = b (a perfectly
    plastic impact; the momentum change is the contact impulse). Otherwise the Euclidean
    distance of the rates (joint-rate continuity as far as the contacts allow), the hip's
    velocity weighted by P_CONTHIPW (1 / leg length^2 by default, so that every term is in
    1/s^2; 1 for "metres", the map until 2026-12-24)."""
    tidx, ta, tcb, tsb, tn, base, bm, bI, bw = full_tables(P)
    M = np.empty((8, 8))
    h = np.empty(8)
    mass_bias(q8, qd8, P[P_G], tidx, ta, tcb, tsb, tn, base, bm, bI, bw, 7, True, M, h,
              np.empty(8), np.empty(8), np.empty((2, 8)), np.empty(2), np.empty(2))
    Jc = np.zeros((7, 8))
    bc = np.zeros(7)
    nc = 0
    s = int(Cn[C_ST])
    o = 1 - s
    sq = np.sin(q8)
    cq = np.cos(q8)
    Jp = np.empty((2, 8))
    pos = np.empty(2)
    bias = np.empty(2)
    iT = 2 + 3 * s
    if Cn[C_MODE] != MODE_ANKLE:
        prow = 9 + 4 * s if Cn[C_MODE] == MODE_HEEL else 10 + 4 * s
        point_eval(prow, q8, qd8, sq, cq, tidx, ta, tcb, tsb, tn, base, True, pos, Jp, bias)
        for k in range(2):
            for j in range(8):
                Jc[nc, j] = Jp[k, j]
            nc += 1
        Jc[nc, iT + 2] = 1.0  # ankle lock psi - phi_S
        Jc[nc, iT + 1] = -1.0
        nc += 1
    else:
        point_eval(8 + 4 * s, q8, qd8, sq, cq, tidx, ta, tcb, tsb, tn, base, True, pos, Jp, bias)
        for k in range(2):
            for j in range(8):
                Jc[nc, j] = Jp[k, j]
            nc += 1
        Jc[nc, iT + 2] = 1.0  # foot flat and fixed
        nc += 1
    Jc[nc, iT] = 1.0  # knee lock phi_T - phi_S
    Jc[nc, iT + 1] = -1.0
    nc += 1
    jT = 2 + 3 * o
    if Cn[C_TYPE] == TYPE_A:
        Jc[nc, jT + 2] = 1.0
        Jc[nc, jT + 1] = -1.0
        bc[nc] = qd8[jT + 2] - qd8[jT + 1]
        nc += 1
    else:
        point_eval(10 + 4 * o, q8, qd8, sq, cq, tidx, ta, tcb, tsb, tn, base, True, pos, Jp, bias)
        for k in range(2):
            for j in range(8):
                Jc[nc, j] = Jp[k, j]
            nc += 1
        if Cn[C_BFLAT] != 0.0:
            Jc[nc, jT + 2] = 1.0
            nc += 1
    n = 8 + nc
    A = np.zeros((n, n))
    b = np.zeros(n)
    for i in range(8):
        for j in range(8):
            if plastic:
                A[i, j] = M[i, j]
            elif i == j:  # the hip's velocity (i < 2) weighted to 1/s like the rates
                A[i, j] = 1.0 if i >= 2 else P[P_CONTHIPW]
    for i in range(8):
        s_ = 0.0
        for j in range(8):
            s_ += A[i, j] * qd8[j]
        b[i] = s_
    for k in range(nc):
        for j in range(8):
            A[8 + k, j] = Jc[k, j]
            A[j, 8 + k] = Jc[k, j]
        b[8 + k] = bc[k]
    ok = solve_linear(A, b, n)
    for i in range(8):
        out[i] = b[i]
    return ok


@njit(cache=True)
def full_kinetic_energy(P, q8, qd8):
    """Kinetic energy (J) of the floating chain: qd8' M(q8) qd8 / 2."""
    tidx, ta, tcb, tsb, tn, base, bm, bI, bw = full_tables(P)
    M = np.empty((8, 8))
    h = np.empty(8)
    mass_bias(q8, qd8, P[P_G], tidx, ta, tcb, tsb, tn, base, bm, bI, bw, 7, True, M, h,
              np.empty(8), np.empty(8), np.empty((2, 8)), np.empty(2), np.empty(2))
    T = 0.0
    for i in range(8):
        for j in range(8):
            T += 0.5 * qd8[i] * M[i, j] * qd8[j]
    return T


@njit(cache=True)
def full_to_reduced(P, Cn, q8, qd8, q, qd):
    """Reduced state of phase Cn from the floating chain; sets Cn's locks and pivot."""
    tidx, ta, tcb, tsb, tn, base, _, _, _ = full_tables(P)
    s = int(Cn[C_ST])
    o = 1 - s
    iT = 2 + 3 * s
    jT = 2 + 3 * o
    q[0] = q8[iT + 1]
    qd[0] = qd8[iT + 1]
    Cn[C_THK] = q8[iT] - q8[iT + 1]
    Cn[C_THA] = q8[iT + 2] - q8[iT + 1]
    for k in range(3):
        q[1 + k] = q8[jT + k]
        qd[1 + k] = qd8[jT + k]
    pos = np.empty(2)
    vel = np.empty(2)
    r = 8 + 4 * s
    if Cn[C_MODE] == MODE_HEEL:
        r = 9 + 4 * s
    elif Cn[C_MODE] == MODE_TOE:
        r = 10 + 4 * s
    _point_pos_vel_full(r, q8, qd8, tidx, ta, tcb, tsb, tn, base, True, pos, vel)
    Cn[C_PX] = pos[0]
    Cn[C_PY] = pos[1]
    if Cn[C_TYPE] == TYPE_B:
        _point_pos_vel_full(10 + 4 * o, q8, qd8, tidx, ta, tcb, tsb, tn, base, True, pos, vel)
        Cn[C_TX] = pos[0]
        Cn[C_TY] = pos[1]

# ---- fast hot path ------------------------------------------------------------------------
# The arithmetic is that of app.model.dynamics (point_eval, mass_bias, gen_forces, accel,
# solve_linear), operation for operation and in the same order, so the results are
# bit-identical (tests/unit/model/test_kernel_reference.py, test_kernel_fast_path.py). What
# makes it faster:
# * one float array KS per cycle holds everything the hot functions read (a copy of P and of
#   the phase configuration C, the term parameters of the phase, the kinematics cache); the
#   hot functions take KS and scalars or tuples and return tuples. (Every array argument of a
#   compiled call costs an atomic reference-count increment and decrement; the previous
#   kernel passed tuples of up to 28 work arrays down three call levels, which was about half
#   of its run time.)
# * the kinematics of all reduced rows (position, Jacobian, velocity-product acceleration) are
#   evaluated once per state, in scalar code (one sin/cos per coordinate), and cached by the
#   state vector, so the derivative, the event functions, the support force and the
#   diagnostics of one state share them. Every row of build_reduced is an earlier row plus at
#   most one term, so a row is its parent's sums plus that term (the same sums in the same
#   order); _build checks that the tables have this structure;
# * the mass matrix is accumulated on its lower triangle (all the Cholesky factorisation reads)
#   and only over each body's non-zero Jacobian columns (the skipped terms are exact zeros);
#   the Cholesky factorisation, its solves and the 1-3 multiplier solve are unrolled;
# * the regula falsi of a type-A event skips the derivative at the trial state (only the
#   type-B event functions read its multipliers).

# term slots (the last term of a row; S = stance side, O = other side)
TS_SA, TS_SK, TS_H, TS_SHL, TS_STO, TS_BSS, TS_BST, TS_BSF = range(8)
TS_BOT, TS_OK, TS_BOS, TS_OA, TS_BOF, TS_OH, TS_OT = range(8, 15)
NTS = 15
KW = 12  # per row in the kinematics: x, y, bias x, bias y, J[0, 0:4], J[1, 0:4]
# layout of KS
O_P = 0  # copy of P
O_C = O_P + NP  # copy of C (set by _build)
O_TP = O_C + NC  # term parameters (a, cos beta, sin beta) per slot
O_TB = O_TP + 3 * NTS  # bases of the stance ankle, stance heel, stance toe (x, y)
O_FL = O_TB + 6  # flags: stance ankle / heel / toe / foot row has a term
O_BM = O_FL + 4  # body masses
O_BI = O_BM + NB  # body inertias
O_KV = O_BI + NB  # kinematics of every row at the cached state
O_KQ = O_KV + NROW * KW  # the cached state
O_VALID = O_KQ + 2 * NQ  # 1.0 when the cache is valid
O_QDD = O_VALID + 1  # the last accelerations (dynamics' shared ws[10])
O_AR = O_QDD + NQ  # swing-ankle reference cache: t (nan: invalid), angle, rate, acceleration
NKS = O_AR + 4


@njit(cache=True)
def make_tables():
    """Term tables of the reduced system (build_reduced's outputs)."""
    return (np.zeros((NROW, NT), np.int64), np.zeros((NROW, NT)), np.zeros((NROW, NT)),
            np.zeros((NROW, NT)), np.zeros(NROW, np.int64), np.zeros((NROW, 2)),
            np.zeros(NB), np.zeros(NB), np.zeros(NB, np.int64))


@njit(cache=True)
def _child(T, r, p, col):
    """Row r is row p (same base, same terms) plus one last term on coordinate col
    (col < 0: no extra term)."""
    tidx, ta, tcb, tsb, tn, base = T[0], T[1], T[2], T[3], T[4], T[5]
    extra = 0 if col < 0 else 1
    if tn[r] != tn[p] + extra or base[r, 0] != base[p, 0] or base[r, 1] != base[p, 1]:
        return False
    for k in range(tn[p]):
        if (tidx[r, k] != tidx[p, k] or ta[r, k] != ta[p, k] or tcb[r, k] != tcb[p, k]
                or tsb[r, k] != tsb[p, k]):
            return False
    return col < 0 or tidx[r, tn[r] - 1] == col


@njit(cache=True)
def _slot(T, r, KS, s):
    k = T[4][r] - 1
    KS[O_TP + 3 * s] = T[1][r, k]
    KS[O_TP + 3 * s + 1] = T[2][r, k]
    KS[O_TP + 3 * s + 2] = T[3][r, k]


@njit(cache=True)
def _build(P, C, T, KS):
    """build_reduced for phase C, then KS (P, C, term parameters, masses); invalidates the
    kinematics cache. Raises if the tables do not have the structure the scalar evaluation
    assumes (a change of build_reduced must be mirrored in _kin)."""
    tidx, ta, tcb, tsb, tn, base, bm, bI, bw = T
    build_reduced(P, C, tidx, ta, tcb, tsb, tn, base, bm, bI, bw)
    for i in range(NP):
        KS[O_P + i] = P[i]
    for i in range(NC):
        KS[O_C + i] = C[i]
    for b in range(NB):
        KS[O_BM + b] = bm[b]
        KS[O_BI + b] = bI[b]
    KS[O_VALID] = 0.0
    KS[O_AR] = np.nan
    ok = tn[PT_ST_ANKLE] <= 1 and (tn[PT_ST_ANKLE] == 0 or tidx[PT_ST_ANKLE, 0] == 0)
    KS[O_FL] = float(tn[PT_ST_ANKLE])
    KS[O_TB] = base[PT_ST_ANKLE, 0]
    KS[O_TB + 1] = base[PT_ST_ANKLE, 1]
    if tn[PT_ST_ANKLE]:
        _slot(T, PT_ST_ANKLE, KS, TS_SA)
    for r, ts, j in ((PT_ST_HEEL, TS_SHL, 1), (PT_ST_TOE, TS_STO, 2)):
        if tn[r] == 0:
            KS[O_FL + j] = 0.0
            KS[O_TB + 2 * j] = base[r, 0]
            KS[O_TB + 2 * j + 1] = base[r, 1]
        else:
            KS[O_FL + j] = 1.0
            ok &= _child(T, r, PT_ST_ANKLE, 0)
            _slot(T, r, KS, ts)
    foot = tn[B_ST_FOOT] - tn[PT_ST_ANKLE]
    KS[O_FL + 3] = float(foot)
    ok &= _child(T, B_ST_FOOT, PT_ST_ANKLE, 0 if foot else -1)
    if foot:
        _slot(T, B_ST_FOOT, KS, TS_BSF)
    for r, p, col, ts in ((PT_ST_KNEE, PT_ST_ANKLE, 0, TS_SK), (PT_HIP, PT_ST_KNEE, 0, TS_H),
                          (B_ST_SHANK, PT_ST_ANKLE, 0, TS_BSS),
                          (B_ST_THIGH, PT_ST_KNEE, 0, TS_BST), (B_O_THIGH, PT_HIP, 1, TS_BOT),
                          (PT_O_KNEE, PT_HIP, 1, TS_OK), (B_O_SHANK, PT_O_KNEE, 2, TS_BOS),
                          (PT_O_ANKLE, PT_O_KNEE, 2, TS_OA), (B_O_FOOT, PT_O_ANKLE, 3, TS_BOF),
                          (PT_O_HEEL, PT_O_ANKLE, 3, TS_OH), (PT_O_TOE, PT_O_ANKLE, 3, TS_OT)):
        ok &= _child(T, r, p, col)
        _slot(T, r, KS, ts)
    ok &= _child(T, B_UPPER, PT_HIP, -1)
    ok &= (bw[B_ST_SHANK] == 0 and bw[B_ST_THIGH] == 0 and bw[B_UPPER] == -1
           and bI[B_UPPER] == 0.0 and bw[B_O_THIGH] == 1 and bw[B_O_SHANK] == 2
           and bw[B_O_FOOT] == 3 and (bw[B_ST_FOOT] == 0 or (bm[B_ST_FOOT] == 0.0
                                                            and bI[B_ST_FOOT] == 0.0)))
    if not ok:
        raise ValueError("kernel: the reduced tables do not have the structure of the fast path")


@njit(inline="always")
def _tup(y):
    return (y[0], y[1], y[2], y[3], y[4], y[5], y[6], y[7])


@njit(inline="always")
def _tm(x, y, j0, j1, bx, by, KS, s, si, ci, w2):
    """point_eval's accumulation of one term (slot s) on a coordinate with sin si, cos ci."""
    o = O_TP + 3 * s
    a = KS[o]
    cb = KS[o + 1]
    sb = KS[o + 2]
    sn = si * cb + ci * sb
    cs = ci * cb - si * sb
    return x + a * sn, y - a * cs, j0 + a * cs, j1 + a * sn, bx - a * w2 * sn, by + a * w2 * cs


@njit(inline="always")
def _put(KS, r, x, y, bx, by):
    o = O_KV + KW * r
    KS[o] = x
    KS[o + 1] = y
    KS[o + 2] = bx
    KS[o + 3] = by


@njit(inline="always")
def _putj(KS, r, col, j0, j1):
    o = O_KV + KW * r
    KS[o + 4 + col] = j0
    KS[o + 8 + col] = j1


@njit(cache=True)
def _kin(KS, z):
    """Kinematics of every reduced row at the state z (8-tuple q, qd), unless cached."""
    if (KS[O_VALID] == 1.0 and KS[O_KQ] == z[0] and KS[O_KQ + 1] == z[1]
            and KS[O_KQ + 2] == z[2] and KS[O_KQ + 3] == z[3] and KS[O_KQ + 4] == z[4]
            and KS[O_KQ + 5] == z[5] and KS[O_KQ + 6] == z[6] and KS[O_KQ + 7] == z[7]):
        return
    s0 = math.sin(z[0])
    c0 = math.cos(z[0])
    s1 = math.sin(z[1])
    c1 = math.cos(z[1])
    s2 = math.sin(z[2])
    c2 = math.cos(z[2])
    s3 = math.sin(z[3])
    c3 = math.cos(z[3])
    w0 = z[4] * z[4]
    w1 = z[5] * z[5]
    w2 = z[6] * z[6]
    w3 = z[7] * z[7]
    # stance leg (coordinate 0)
    ax, ay, aj0, aj1, abx, aby = KS[O_TB], KS[O_TB + 1], 0.0, 0.0, 0.0, 0.0
    if KS[O_FL] != 0.0:
        ax, ay, aj0, aj1, abx, aby = _tm(ax, ay, aj0, aj1, abx, aby, KS, TS_SA, s0, c0, w0)
    _put(KS, PT_ST_ANKLE, ax, ay, abx, aby)
    _putj(KS, PT_ST_ANKLE, 0, aj0, aj1)
    kx, ky, kj0, kj1, kbx, kby = _tm(ax, ay, aj0, aj1, abx, aby, KS, TS_SK, s0, c0, w0)
    _put(KS, PT_ST_KNEE, kx, ky, kbx, kby)
    _putj(KS, PT_ST_KNEE, 0, kj0, kj1)
    hx, hy, hj0, hj1, hbx, hby = _tm(kx, ky, kj0, kj1, kbx, kby, KS, TS_H, s0, c0, w0)
    _put(KS, PT_HIP, hx, hy, hbx, hby)
    _putj(KS, PT_HIP, 0, hj0, hj1)
    _put(KS, B_UPPER, hx, hy, hbx, hby)
    _putj(KS, B_UPPER, 0, hj0, hj1)
    x, yy, j0, j1, bx, by = _tm(ax, ay, aj0, aj1, abx, aby, KS, TS_BSS, s0, c0, w0)
    _put(KS, B_ST_SHANK, x, yy, bx, by)
    _putj(KS, B_ST_SHANK, 0, j0, j1)
    x, yy, j0, j1, bx, by = _tm(kx, ky, kj0, kj1, kbx, kby, KS, TS_BST, s0, c0, w0)
    _put(KS, B_ST_THIGH, x, yy, bx, by)
    _putj(KS, B_ST_THIGH, 0, j0, j1)
    x, yy, j0, j1, bx, by = ax, ay, aj0, aj1, abx, aby
    if KS[O_FL + 3] != 0.0:
        x, yy, j0, j1, bx, by = _tm(x, yy, j0, j1, bx, by, KS, TS_BSF, s0, c0, w0)
    _put(KS, B_ST_FOOT, x, yy, bx, by)
    _putj(KS, B_ST_FOOT, 0, j0, j1)
    for r, ts, j in ((PT_ST_HEEL, TS_SHL, 1), (PT_ST_TOE, TS_STO, 2)):
        if KS[O_FL + j] != 0.0:
            x, yy, j0, j1, bx, by = _tm(ax, ay, aj0, aj1, abx, aby, KS, ts, s0, c0, w0)
        else:
            x, yy, j0, j1, bx, by = (KS[O_TB + 2 * j], KS[O_TB + 2 * j + 1], 0.0, 0.0, 0.0,
                                     0.0)
        _put(KS, r, x, yy, bx, by)
        _putj(KS, r, 0, j0, j1)
    # other leg from the hip (coordinates 1, 2, 3; column 0 is the hip's)
    for r in (B_O_THIGH, PT_O_KNEE, B_O_SHANK, PT_O_ANKLE, B_O_FOOT, PT_O_HEEL, PT_O_TOE):
        _putj(KS, r, 0, hj0, hj1)
    x, yy, j0, j1, bx, by = _tm(hx, hy, 0.0, 0.0, hbx, hby, KS, TS_BOT, s1, c1, w1)
    _put(KS, B_O_THIGH, x, yy, bx, by)
    _putj(KS, B_O_THIGH, 1, j0, j1)
    nx, ny, n10, n11, nbx, nby = _tm(hx, hy, 0.0, 0.0, hbx, hby, KS, TS_OK, s1, c1, w1)
    _put(KS, PT_O_KNEE, nx, ny, nbx, nby)
    _putj(KS, PT_O_KNEE, 1, n10, n11)
    x, yy, j0, j1, bx, by = _tm(nx, ny, 0.0, 0.0, nbx, nby, KS, TS_BOS, s2, c2, w2)
    _put(KS, B_O_SHANK, x, yy, bx, by)
    _putj(KS, B_O_SHANK, 1, n10, n11)
    _putj(KS, B_O_SHANK, 2, j0, j1)
    ox, oy, o20, o21, obx, oby = _tm(nx, ny, 0.0, 0.0, nbx, nby, KS, TS_OA, s2, c2, w2)
    _put(KS, PT_O_ANKLE, ox, oy, obx, oby)
    _putj(KS, PT_O_ANKLE, 1, n10, n11)
    _putj(KS, PT_O_ANKLE, 2, o20, o21)
    for r, ts in ((B_O_FOOT, TS_BOF), (PT_O_HEEL, TS_OH), (PT_O_TOE, TS_OT)):
        x, yy, j0, j1, bx, by = _tm(ox, oy, 0.0, 0.0, obx, oby, KS, ts, s3, c3, w3)
        _put(KS, r, x, yy, bx, by)
        _putj(KS, r, 1, n10, n11)
        _putj(KS, r, 2, o20, o21)
        _putj(KS, r, 3, j0, j1)
    for i in range(2 * NQ):
        KS[O_KQ + i] = z[i]
    KS[O_VALID] = 1.0


@njit(cache=True)
def _ppv(KS, r, y):
    """Position and velocity (x, y, vx, vy) of reduced row r at the state y (array)."""
    z = _tup(y)
    _kin(KS, z)
    o = O_KV + KW * r
    vx = 0.0
    vy = 0.0
    for i in range(NQ):
        vx += KS[o + 4 + i] * z[NQ + i]
        vy += KS[o + 8 + i] * z[NQ + i]
    return KS[o], KS[o + 1], vx, vy


@njit(inline="always")
def _mb1(KS, b, g, h0, m00):
    """mass_bias contribution of a body on coordinate 0 only (then its inertia)."""
    o = O_KV + KW * b
    m = KS[O_BM + b]
    j0 = KS[o + 4]
    j1 = KS[o + 8]
    h0 += m * (j0 * KS[o + 2] + j1 * KS[o + 3] + g * j1)
    m00 += m * (j0 * j0 + j1 * j1)
    return h0, m00


@njit(inline="always")
def _cs(L, x0, x1, x2, x3):
    """dynamics._chol_solve: (L L^T)^-1 x for the factor L (10-tuple, row-wise lower)."""
    L00, L10, L11, L20, L21, L22, L30, L31, L32, L33 = L
    x0 = x0 / L00
    x1 = (x1 - L10 * x0) / L11
    x2 = (x2 - L20 * x0 - L21 * x1) / L22
    x3 = (x3 - L30 * x0 - L31 * x1 - L32 * x2) / L33
    x3 = x3 / L33
    x2 = (x2 - L32 * x3) / L22
    x1 = (x1 - L21 * x2 - L31 * x3) / L11
    x0 = (x0 - L10 * x1 - L20 * x2 - L30 * x3) / L00
    return x0, x1, x2, x3


@njit(inline="always")
def _dot4(a0, a1, a2, a3, b0, b1, b2, b3):
    v = 0.0
    v += a0 * b0
    v += a1 * b1
    v += a2 * b2
    v += a3 * b3
    return v


@njit(inline="always")
def _res4(r, a0, a1, a2, a3, x0, x1, x2, x3):
    acc = r
    acc -= a0 * x0
    acc -= a1 * x1
    acc -= a2 * x2
    acc -= a3 * x3
    return acc


@njit(cache=True)
def _solve2(a00, a01, a10, a11, b0, b1):
    """dynamics.solve_linear for n = 2 (partial pivoting): (ok, x0, x1); on failure the
    right-hand side as far as the elimination got (as solve_linear leaves b)."""
    amax = abs(a00)
    p = 0
    if abs(a10) > amax:
        amax = abs(a10)
        p = 1
    if amax < 1e-14:
        return False, b0, b1
    if p == 1:
        a00, a01, a10, a11 = a10, a11, a00, a01
        b0, b1 = b1, b0
    f = a10 / a00
    if f != 0.0:
        a11 -= f * a01
        b1 -= f * b0
    if abs(a11) < 1e-14:
        return False, b0, b1
    b1 = b1 / a11
    b0 = (b0 - a01 * b1) / a00
    return True, b0, b1


@njit(cache=True)
def _solve3(a00, a01, a02, a10, a11, a12, a20, a21, a22, b0, b1, b2):
    """dynamics.solve_linear for n = 3 (partial pivoting), as _solve2."""
    amax = abs(a00)
    p = 0
    if abs(a10) > amax:
        amax = abs(a10)
        p = 1
    if abs(a20) > amax:
        amax = abs(a20)
        p = 2
    if amax < 1e-14:
        return False, b0, b1, b2
    if p == 1:
        a00, a01, a02, a10, a11, a12 = a10, a11, a12, a00, a01, a02
        b0, b1 = b1, b0
    elif p == 2:
        a00, a01, a02, a20, a21, a22 = a20, a21, a22, a00, a01, a02
        b0, b2 = b2, b0
    f = a10 / a00
    if f != 0.0:
        a11 -= f * a01
        a12 -= f * a02
        b1 -= f * b0
    f = a20 / a00
    if f != 0.0:
        a21 -= f * a01
        a22 -= f * a02
        b2 -= f * b0
    amax = abs(a11)
    p = 1
    if abs(a21) > amax:
        amax = abs(a21)
        p = 2
    if amax < 1e-14:
        return False, b0, b1, b2
    if p == 2:
        a11, a12, a21, a22 = a21, a22, a11, a12
        b1, b2 = b2, b1
    f = a21 / a11
    if f != 0.0:
        a22 -= f * a12
        b2 -= f * b1
    if abs(a22) < 1e-14:
        return False, b0, b1, b2
    b2 = b2 / a22
    b1 = (b1 - a12 * b2) / a11
    b0 = (b0 - a01 * b1 - a02 * b2) / a00
    return True, b0, b1, b2


@njit(cache=True)
def _gen_forces(KS, t, z):
    """dynamics.gen_forces from KS's P and C at time t: (Q0..Q3, torques 0..5)."""
    P0 = O_P
    s = int(KS[O_C + C_ST])
    o = 1 - s
    q0, q1, q2, q3, u0, u1, u2, u3 = z
    Q0 = Q1 = Q2 = Q3 = 0.0
    t0 = t1 = t2 = t3 = t4 = t5 = 0.0
    kafo_s = KS[P0 + P_KAFO + s]
    if KS[O_C + C_MODE] == MODE_ANKLE and kafo_s != 0.0:
        Q0 += -kafo_s * q0
    ko = P0 + P_K + 5 * o
    th2 = q1 - q2
    th2d = u1 - u2
    stop = 0.0
    if th2 < 0.0:  # one-sided knee extension stop, optionally engaging over a ramp angle
        eps = KS[P0 + P_STOPRAMP]
        if eps > 0.0 and th2 > -eps:
            stop = KS[P0 + P_STOPK] * th2 * th2 / (2.0 * eps) - KS[P0 + P_STOPC] * (
                -th2 / eps) * th2d
        elif eps > 0.0:
            stop = -KS[P0 + P_STOPK] * (th2 + 0.5 * eps) - KS[P0 + P_STOPC] * th2d
        else:
            stop = -KS[P0 + P_STOPK] * th2 - KS[P0 + P_STOPC] * th2d
        if stop < 0.0 and KS[P0 + P_STOPPUSHONLY] != 0.0:  # a contact pushes, never pulls
            stop = 0.0
    if KS[O_C + C_TYPE] == TYPE_A:
        tau_h = -KS[ko + 3] * q1
        tau_k = -KS[ko + 4] * (th2 - KS[P0 + P_KNEEREST])
        Q1 += tau_h + tau_k + stop
        Q2 -= tau_k + stop
        if KS[P0 + P_HIPBETWEEN] != 0.0:
            Q0 -= tau_h
            t1 = u1 - u0
        else:
            t1 = u1
        t0 = tau_h
        t2 = tau_k
        t3 = th2d
    else:
        tau_h = -KS[ko + 0] * q1
        tau_k = -KS[ko + 1] * th2
        th3 = q3 - q2
        fade = 1.0
        if KS[P0 + P_FADE] > 0.0:
            fade = 1.0 + th3 / KS[P0 + P_FADE]
            if fade < 0.0:
                fade = 0.0
            elif fade > 1.0:
                fade = 1.0
        push = KS[ko + 2] * KS[P0 + P_M0] * fade
        if KS[P0 + P_PUSHRISE] > 0.0:  # the push-off rises from the heel strike on
            rise = (t - KS[O_C + C_T0]) / KS[P0 + P_PUSHRISE]
            if rise < 1.0:
                push *= max(rise, 0.0)
        tau_a = -(push + KS[P0 + P_KAFO + o] * th3)
        Q1 += tau_h + tau_k + stop
        Q2 -= tau_k + stop
        Q3 += tau_a
        Q2 -= tau_a
        if KS[P0 + P_GASTRO] != 0.0:  # biarticular push-off flexing the back knee
            tau_g = KS[P0 + P_GASTRO] * push
            Q1 += tau_g
            Q2 -= tau_g
            tau_k = tau_k + tau_g
        if KS[P0 + P_HIPBETWEEN] != 0.0:
            Q0 -= tau_h
            t1 = u1 - u0
        else:
            t1 = u1
        t0 = tau_h
        t2 = tau_k
        t3 = th2d
        t4 = -push
        t5 = u3 - u2
    return Q0, Q1, Q2, Q3, t0, t1, t2, t3, t4, t5


@njit(cache=True)
def _accel(KS, t, z):
    """dynamics.accel at the state z (8-tuple) with the cached kinematics.

    Returns (status, qdd 0..3, lam 0..2, torques 0..5); status 0 ok, 1 singular multiplier
    system (qdd, lam as far as accel gets), 2 mass matrix not positive definite (accel
    returns before writing qdd and lam: qdd is the last one computed, lam is not written)."""
    _kin(KS, z)
    g = KS[O_P + P_G]
    h0 = h1 = h2 = h3 = 0.0
    m00 = m10 = m11 = m20 = m21 = m22 = m30 = m31 = m32 = m33 = 0.0
    # ---- mass_bias over the bodies in order (lower triangle, non-zero columns) ----
    h0, m00 = _mb1(KS, B_ST_SHANK, g, h0, m00)
    m00 += KS[O_BI + B_ST_SHANK]
    h0, m00 = _mb1(KS, B_ST_THIGH, g, h0, m00)
    m00 += KS[O_BI + B_ST_THIGH]
    if KS[O_BM + B_ST_FOOT] != 0.0 or KS[O_BI + B_ST_FOOT] != 0.0:
        h0, m00 = _mb1(KS, B_ST_FOOT, g, h0, m00)
        m00 += KS[O_BI + B_ST_FOOT]
    h0, m00 = _mb1(KS, B_UPPER, g, h0, m00)
    # other thigh: columns 0, 1
    o = O_KV + KW * B_O_THIGH
    m = KS[O_BM + B_O_THIGH]
    b0 = KS[o + 2]
    b1 = KS[o + 3]
    a0, a1, e0, e1 = KS[o + 4], KS[o + 5], KS[o + 8], KS[o + 9]
    h0 += m * (a0 * b0 + e0 * b1 + g * e0)
    m00 += m * (a0 * a0 + e0 * e0)
    h1 += m * (a1 * b0 + e1 * b1 + g * e1)
    m10 += m * (a1 * a0 + e1 * e0)
    m11 += m * (a1 * a1 + e1 * e1)
    m11 += KS[O_BI + B_O_THIGH]
    # other shank: columns 0, 1, 2
    o = O_KV + KW * B_O_SHANK
    m = KS[O_BM + B_O_SHANK]
    b0 = KS[o + 2]
    b1 = KS[o + 3]
    a0, a1, a2 = KS[o + 4], KS[o + 5], KS[o + 6]
    e0, e1, e2 = KS[o + 8], KS[o + 9], KS[o + 10]
    h0 += m * (a0 * b0 + e0 * b1 + g * e0)
    m00 += m * (a0 * a0 + e0 * e0)
    h1 += m * (a1 * b0 + e1 * b1 + g * e1)
    m10 += m * (a1 * a0 + e1 * e0)
    m11 += m * (a1 * a1 + e1 * e1)
    h2 += m * (a2 * b0 + e2 * b1 + g * e2)
    m20 += m * (a2 * a0 + e2 * e0)
    m21 += m * (a2 * a1 + e2 * e1)
    m22 += m * (a2 * a2 + e2 * e2)
    m22 += KS[O_BI + B_O_SHANK]
    # other foot: columns 0..3
    o = O_KV + KW * B_O_FOOT
    m = KS[O_BM + B_O_FOOT]
    b0 = KS[o + 2]
    b1 = KS[o + 3]
    a0, a1, a2, a3 = KS[o + 4], KS[o + 5], KS[o + 6], KS[o + 7]
    e0, e1, e2, e3 = KS[o + 8], KS[o + 9], KS[o + 10], KS[o + 11]
    h0 += m * (a0 * b0 + e0 * b1 + g * e0)
    m00 += m * (a0 * a0 + e0 * e0)
    h1 += m * (a1 * b0 + e1 * b1 + g * e1)
    m10 += m * (a1 * a0 + e1 * e0)
    m11 += m * (a1 * a1 + e1 * e1)
    h2 += m * (a2 * b0 + e2 * b1 + g * e2)
    m20 += m * (a2 * a0 + e2 * e0)
    m21 += m * (a2 * a1 + e2 * e1)
    m22 += m * (a2 * a2 + e2 * e2)
    h3 += m * (a3 * b0 + e3 * b1 + g * e3)
    m30 += m * (a3 * a0 + e3 * e0)
    m31 += m * (a3 * a1 + e3 * e1)
    m32 += m * (a3 * a2 + e3 * e2)
    m33 += m * (a3 * a3 + e3 * e3)
    m33 += KS[O_BI + B_O_FOOT]
    Q0, Q1, Q2, Q3, t0, t1, t2, t3, t4, t5 = _gen_forces(KS, t, z)
    alpha = KS[O_P + P_BAUM]
    # ---- constraint rows Jc (nc x 4) and right-hand sides rc ----
    c00 = c01 = c02 = c03 = c10 = c11 = c12 = c13 = c20 = c21 = c22 = c23 = 0.0
    rc0 = rc1 = rc2 = 0.0
    if KS[O_C + C_TYPE] == TYPE_A:
        nc = 1
        tau = KS[O_P + P_TAU]
        th0 = KS[O_C + C_A0]
        thd0 = KS[O_C + C_AD0]
        if tau <= 0.0:  # dynamics.ankle_reference
            th, thd, thdd = 0.0, 0.0, 0.0
        elif KS[O_AR] == t:  # the RK4 stages 2 and 3, 4 and the next step's first share t
            th, thd, thdd = KS[O_AR + 1], KS[O_AR + 2], KS[O_AR + 3]
        else:
            s = t - KS[O_C + C_T0]
            if s < 0.0:
                s = 0.0
            lm = 1.0 / tau
            ex = math.exp(-lm * s)
            tgt = KS[O_P + P_ANKLETARGET]
            th0 = th0 - tgt
            bb = thd0 + lm * th0
            th = tgt + (th0 + bb * s) * ex
            thd = (bb - lm * (th0 + bb * s)) * ex
            thdd = (-2.0 * lm * bb + lm * lm * (th0 + bb * s)) * ex
            KS[O_AR] = t
            KS[O_AR + 1] = th
            KS[O_AR + 2] = thd
            KS[O_AR + 3] = thdd
        if tau <= 0.0:
            th = th0
        c02 = -1.0
        c03 = 1.0
        err = z[3] - z[2] - th
        errd = z[7] - z[6] - thd
        rc0 = thdd - 2.0 * alpha * errd - alpha * alpha * err
    else:
        nc = 3 if KS[O_C + C_BFLAT] != 0.0 else 2
        o = O_KV + KW * PT_O_TOE
        c00, c01, c02, c03 = KS[o + 4], KS[o + 5], KS[o + 6], KS[o + 7]
        c10, c11, c12, c13 = KS[o + 8], KS[o + 9], KS[o + 10], KS[o + 11]
        v = _dot4(c00, c01, c02, c03, z[4], z[5], z[6], z[7])
        rc0 = -KS[o + 2] - 2.0 * alpha * v - alpha * alpha * (KS[o] - KS[O_C + C_TX])
        v = _dot4(c10, c11, c12, c13, z[4], z[5], z[6], z[7])
        rc1 = -KS[o + 3] - 2.0 * alpha * v - alpha * alpha * (KS[o + 1] - KS[O_C + C_TY])
        if nc == 3:
            c23 = 1.0
            rc2 = -2.0 * alpha * z[7] - alpha * alpha * z[3]
    # ---- Cholesky factor of M (the loops of dynamics.accel, unrolled) ----
    q = O_QDD
    fail = (2.0, KS[q], KS[q + 1], KS[q + 2], KS[q + 3], 0.0, 0.0, 0.0, t0, t1, t2, t3, t4, t5)
    if m00 <= 1e-14:
        return fail
    L00 = math.sqrt(m00)
    L10 = m10 / L00
    acc = m11 - L10 * L10
    if acc <= 1e-14:
        return fail
    L11 = math.sqrt(acc)
    L20 = m20 / L00
    L21 = (m21 - L20 * L10) / L11
    acc = m22 - L20 * L20 - L21 * L21
    if acc <= 1e-14:
        return fail
    L22 = math.sqrt(acc)
    L30 = m30 / L00
    L31 = (m31 - L30 * L10) / L11
    L32 = (m32 - L30 * L20 - L31 * L21) / L22
    acc = m33 - L30 * L30 - L31 * L31 - L32 * L32
    if acc <= 1e-14:
        return fail
    L33 = math.sqrt(acc)
    L = (L00, L10, L11, L20, L21, L22, L30, L31, L32, L33)
    x0, x1, x2, x3 = _cs(L, Q0 - h0, Q1 - h1, Q2 - h2, Q3 - h3)
    y00, y01, y02, y03 = _cs(L, c00, c01, c02, c03)
    # ---- Schur complement: (Jc M^-1 Jc^T) lam = rc - Jc x0, qdd = x0 + M^-1 Jc^T lam ----
    s00 = _dot4(c00, c01, c02, c03, y00, y01, y02, y03)
    sb0 = _res4(rc0, c00, c01, c02, c03, x0, x1, x2, x3)
    sb1 = sb2 = 0.0
    y10 = y11 = y12 = y13 = y20 = y21 = y22 = y23 = 0.0
    if nc == 1:
        ok = not abs(s00) < 1e-14
        if ok:
            sb0 = sb0 / s00
        d0 = x0 + y00 * sb0
        d1 = x1 + y01 * sb0
        d2 = x2 + y02 * sb0
        d3 = x3 + y03 * sb0
    else:
        y10, y11, y12, y13 = _cs(L, c10, c11, c12, c13)
        s01 = _dot4(c00, c01, c02, c03, y10, y11, y12, y13)
        s10 = _dot4(c10, c11, c12, c13, y00, y01, y02, y03)
        s11 = _dot4(c10, c11, c12, c13, y10, y11, y12, y13)
        sb1 = _res4(rc1, c10, c11, c12, c13, x0, x1, x2, x3)
        if nc == 2:
            ok, sb0, sb1 = _solve2(s00, s01, s10, s11, sb0, sb1)
            d0 = x0 + y00 * sb0 + y10 * sb1
            d1 = x1 + y01 * sb0 + y11 * sb1
            d2 = x2 + y02 * sb0 + y12 * sb1
            d3 = x3 + y03 * sb0 + y13 * sb1
        else:
            y20, y21, y22, y23 = _cs(L, c20, c21, c22, c23)
            s02 = _dot4(c00, c01, c02, c03, y20, y21, y22, y23)
            s12 = _dot4(c10, c11, c12, c13, y20, y21, y22, y23)
            s20 = _dot4(c20, c21, c22, c23, y00, y01, y02, y03)
            s21 = _dot4(c20, c21, c22, c23, y10, y11, y12, y13)
            s22 = _dot4(c20, c21, c22, c23, y20, y21, y22, y23)
            sb2 = _res4(rc2, c20, c21, c22, c23, x0, x1, x2, x3)
            ok, sb0, sb1, sb2 = _solve3(s00, s01, s02, s10, s11, s12, s20, s21, s22, sb0, sb1,
                                        sb2)
            d0 = x0 + y00 * sb0 + y10 * sb1 + y20 * sb2
            d1 = x1 + y01 * sb0 + y11 * sb1 + y21 * sb2
            d2 = x2 + y02 * sb0 + y12 * sb1 + y22 * sb2
            d3 = x3 + y03 * sb0 + y13 * sb1 + y23 * sb2
    KS[q] = d0
    KS[q + 1] = d1
    KS[q + 2] = d2
    KS[q + 3] = d3
    return (0.0 if ok else 1.0, d0, d1, d2, d3, sb0, sb1, sb2, t0, t1, t2, t3, t4, t5)


@njit(cache=True)
def _deriv(KS, t, y, dy, lam, torques):
    """State derivative dy, multipliers lam, torques at the state y (arrays). False if
    singular (as kernel._deriv of dynamics.accel: lam untouched if M is not definite)."""
    r = _accel(KS, t, _tup(y))
    for i in range(NQ):
        dy[i] = y[NQ + i]
        dy[NQ + i] = r[1 + i]
    if r[0] != 2.0:
        lam[0] = r[5]
        lam[1] = r[6]
        lam[2] = r[7]
    for i in range(6):
        torques[i] = r[8 + i]
    return r[0] == 0.0


@njit(inline="always")
def _stage(y, h, k):
    return (y[0] + h * k[0], y[1] + h * k[1], y[2] + h * k[2], y[3] + h * k[3],
            y[4] + h * k[4], y[5] + h * k[5], y[6] + h * k[6], y[7] + h * k[7])


@njit(inline="always")
def _dstate(z, r):
    return (z[4], z[5], z[6], z[7], r[1], r[2], r[3], r[4])


@njit(cache=True)
def _rk4(KS, t, y, k1, h, out):
    """One classical RK4 step from y with the first stage k1 (arrays) into out."""
    yv = _tup(y)
    a = _tup(k1)
    z = _stage(yv, 0.5 * h, a)
    r = _accel(KS, t + 0.5 * h, z)
    ok = r[0] == 0.0
    b = _dstate(z, r)
    z = _stage(yv, 0.5 * h, b)
    r = _accel(KS, t + 0.5 * h, z)
    ok &= r[0] == 0.0
    c = _dstate(z, r)
    z = _stage(yv, h, c)
    r = _accel(KS, t + h, z)
    ok &= r[0] == 0.0
    d = _dstate(z, r)
    h6 = h / 6.0
    for i in range(2 * NQ):
        out[i] = yv[i] + h6 * (a[i] + 2.0 * b[i] + 2.0 * c[i] + d[i])
    return ok


@njit(cache=True)
def _events(KS, y, lam1, lam2):
    """Event functions (g0, g1, g2) (an event where g crosses from > 0 to <= 0) and aux
    values: aux0 = HS guard (1 armed), aux1 = heel height (A) for the armed crossing."""
    g0 = g1 = g2 = 1.0
    aux0 = 0.0
    aux1 = 1.0
    q0 = y[0]
    tha = KS[O_C + C_THA]
    mode = KS[O_C + C_MODE]
    if KS[O_C + C_TYPE] == TYPE_A:
        _kin(KS, _tup(y))
        # the swing ankle past the stance ankle (after mid-swing), or past the hip
        guard = PT_HIP if KS[O_P + P_HSGUARDHIP] != 0.0 else PT_ST_ANKLE
        armed = KS[O_KV + KW * PT_O_ANKLE] > KS[O_KV + KW * guard]
        if KS[O_P + P_HEELROCKER] != 0.0:
            height = KS[O_KV + KW * PT_O_HEEL + 1]
        else:
            height = KS[O_KV + KW * PT_O_ANKLE + 1] - KS[O_P + P_H]
        aux1 = height
        if armed:
            aux0 = 1.0
            g0 = height
        if mode == MODE_HEEL:
            g1 = q0 + tha
        elif mode == MODE_TOE:
            g1 = -(q0 + tha)
        elif KS[O_P + P_HEELOFF] != 0.0:
            # the flat stance foot's heel unloads: heel off (ModelOptions.stance_heel_off).
            # Reads the accelerations of the last _accel, which the callers evaluate at y
            q = O_QDD
            g1 = _heel_force(KS, y, KS[q], KS[q + 1], KS[q + 2], KS[q + 3])[2]
    else:
        d = KS[O_P + P_LHEEL] + KS[O_P + P_LTOE]
        if KS[O_C + C_BFLAT] != 0.0:
            f_heel = -lam2 / d
            g0 = lam1 + f_heel
            g1 = f_heel  # back heel unloads: heel off
        else:
            g0 = lam1
            g1 = -y[3]  # back heel comes down again: heel contact
        if mode == MODE_HEEL:
            g2 = q0 + tha
        elif mode == MODE_TOE:
            g2 = -(q0 + tha)
    return g0, g1, g2, aux0, aux1


@njit(cache=True)
def _heel_force(KS, y, qdd0, qdd1, qdd2, qdd3):
    """dynamics.stance_heel_force with the cached kinematics: (N, F_x, N_heel) under the flat
    stance foot of single stance (its derivation there)."""
    _kin(KS, _tup(y))
    g = KS[O_P + P_G]
    N = 0.0
    Fx = 0.0
    for b in range(NB):
        m = KS[O_BM + b]
        if m == 0.0:
            continue
        o = O_KV + KW * b
        ay = KS[o + 3]
        ax = KS[o + 2]
        ay += KS[o + 8] * qdd0
        ax += KS[o + 4] * qdd0
        ay += KS[o + 9] * qdd1
        ax += KS[o + 5] * qdd1
        ay += KS[o + 10] * qdd2
        ax += KS[o + 6] * qdd2
        ay += KS[o + 11] * qdd3
        ax += KS[o + 7] * qdd3
        N += m * (ay + g)
        Fx += m * ax
    N += KS[O_P + P_M3] * g
    lh = KS[O_P + P_LHEEL]
    lt = KS[O_P + P_LTOE]
    moment = lt * N + KS[O_P + P_H] * Fx - 0.5 * (lt - lh) * KS[O_P + P_M3] * g
    moment += KS[O_P + P_KAFO + int(KS[O_C + C_ST])] * y[0]
    return N, Fx, moment / (lh + lt)


@njit(cache=True)
def _vertical_support(KS, y, qdd0, qdd1, qdd2, qdd3, lam1, lam2):
    """Vertical ground force under the stance/front foot (N), by the vertical momentum
    balance of the whole body minus the back-toe/heel force (phase B)."""
    _kin(KS, _tup(y))
    g = KS[O_P + P_G]
    total = 0.0
    for b in range(NB):
        m = KS[O_BM + b]
        if m == 0.0:
            continue
        o = O_KV + KW * b + 8
        ay = KS[o - 5]
        ay += KS[o] * qdd0
        ay += KS[o + 1] * qdd1
        ay += KS[o + 2] * qdd2
        ay += KS[o + 3] * qdd3
        total += m * (ay + g)
    if KS[O_C + C_MODE] == MODE_ANKLE:
        total += KS[O_P + P_M3] * g  # the fixed flat foot's weight
    if KS[O_C + C_TYPE] == TYPE_B:
        back = lam1
        if KS[O_C + C_BFLAT] != 0.0:
            back += -lam2 / (KS[O_P + P_LHEEL] + KS[O_P + P_LTOE])
        total -= back
    return total


@njit(cache=True, inline="always")
def _record(rec_t, rec_th, rec_thd, rec_hip, rec_phase, rec_f, n, t, th, thd, hip_x, hip_y,
            phase, f_front, f_back):
    """Write record ``n``: time, the six joint angles and rates, hip position, phase index and
    the two vertical ground forces."""
    rec_t[n] = t
    for i in range(6):
        rec_th[n, i] = th[i]
        rec_thd[n, i] = thd[i]
    rec_hip[n, 0] = hip_x
    rec_hip[n, 1] = hip_y
    rec_phase[n] = phase
    rec_f[n, 0] = f_front
    rec_f[n, 1] = f_back


@njit(cache=True)
def run_cycle(P, th0, thd0, start_side, rec_t, rec_th, rec_thd, rec_hip, rec_phase, rec_f, res):
    """One gait cycle from the reduced initial state (seed-order angles/rates, rad).

    ``start_side`` (0 left, 1 right) is the leg whose toe-off starts the cycle. Records every
    accepted step while there is room in the rec_* arrays (pass length-0 arrays for none).
    Fills ``res`` (R_* layout)."""
    for i in range(NRES):
        res[i] = 0.0
    for i in range(5):
        res[R_T + i] = np.nan
    res[R_TFF] = np.nan
    res[R_TFF + 1] = np.nan
    for i in range(R_HS_STANCE_PITCH, NRES):
        res[i] = np.nan
    res[R_MINCLEAR] = 1e9
    res[R_MINFRONT] = 1e9
    res[R_STEPFRONTMIN] = 1e9
    res[R_STEPFRONTMIN + 1] = 1e9
    res[R_PHASE] = -1.0
    nrec_max = rec_t.shape[0]
    nrec = 0
    dt = P[P_DT]
    maxT = P[P_MAXT]
    maxleg = P[P_MAXLEG]
    legL = P[P_L1] + P[P_L2]
    plastic = P[P_PLASTIC] != 0.0
    sw = int(start_side)
    fr = 1 - sw
    T = make_tables()
    KS = np.zeros(NKS)
    C = np.zeros(NC)
    y = np.zeros(2 * NQ)
    # ---- initial phase A: front leg flat-footed stance, start leg swings ----
    C[C_TYPE] = TYPE_A
    C[C_ST] = fr
    C[C_MODE] = MODE_ANKLE
    C[C_THK] = th0[3 * fr + 1]
    y[0] = th0[3 * fr] - th0[3 * fr + 1]
    y[NQ] = thd0[3 * fr] - thd0[3 * fr + 1]
    y[1] = th0[3 * sw]
    y[2] = th0[3 * sw] - th0[3 * sw + 1]
    y[3] = y[2] + th0[3 * sw + 2]
    y[NQ + 1] = thd0[3 * sw]
    y[NQ + 2] = thd0[3 * sw] - thd0[3 * sw + 1]
    y[NQ + 3] = y[NQ + 2] + thd0[3 * sw + 2]
    # hip at x = 0: stance ankle at L2 sin(q0) + L1 sin(q0 + thk)
    C[C_PX] = P[P_L2] * math.sin(y[0]) + P[P_L1] * math.sin(y[0] + C[C_THK])
    C[C_PY] = P[P_H]
    C[C_A0] = th0[3 * sw + 2]
    C[C_AD0] = thd0[3 * sw + 2]
    C[C_T0] = 0.0
    if P[P_TAU] <= 0.0:  # seed: neutral swing ankle from toe-off on (a jump)
        C[C_A0] = 0.0
        C[C_AD0] = 0.0
        y[3] = y[2]
        y[NQ + 3] = y[NQ + 2]
    _build(P, C, T, KS)
    pos = np.empty(2)
    vel = np.empty(2)
    pos2 = np.empty(2)
    vel2 = np.empty(2)
    pos[0], pos[1], vel[0], vel[1] = _ppv(KS, PT_O_TOE, y)
    if P[P_TAU] > 0.0 and abs(pos[1]) > 1e-3:
        res[R_REASON] = 1.0
        return
    res[R_T] = 0.0
    pos[0], pos[1], vel[0], vel[1] = _ppv(KS, PT_HIP, y)
    hip_x0 = pos[0]
    t = 0.0
    k1 = np.empty(2 * NQ)
    lam = np.empty(3)
    tq = np.empty(6)
    ynew = np.empty(2 * NQ)
    ytry = np.empty(2 * NQ)
    g_old = np.empty(3)
    g_new = np.empty(3)
    g_try = np.empty(3)
    aux = np.empty(2)
    aux_new = np.empty(2)
    lam_try = np.empty(3)
    th = np.empty(6)
    thd = np.empty(6)
    th_b = np.empty(6)
    thd_b = np.empty(6)
    q8 = np.empty(8)
    qd8 = np.empty(8)
    qd8n = np.empty(8)
    qdd = np.empty(NQ)
    kd = np.empty(2 * NQ)
    kfsal = np.empty(2 * NQ)
    lam_fsal = np.empty(3)
    tq_fsal = np.empty(6)
    maxknee0 = 0.0
    maxknee1 = 0.0
    k = 0
    while k < 4:
        res[R_PHASE] = k
        t_start = t
        if not _deriv(KS, t, y, k1, lam, tq):
            res[R_REASON] = 6.0
            return
        g_old[0], g_old[1], g_old[2], aux[0], aux[1] = _events(KS, y, lam[1], lam[2])
        phase_done = False
        step_side = -1
        while not phase_done:
            # ---- record / diagnostics at the current state ----
            joint_state(C, y[:NQ], y[NQ:], th, thd)
            if th[1] > maxknee0:
                maxknee0 = th[1]
            if th[4] > maxknee1:
                maxknee1 = th[4]
            for i in range(NQ):
                qdd[i] = k1[NQ + i]
            fsup = 0.0
            if C[C_TYPE] == TYPE_B or nrec < nrec_max:
                fsup = _vertical_support(KS, y, qdd[0], qdd[1], qdd[2], qdd[3], lam[1], lam[2])
            if C[C_TYPE] == TYPE_B and t > t_start + 1e-3:
                if fsup < res[R_MINFRONT]:
                    res[R_MINFRONT] = fsup
                j = (k - 1) // 2
                if fsup < res[R_STEPFRONTMIN + j]:
                    res[R_STEPFRONTMIN + j] = fsup
            if C[C_TYPE] == TYPE_A and t > t_start + 0.05:
                pos[0], pos[1], vel[0], vel[1] = _ppv(KS, PT_O_TOE, y)
                clear = min(pos[1], aux[1])
                if clear < res[R_MINCLEAR]:
                    res[R_MINCLEAR] = clear
            if nrec < nrec_max:
                pos[0], pos[1], vel[0], vel[1] = _ppv(KS, PT_HIP, y)
                _record(rec_t, rec_th, rec_thd, rec_hip, rec_phase, rec_f, nrec, t, th, thd,
                        pos[0] - hip_x0, pos[1], k, fsup,
                        lam[1] if C[C_TYPE] == TYPE_B else 0.0)
                nrec += 1
            # ---- work / impulse of the muscle torques (rectangle rule) ----
            for j in range(3):
                p = tq[2 * j] * tq[2 * j + 1]
                if p > 0.0:
                    res[R_WORK] += p * dt
                res[R_IMPULSE] += abs(tq[2 * j]) * dt
            # ---- failure checks ----
            if t - t_start > maxT:
                res[R_REASON] = 3.0
                res[R_NREC] = nrec
                return
            if abs(y[0] + 0.5 * C[C_THK]) > maxleg:
                res[R_REASON] = 2.0
                res[R_NREC] = nrec
                return
            pos[0], pos[1], vel[0], vel[1] = _ppv(KS, PT_HIP, y)
            if pos[1] - C[C_PY] < 0.5 * legL:
                res[R_REASON] = 7.0
                res[R_NREC] = nrec
                return
            if C[C_TYPE] == TYPE_B:
                if C[C_BFLAT] == 0.0 and y[3] > 0.02:
                    res[R_REASON] = 4.0
                    res[R_NREC] = nrec
                    return
                if y[1] - y[2] < -0.35:
                    res[R_REASON] = 5.0
                    res[R_NREC] = nrec
                    return
            # ---- one step ----
            ok = _rk4(KS, t, y, k1, dt, ynew)
            if ok:
                ok = _deriv(KS, t + dt, ynew, kfsal, lam_try, tq_fsal)
                for i in range(3):
                    lam_fsal[i] = lam_try[i]
            if not ok:
                res[R_REASON] = 6.0
                res[R_NREC] = nrec
                return
            g_new[0], g_new[1], g_new[2], aux_new[0], aux_new[1] = _events(KS, ynew, lam_try[1],
                                                                          lam_try[2])
            # which event fires first in this step
            heel_off_armed = (P[P_HEELOFF] != 0.0 and C[C_TYPE] == TYPE_A
                              and C[C_MODE] == MODE_ANKLE)
            ev = -1
            h_ev = dt
            for e in range(3):
                if e == 0 and C[C_TYPE] == TYPE_A:
                    # heel strike: the lowest sole point crosses the ground downwards while the
                    # swing ankle is ahead of the stance ankle (penetration before that, a
                    # scuff, is reported as negative clearance, not as a strike)
                    fired = aux[1] > 0.0 and aux_new[1] <= 0.0 and aux_new[0] == 1.0
                else:
                    fired = g_old[e] > 0.0 and g_new[e] <= 0.0
                if not fired:
                    continue
                if True:
                    # regula falsi (Illinois) on the step length
                    a_h = 0.0
                    b_h = dt
                    ga = g_old[e]
                    gb = g_new[e]
                    if e == 0 and C[C_TYPE] == TYPE_A:
                        ga = aux[1]
                        gb = aux_new[1]
                    side = 0
                    h_e = dt
                    for _it in range(40):
                        hm = b_h - gb * (b_h - a_h) / (gb - ga) if gb != ga else 0.5 * (a_h + b_h)
                        if not (a_h < hm < b_h):
                            hm = 0.5 * (a_h + b_h)
                        _rk4(KS, t, y, k1, hm, ytry)
                        if C[C_TYPE] == TYPE_B or (e == 1 and heel_off_armed):
                            # the type-A events need no multipliers; the heel-off's heel
                            # force needs the accelerations
                            _deriv(KS, t + hm, ytry, kd, lam_try, tq)
                        (g_try[0], g_try[1], g_try[2], aux_new[0],
                         aux_new[1]) = _events(KS, ytry, lam_try[1], lam_try[2])
                        gm = aux_new[1] if (e == 0 and C[C_TYPE] == TYPE_A) else g_try[e]
                        if gm > 0.0:
                            a_h = hm
                            ga = gm
                            if side == -1:
                                gb *= 0.5
                            side = -1
                        else:
                            b_h = hm
                            gb = gm
                            if side == 1:
                                ga *= 0.5
                            side = 1
                        h_e = b_h
                        if b_h - a_h < 1e-9:
                            break
                if h_e < h_ev or ev < 0:
                    h_ev = h_e
                    ev = e
            if ev < 0:
                t += dt
                for i in range(2 * NQ):
                    y[i] = ynew[i]
                    k1[i] = kfsal[i]
                for i in range(3):
                    lam[i] = lam_fsal[i]
                for i in range(6):
                    tq[i] = tq_fsal[i]
                for e in range(3):
                    g_old[e] = g_new[e]
                aux[0] = aux_new[0]
                aux[1] = aux_new[1]
                continue
            # ---- advance to the event ----
            _rk4(KS, t, y, k1, h_ev, ytry)
            t += h_ev
            for i in range(2 * NQ):
                y[i] = ytry[i]
            _deriv(KS, t, y, k1, lam, tq)
            joint_state(C, y[:NQ], y[NQ:], th_b, thd_b)
            pos[0], pos[1], vel[0], vel[1] = _ppv(KS, PT_HIP, y)
            reduced_to_full(C, y[:NQ], y[NQ:], pos, vel, q8, qd8)
            s = int(C[C_ST])
            o = 1 - s
            if C[C_TYPE] == TYPE_A and ev == 0:
                # ---- heel strike of the swing leg o ----
                if C[C_MODE] != MODE_ANKLE and not (P[P_HEELOFF] != 0.0
                                                    and C[C_MODE] == MODE_TOE):
                    res[R_REASON] = 8.0
                    res[R_NREC] = nrec
                    return
                step_side = o  # its step length is measured after the map (below)
                pos2[0], pos2[1], vel2[0], vel2[1] = _ppv(KS, PT_O_HEEL, y)
                res[R_HS_HEEL_PRE + o] = pos2[1]
                # the other (stance) leg's shank pitch as its IMU would read it at this impact
                # (angles are continuous across the impact): the inverse mode's contralateral
                # pitch constraint (app.model.inverse)
                res[R_HS_STANCE_PITCH + o] = th_b[3 * s + 1] - th_b[3 * s]
                res[R_HS_SWING_PITCH + o] = th_b[3 * o + 1] - th_b[3 * o]
                res[R_HS_SWING_RATE_PRE + o] = thd_b[3 * o + 1] - thd_b[3 * o]
                Cn = np.zeros(NC)
                Cn[C_TYPE] = TYPE_B
                Cn[C_ST] = o
                Cn[C_BFLAT] = 1.0
                afo_dv = 0.0
                if P[P_HEELROCKER] != 0.0:
                    # first contact: heel if the toe is up, else the toe (foot rolls to flat)
                    Cn[C_MODE] = MODE_HEEL if y[3] >= 0.0 else MODE_TOE
                else:
                    Cn[C_MODE] = MODE_ANKLE
                    # AFO spring energy the flat foot creates: the ankle goes from its swing
                    # angle psi - phi_S to -phi_S
                    th3_swing = q8[2 + 3 * o + 2] - q8[2 + 3 * o + 1]
                    th3_flat = -q8[2 + 3 * o + 1]
                    afo_dv = 0.5 * P[P_KAFO + o] * (th3_flat * th3_flat - th3_swing * th3_swing)
                    q8[2 + 3 * o + 2] = 0.0  # seed: the front foot is flat (pitch reset)
                # the back heel is a one-sided contact: keep it down only if the impact
                # would drive it into the ground. A back foot already on its toe (heel off in
                # the single stance, its pitch from the locked ankle) starts heel up.
                Cn[C_BFLAT] = 0.0
                full_impact(P, q8, qd8, Cn, plastic, qd8n)
                if qd8n[2 + 3 * s + 2] > 0.0 and q8[2 + 3 * s + 2] == 0.0:
                    Cn[C_BFLAT] = 1.0
                    full_impact(P, q8, qd8, Cn, plastic, qd8n)
                if P[P_AFOLANDING] != 0.0 and Cn[C_MODE] == MODE_ANKLE and afo_dv != 0.0:
                    # energy-balanced landing: the kinetic energy pays the AFO's spring energy
                    # (one scale factor keeps the homogeneous contact constraints)
                    T_strike = full_kinetic_energy(P, q8, qd8n)
                    if T_strike <= afo_dv:
                        res[R_REASON] = 10.0
                        res[R_NREC] = nrec
                        return
                    scale = math.sqrt(1.0 - afo_dv / T_strike)
                    for i in range(8):
                        qd8n[i] *= scale
                full_to_reduced(P, Cn, q8, qd8n, y[:NQ], y[NQ:])
                for i in range(NC):
                    C[i] = Cn[i]
                C[C_T0] = t  # the double stance's start (P_PUSHRISE)
                joint_state(C, y[:NQ], y[NQ:], th, thd)
                res[R_HS_SWING_RATE_POST + o] = thd[3 * o + 1] - thd[3 * o]
                k += 1
                res[R_T + k] = t
                phase_done = True
            elif ev == 1 and C[C_TYPE] == TYPE_B and C[C_BFLAT] != 0.0:
                # ---- back heel off: the back foot starts to roll over the toe ----
                C[C_BFLAT] = 0.0
            elif ev == 1 and C[C_TYPE] == TYPE_B:
                # ---- back heel down again: plastic heel contact, foot flat ----
                Cn = np.zeros(NC)
                for i in range(NC):
                    Cn[i] = C[i]
                Cn[C_BFLAT] = 1.0
                q8[2 + 3 * o + 2] = 0.0
                full_impact(P, q8, qd8, Cn, plastic, qd8n)
                full_to_reduced(P, Cn, q8, qd8n, y[:NQ], y[NQ:])
                for i in range(NC):
                    C[i] = Cn[i]
            elif ev == 1 and C[C_TYPE] == TYPE_A and C[C_MODE] == MODE_ANKLE:
                # ---- heel off of the flat stance foot (ModelOptions.stance_heel_off) ----
                # the leg goes on over the stance toe, the ankle locked at its heel-off angle
                # (C_THA = -phi_S, the foot still flat). The foot is at rest, but locking the
                # ankle is a new constraint that the shank's rate about it violates: the foot
                # must take the shank's rate. The rates are mapped as a plastic lock
                # (momentum projection, whatever P_PLASTIC says): only the light foot is
                # jerked into motion (the pilot at 6.9 N m/deg: 24.1 -> 23.1 J of kinetic
                # energy at the option's searched gait). The continuity map would weigh the
                # foot's rate like the trunk's and take a third of it (-> 15.6 J). A mapped
                # foot that would not rise (its pitch rate, the shank's, >= 0: the shank
                # rotating backwards) stays flat: its heel would go into the ground at once
                Cn = np.zeros(NC)
                for i in range(NC):
                    Cn[i] = C[i]
                Cn[C_MODE] = MODE_TOE
                full_impact(P, q8, qd8, Cn, True, qd8n)
                if qd8n[2 + 3 * s + 2] < 0.0:
                    full_to_reduced(P, Cn, q8, qd8n, y[:NQ], y[NQ:])
                    for i in range(NC):
                        C[i] = Cn[i]
            elif (ev == 1 and C[C_TYPE] == TYPE_A) or (ev == 2 and C[C_TYPE] == TYPE_B):
                # ---- foot flat of the stance/front leg: plastic forefoot contact ----
                Cn = np.zeros(NC)
                for i in range(NC):
                    Cn[i] = C[i]
                Cn[C_MODE] = MODE_ANKLE
                q8[2 + 3 * s + 2] = 0.0
                full_impact(P, q8, qd8, Cn, plastic, qd8n)
                full_to_reduced(P, Cn, q8, qd8n, y[:NQ], y[NQ:])
                for i in range(NC):
                    C[i] = Cn[i]
                if C[C_TYPE] == TYPE_B:
                    res[R_TFF + (k - 1) // 2] = t
            else:
                # ---- toe-off of the back leg (phase B, ev 0) ----
                res[R_TO_PITCH + o] = th_b[3 * o + 1] - th_b[3 * o]
                res[R_TO_RATE + o] = thd_b[3 * o + 1] - thd_b[3 * o]
                C[C_TYPE] = TYPE_A
                C[C_BFLAT] = 0.0
                C[C_A0] = y[3] - y[2]
                C[C_AD0] = y[NQ + 3] - y[NQ + 2]
                C[C_T0] = t
                if P[P_TAU] <= 0.0:
                    C[C_A0] = 0.0
                    C[C_AD0] = 0.0
                k += 1
                res[R_T + k] = t
                if k == 4:
                    for i in range(6):
                        res[R_TH_END + i] = th_b[i]
                        res[R_THD_END + i] = thd_b[i]
                    pos[0], pos[1], vel[0], vel[1] = _ppv(KS, PT_HIP, y)
                    res[R_HIPDX] = pos[0] - hip_x0
                    if nrec < nrec_max and nrec > 0 and t > rec_t[nrec - 1]:
                        # the trajectory ends at the cycle's end, t4 itself (its state is
                        # the end state; the ground forces are held from the last step)
                        _record(rec_t, rec_th, rec_thd, rec_hip, rec_phase, rec_f, nrec, t,
                                th_b, thd_b, pos[0] - hip_x0, pos[1], rec_phase[nrec - 1],
                                rec_f[nrec - 1, 0], rec_f[nrec - 1, 1])
                        nrec += 1
                    res[R_STATUS] = 1.0
                    res[R_MAXKNEE] = maxknee0
                    res[R_MAXKNEE + 1] = maxknee1
                    res[R_NREC] = nrec
                    if res[R_MINFRONT] > 1e8:
                        res[R_MINFRONT] = np.nan
                    return
                if P[P_TAU] <= 0.0:
                    y[3] = y[2]
                    y[NQ + 3] = y[NQ + 2]
                phase_done = True
            _build(P, C, T, KS)
            if step_side >= 0:
                # step length: heel to heel of the two feet as they lie after the strike (the
                # struck foot laid flat, now the front foot of double stance). Derivation note:
                # before 2026-12-24 it was read before the map, where the tilted swing foot's
                # heel sits ~0.03 m ahead of (and below) the flat foot's, so the two steps
                # summed to more than the stride (docs/model.md, "Events and transitions").
                pos2[0], pos2[1], vel2[0], vel2[1] = _ppv(KS, PT_ST_HEEL, y)
                pos[0], pos[1], vel[0], vel[1] = _ppv(KS, PT_O_HEEL, y)
                if y[3] != 0.0:
                    # the back foot is on its toe (heel off in the single stance): its
                    # footprint's heel is a foot length behind the toe
                    pos[0], pos[1], vel[0], vel[1] = _ppv(KS, PT_O_TOE, y)
                    pos[0] -= P[P_LHEEL] + P[P_LTOE]
                res[R_SL + step_side] = pos2[0] - pos[0]
                step_side = -1
            if not _deriv(KS, t, y, k1, lam, tq):
                res[R_REASON] = 6.0
                res[R_NREC] = nrec
                return
            g_old[0], g_old[1], g_old[2], aux[0], aux[1] = _events(KS, y, lam[1], lam[2])
            joint_state(C, y[:NQ], y[NQ:], th, thd)
            for i in range(6):
                d1 = abs(th[i] - th_b[i])
                d2 = abs(thd[i] - thd_b[i])
                if d1 > res[R_RESID_TH]:
                    res[R_RESID_TH] = d1
                if d2 > res[R_RESID_THD]:
                    res[R_RESID_THD] = d2
    res[R_NREC] = nrec


BATCH_STRIPES = 256
"""The parallel batch deals the states to the threads in this many interleaved stripes (state
i in stripe i mod 256), so neighbouring grid states, which cost alike, are spread over the
threads (prange hands each thread a contiguous block of stripes)."""

SERIAL_MAX = 1
"""Batches of up to this many states run on the calling thread alone."""

SHARED_MAX = 2048
"""Batches of up to this many states (above SERIAL_MAX) are shared out by Python threads, one
state at a time, each thread taking the next state when it finishes one (``_run_shared``):
the numba parallel region (``_run_parallel``, OpenMP) splits a batch into equal blocks up
front and its idle threads spin, which on this shared 2-core machine cost more than it
gained for small batches (measured at load 8-17: a one-state batch 28 ms through the
parallel region against 0.7 ms serially; the fast search's 16-state CMA-ES generations
6.7-7.7 s wall in parallel against 3.6-5.3 s serially). The threads wait without spinning and
deal the states out as they go, so unequal cycles and a descheduled thread cost little.
Larger batches (the grid's chunks) keep the parallel region."""


@njit(cache=True, nogil=True)
def _run_serial(P, TH, THD, start_side, RES):
    rt = np.empty(0)
    rth = np.empty((0, 6))
    rthd = np.empty((0, 6))
    rhip = np.empty((0, 2))
    rph = np.empty(0, np.int64)
    rf = np.empty((0, 2))
    for i in range(TH.shape[0]):
        run_cycle(P, TH[i], THD[i], start_side, rt, rth, rthd, rhip, rph, rf, RES[i])


@njit(cache=True, parallel=True)
def _run_parallel(P, TH, THD, start_side, RES):
    n = TH.shape[0]
    ns = min(n, BATCH_STRIPES)
    for s in prange(ns):
        rt = np.empty(0)
        rth = np.empty((0, 6))
        rthd = np.empty((0, 6))
        rhip = np.empty((0, 2))
        rph = np.empty(0, np.int64)
        rf = np.empty((0, 2))
        for i in range(s, n, ns):
            run_cycle(P, TH[i], THD[i], start_side, rt, rth, rthd, rhip, rph, rf, RES[i])


class _SharedBatch:
    """One batch shared out state by state. Whoever calls ``work`` takes the next state not
    yet taken (next() on the counter is atomic under the GIL), runs it through the compiled
    serial loop (GIL released) into a row of its own and copies it to RES unless another
    thread was first. The calling thread, when none is left to take, runs the states still
    out with a helper itself rather than wait longer than a state takes (``finish``): a helper
    the scheduler has parked never holds the batch up, and as every thread computes a state
    the same way (the same compiled code on the same input), RES does not depend on who wrote
    it."""

    def __init__(self, P, TH, THD, start_side, RES):
        self.args = (P, TH, THD, start_side)
        self.RES = RES
        self.n = TH.shape[0]
        self.taken = itertools.count()
        self.lock = threading.Lock()
        self.is_done = np.zeros(self.n, np.bool_)
        self.n_done = 0
        self.all_done = threading.Event()
        self.error: BaseException | None = None

    def _run(self, i):
        P, TH, THD, start_side = self.args
        row = np.zeros((1, self.RES.shape[1]))
        try:
            _run_serial(P if P.ndim == 1 else P[i], TH[i:i + 1], THD[i:i + 1], start_side, row)
        except BaseException as exc:  # re-raised on the calling thread
            with self.lock:
                self.error = exc
                self._mark(i)
            return
        with self.lock:
            if not self.is_done[i]:
                self.RES[i] = row[0]
                self._mark(i)

    def _mark(self, i):
        if not self.is_done[i]:
            self.is_done[i] = True
            self.n_done += 1
            if self.n_done == self.n:
                self.all_done.set()

    def work(self):
        """Run states until none is left to take; the number run."""
        k = 0
        while True:
            i = next(self.taken)
            if i >= self.n:
                return k
            self._run(i)
            k += 1

    def finish(self):
        """Take states until none is left; wait for those still out with a helper about as
        long as a state took here, then run any still not done here as well."""
        t = time.perf_counter()
        k = self.work()
        if not self.all_done.is_set():
            self.all_done.wait((time.perf_counter() - t) / max(k, 1))
        for i in range(self.n):
            if not self.is_done[i]:
                self._run(i)
        if self.error is not None:
            raise self.error


class _Helpers:
    """Helper threads that wait (blocked, not spinning) for batches to join; made once per
    process (a forked child makes its own)."""

    def __init__(self, n):
        self.pid = os.getpid()
        self.n = n
        self.jobs: queue.SimpleQueue[_SharedBatch] = queue.SimpleQueue()
        for _ in range(n):
            threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while True:
            self.jobs.get().work()


_helpers: _Helpers | None = None
_helpers_lock = threading.Lock()


def _run_shared(P, TH, THD, start_side, RES, n_threads):
    """The batch over ``n_threads`` threads: this one and n_threads - 1 helpers, each taking
    the next state when it finishes one. The calling thread starts at once and never waits
    for a helper (a helper that wakes late finds nothing left; a state a helper still has is
    run here too, see :class:`_SharedBatch`), so on a loaded machine the batch takes at most
    about as long as on this thread alone."""
    global _helpers
    with _helpers_lock:
        if _helpers is None or _helpers.pid != os.getpid() or _helpers.n < n_threads - 1:
            _helpers = _Helpers(n_threads - 1)
        helpers = _helpers
    batch = _SharedBatch(P, TH, THD, start_side, RES)
    for _ in range(n_threads - 1):
        helpers.jobs.put(batch)
    batch.finish()


def use_one_thread() -> None:
    """Run this process's batches on its calling thread only: for a process of a pool that
    already has a process per core (the inverse mode's cycles, the what-if's stiffnesses),
    where each process's helper threads would only contend with the other processes."""
    numba.set_num_threads(1)


def run_batch(P, TH, THD, start_side, RES):
    """run_cycle for every row of TH/THD (rad), results in RES rows: on the calling thread
    (up to SERIAL_MAX states), shared out by threads (up to SHARED_MAX) or in the compiled
    parallel region. The same compiled run_cycle for every state in every case: the results
    do not depend on the path.

    P is one parameter vector for every state, or one per state (an n x NP array, row i for
    state i: a search over the lumped parameters as well as the state); per-state vectors
    are run on the calling thread or shared out by threads, whatever the batch size."""
    n = TH.shape[0]
    n_threads = numba.get_num_threads()
    if P.ndim == 2:
        if P.shape[0] != n:
            raise ValueError(f"{P.shape[0]} parameter vectors for {n} states")
        if n <= SERIAL_MAX or n_threads == 1:
            for i in range(n):
                _run_serial(P[i], TH[i:i + 1], THD[i:i + 1], start_side, RES[i:i + 1])
        else:
            _run_shared(P, TH, THD, start_side, RES, min(n_threads, n))
        return
    if n <= SERIAL_MAX or n_threads == 1:
        _run_serial(P, TH, THD, start_side, RES)
    elif n <= SHARED_MAX:
        _run_shared(P, TH, THD, start_side, RES, min(n_threads, n))
    else:
        _run_parallel(P, TH, THD, start_side, RES)
