"""The compiled forward pass over one gait cycle (seed Fig. 2-3: SW, DS, SS, DS).

Fixed-step RK4 (``P_DT``) with the acceleration of the accepted step reused as the next
step's first stage; events are located inside a step by regula falsi (Illinois) on the step
length, to 1e-9 s. One cycle from the start leg's toe-off (t0) to its next toe-off (t4):

    k = 0  A: start leg swings, other leg in single stance      -> heel strike (t1)
    k = 1  B: double stance, start leg in front                  -> other leg toe-off (t2)
    k = 2  A: other leg swings                                   -> heel strike (t3)
    k = 3  B: double stance, other leg in front                  -> start leg toe-off (t4)

``run_batch`` runs many initial states in one compiled, parallel call.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from app.model.dynamics import (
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
    NQ,
    NROW,
    NT,
    P_AC,
    P_AHL,
    P_AT,
    P_BC,
    P_BHL,
    P_BT,
    P_DT,
    P_G,
    P_H,
    P_HEELROCKER,
    P_IF,
    P_L1,
    P_L2,
    P_LHEEL,
    P_LTOE,
    P_M1,
    P_M2,
    P_M3,
    P_M4,
    P_MAXLEG,
    P_MAXT,
    P_PLASTIC,
    P_TAU,
    PT_HIP,
    PT_O_ANKLE,
    PT_O_HEEL,
    PT_O_TOE,
    PT_ST_ANKLE,
    PT_ST_HEEL,
    TYPE_A,
    TYPE_B,
    accel,
    build_reduced,
    make_ws_jit,
    mass_bias,
    point_eval,
    solve_linear,
)

# ---- result vector ----------------------------------------------------------------------
R_STATUS, R_PHASE, R_REASON = 0, 1, 2
R_T = 3  # 5 event times
R_TH_END = 8  # 6
R_THD_END = 14  # 6
R_SL = 20  # step length left, right (heel to heel at heel strike)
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
NRES = 36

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
}

# full floating-chain rows: 0 upper body; side s: 1+3s thigh, 2+3s shank, 3+3s foot;
# points 7+4s knee, 8+4s ankle, 9+4s heel, 10+4s toe
NROW_FULL = 15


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
def _point_pos_vel(r, q, qd, tidx, ta, tcb, tsb, tn, base, trans, pos, vel, ws):
    """Position and velocity of row r of the reduced system (scratch from ws)."""
    sq = ws[8]
    cq = ws[9]
    for i in range(NQ):
        sq[i] = math.sin(q[i])
        cq[i] = math.cos(q[i])
    J = ws[5]
    bias = ws[7]
    point_eval(r, q, qd, sq, cq, tidx, ta, tcb, tsb, tn, base, trans, pos, J, bias)
    vel[0] = 0.0
    vel[1] = 0.0
    for i in range(NQ):
        vel[0] += J[0, i] * qd[i]
        vel[1] += J[1, i] * qd[i]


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
def full_impact(P, q8, qd8, Cn, plastic, out):
    """Post-event rates of the floating chain under the contacts of the new phase Cn.

    plastic: qd+ minimises the kinetic-energy distance to qd- subject to J qd+ = b (a
    perfectly plastic impact; the momentum change is the contact impulse). Otherwise the
    Euclidean distance of the rates (joint-rate continuity as far as the contacts allow)."""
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
            elif i == j:
                A[i, j] = 1.0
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
def full_to_reduced(P, Cn, q8, qd8, q, qd):
    """Reduced state of phase Cn from the floating chain; sets Cn's locks and pivot."""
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


@njit(cache=True)
def _deriv(P, C, t, y, tidx, ta, tcb, tsb, tn, base, bm, bI, bw, dy, lam, torques, ws):
    q = y[:NQ]
    qd = y[NQ:]
    qdd = ws[10]
    ok = accel(P, C, t, q, qd, tidx, ta, tcb, tsb, tn, base, bm, bI, bw, qdd, lam, torques, ws)
    for i in range(NQ):
        dy[i] = qd[i]
        dy[NQ + i] = qdd[i]
    return ok


@njit(cache=True)
def _rk4(P, C, t, y, k1, h, tidx, ta, tcb, tsb, tn, base, bm, bI, bw, out, ws):
    n = 2 * NQ
    lam = ws[15]
    tq = ws[16]
    k2 = ws[11]
    k3 = ws[12]
    k4 = ws[13]
    yt = ws[14]
    for i in range(n):
        yt[i] = y[i] + 0.5 * h * k1[i]
    ok = _deriv(P, C, t + 0.5 * h, yt, tidx, ta, tcb, tsb, tn, base, bm, bI, bw, k2, lam, tq, ws)
    for i in range(n):
        yt[i] = y[i] + 0.5 * h * k2[i]
    ok &= _deriv(P, C, t + 0.5 * h, yt, tidx, ta, tcb, tsb, tn, base, bm, bI, bw, k3, lam, tq, ws)
    for i in range(n):
        yt[i] = y[i] + h * k3[i]
    ok &= _deriv(P, C, t + h, yt, tidx, ta, tcb, tsb, tn, base, bm, bI, bw, k4, lam, tq, ws)
    for i in range(n):
        out[i] = y[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return ok


@njit(cache=True)
def _events(P, C, t, y, lam, tidx, ta, tcb, tsb, tn, base, g, aux, ws):
    """Event functions g[0..2] (event where g crosses from > 0 to <= 0) and aux values:
    aux[0] = HS guard (1 armed), aux[1] = heel height (A) for the armed crossing."""
    q = y[:NQ]
    qd = y[NQ:]
    g[0] = 1.0
    g[1] = 1.0
    g[2] = 1.0
    aux[0] = 0.0
    aux[1] = 1.0
    pos = ws[17]
    vel = ws[18]
    pst = ws[19]
    vst = ws[20]
    if C[C_TYPE] == TYPE_A:
        _point_pos_vel(PT_O_ANKLE, q, qd, tidx, ta, tcb, tsb, tn, base, False, pos, vel, ws)
        _point_pos_vel(PT_ST_ANKLE, q, qd, tidx, ta, tcb, tsb, tn, base, False, pst, vst, ws)
        armed = pos[0] > pst[0]
        if P[P_HEELROCKER] != 0.0:
            _point_pos_vel(PT_O_HEEL, q, qd, tidx, ta, tcb, tsb, tn, base, False, pos, vel, ws)
            height = pos[1]
        else:
            height = pos[1] - P[P_H]
        aux[1] = height
        if armed:
            aux[0] = 1.0
            g[0] = height
        if C[C_MODE] == MODE_HEEL:
            g[1] = q[0] + C[C_THA]
        elif C[C_MODE] == MODE_TOE:
            g[1] = -(q[0] + C[C_THA])
    else:
        d = P[P_LHEEL] + P[P_LTOE]
        if C[C_BFLAT] != 0.0:
            f_heel = -lam[2] / d
            g[0] = lam[1] + f_heel
            g[1] = f_heel  # back heel unloads: heel off
        else:
            g[0] = lam[1]
            g[1] = -q[3]  # back heel comes down again: heel contact
        if C[C_MODE] == MODE_HEEL:
            g[2] = q[0] + C[C_THA]
        elif C[C_MODE] == MODE_TOE:
            g[2] = -(q[0] + C[C_THA])


@njit(cache=True)
def _vertical_support(P, C, q, qd, qdd, lam, tidx, ta, tcb, tsb, tn, base, bm, ws):
    """Vertical ground force under the stance/front foot (N), by the vertical momentum
    balance of the whole body minus the back-toe/heel force (phase B)."""
    n = NQ
    sq = ws[8]
    cq = ws[9]
    for i in range(NQ):
        sq[i] = math.sin(q[i])
        cq[i] = math.cos(q[i])
    J = ws[5]
    pos = ws[17]
    bias = ws[7]
    g = P[P_G]
    total = 0.0
    for b in range(NB):
        m = bm[b]
        if m == 0.0:
            continue
        point_eval(b, q, qd, sq, cq, tidx, ta, tcb, tsb, tn, base, False, pos, J, bias)
        ay = bias[1]
        for i in range(n):
            ay += J[1, i] * qdd[i]
        total += m * (ay + g)
    if C[C_MODE] == MODE_ANKLE:
        total += P[P_M3] * g  # the fixed flat foot's weight
    if C[C_TYPE] == TYPE_B:
        back = lam[1]
        if C[C_BFLAT] != 0.0:
            back += -lam[2] / (P[P_LHEEL] + P[P_LTOE])
        total -= back
    return total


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
    tidx = np.zeros((NROW, NT), np.int64)
    ta = np.zeros((NROW, NT))
    tcb = np.zeros((NROW, NT))
    tsb = np.zeros((NROW, NT))
    tn = np.zeros(NROW, np.int64)
    base = np.zeros((NROW, 2))
    bm = np.zeros(NB)
    bI = np.zeros(NB)
    bw = np.zeros(NB, np.int64)
    C = np.zeros(NC)
    y = np.zeros(2 * NQ)
    ws = make_ws_jit()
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
    build_reduced(P, C, tidx, ta, tcb, tsb, tn, base, bm, bI, bw)
    pos = np.empty(2)
    vel = np.empty(2)
    pos2 = np.empty(2)
    vel2 = np.empty(2)
    _point_pos_vel(PT_O_TOE, y[:NQ], y[NQ:], tidx, ta, tcb, tsb, tn, base, False, pos, vel, ws)
    if P[P_TAU] > 0.0 and abs(pos[1]) > 1e-3:
        res[R_REASON] = 1.0
        return
    res[R_T] = 0.0
    _point_pos_vel(PT_HIP, y[:NQ], y[NQ:], tidx, ta, tcb, tsb, tn, base, False, pos, vel, ws)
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
        if not _deriv(P, C, t, y, tidx, ta, tcb, tsb, tn, base, bm, bI, bw, k1, lam, tq, ws):
            res[R_REASON] = 6.0
            return
        _events(P, C, t, y, lam, tidx, ta, tcb, tsb, tn, base, g_old, aux, ws)
        phase_done = False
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
                fsup = _vertical_support(P, C, y[:NQ], y[NQ:], qdd, lam, tidx, ta, tcb, tsb, tn,
                                         base, bm, ws)
            if C[C_TYPE] == TYPE_B and t > t_start + 1e-3:
                if fsup < res[R_MINFRONT]:
                    res[R_MINFRONT] = fsup
                j = (k - 1) // 2
                if fsup < res[R_STEPFRONTMIN + j]:
                    res[R_STEPFRONTMIN + j] = fsup
            if C[C_TYPE] == TYPE_A and t > t_start + 0.05:
                _point_pos_vel(PT_O_TOE, y[:NQ], y[NQ:], tidx, ta, tcb, tsb, tn, base, False,
                               pos, vel, ws)
                clear = min(pos[1], aux[1])
                if clear < res[R_MINCLEAR]:
                    res[R_MINCLEAR] = clear
            if nrec < nrec_max:
                _point_pos_vel(PT_HIP, y[:NQ], y[NQ:], tidx, ta, tcb, tsb, tn, base, False,
                               pos, vel, ws)
                rec_t[nrec] = t
                for i in range(6):
                    rec_th[nrec, i] = th[i]
                    rec_thd[nrec, i] = thd[i]
                rec_hip[nrec, 0] = pos[0] - hip_x0
                rec_hip[nrec, 1] = pos[1]
                rec_phase[nrec] = k
                rec_f[nrec, 0] = fsup
                rec_f[nrec, 1] = lam[1] if C[C_TYPE] == TYPE_B else 0.0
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
            _point_pos_vel(PT_HIP, y[:NQ], y[NQ:], tidx, ta, tcb, tsb, tn, base, False, pos, vel,
                           ws)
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
            ok = _rk4(P, C, t, y, k1, dt, tidx, ta, tcb, tsb, tn, base, bm, bI, bw, ynew, ws)
            if ok:
                ok = _deriv(P, C, t + dt, ynew, tidx, ta, tcb, tsb, tn, base, bm, bI, bw, kfsal,
                            lam_try, tq_fsal, ws)
                for i in range(3):
                    lam_fsal[i] = lam_try[i]
            if not ok:
                res[R_REASON] = 6.0
                res[R_NREC] = nrec
                return
            _events(P, C, t + dt, ynew, lam_try, tidx, ta, tcb, tsb, tn, base, g_new, aux_new, ws)
            # which event fires first in this step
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
                        _rk4(P, C, t, y, k1, hm, tidx, ta, tcb, tsb, tn, base, bm, bI, bw, ytry, ws)
                        _deriv(P, C, t + hm, ytry, tidx, ta, tcb, tsb, tn, base, bm, bI, bw,
                               kd, lam_try, tq, ws)
                        _events(P, C, t + hm, ytry, lam_try, tidx, ta, tcb, tsb, tn, base,
                                g_try, aux_new, ws)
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
            _rk4(P, C, t, y, k1, h_ev, tidx, ta, tcb, tsb, tn, base, bm, bI, bw, ytry, ws)
            t += h_ev
            for i in range(2 * NQ):
                y[i] = ytry[i]
            _deriv(P, C, t, y, tidx, ta, tcb, tsb, tn, base, bm, bI, bw, k1, lam, tq, ws)
            joint_state(C, y[:NQ], y[NQ:], th_b, thd_b)
            _point_pos_vel(PT_HIP, y[:NQ], y[NQ:], tidx, ta, tcb, tsb, tn, base, False, pos, vel,
                           ws)
            reduced_to_full(C, y[:NQ], y[NQ:], pos, vel, q8, qd8)
            s = int(C[C_ST])
            o = 1 - s
            if C[C_TYPE] == TYPE_A and ev == 0:
                # ---- heel strike of the swing leg o ----
                if C[C_MODE] != MODE_ANKLE:
                    res[R_REASON] = 8.0
                    res[R_NREC] = nrec
                    return
                _point_pos_vel(PT_O_HEEL, y[:NQ], y[NQ:], tidx, ta, tcb, tsb, tn, base, False,
                               pos2, vel2, ws)
                _point_pos_vel(PT_ST_HEEL, y[:NQ], y[NQ:], tidx, ta, tcb, tsb, tn, base, False,
                               pos, vel, ws)
                res[R_SL + o] = pos2[0] - pos[0]
                Cn = np.zeros(NC)
                Cn[C_TYPE] = TYPE_B
                Cn[C_ST] = o
                Cn[C_BFLAT] = 1.0
                if P[P_HEELROCKER] != 0.0:
                    # first contact: heel if the toe is up, else the toe (foot rolls to flat)
                    Cn[C_MODE] = MODE_HEEL if y[3] >= 0.0 else MODE_TOE
                else:
                    Cn[C_MODE] = MODE_ANKLE
                    q8[2 + 3 * o + 2] = 0.0  # seed: the front foot is flat (pitch reset)
                # the back heel is a one-sided contact: keep it down only if the impact
                # would drive it into the ground
                Cn[C_BFLAT] = 0.0
                full_impact(P, q8, qd8, Cn, plastic, qd8n)
                if qd8n[2 + 3 * s + 2] > 0.0:
                    Cn[C_BFLAT] = 1.0
                    full_impact(P, q8, qd8, Cn, plastic, qd8n)
                full_to_reduced(P, Cn, q8, qd8n, y[:NQ], y[NQ:])
                for i in range(NC):
                    C[i] = Cn[i]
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
                    _point_pos_vel(PT_HIP, y[:NQ], y[NQ:], tidx, ta, tcb, tsb, tn, base, False,
                                   pos, vel, ws)
                    res[R_HIPDX] = pos[0] - hip_x0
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
            build_reduced(P, C, tidx, ta, tcb, tsb, tn, base, bm, bI, bw)
            if not _deriv(P, C, t, y, tidx, ta, tcb, tsb, tn, base, bm, bI, bw, k1, lam, tq, ws):
                res[R_REASON] = 6.0
                res[R_NREC] = nrec
                return
            _events(P, C, t, y, lam, tidx, ta, tcb, tsb, tn, base, g_old, aux, ws)
            joint_state(C, y[:NQ], y[NQ:], th, thd)
            for i in range(6):
                d1 = abs(th[i] - th_b[i])
                d2 = abs(thd[i] - thd_b[i])
                if d1 > res[R_RESID_TH]:
                    res[R_RESID_TH] = d1
                if d2 > res[R_RESID_THD]:
                    res[R_RESID_THD] = d2
    res[R_NREC] = nrec


@njit(cache=True, parallel=True)
def run_batch(P, TH, THD, start_side, RES):
    """run_cycle for every row of TH/THD (rad), in parallel; results in RES rows."""
    n = TH.shape[0]
    for i in prange(n):
        rt = np.empty(0)
        rth = np.empty((0, 6))
        rthd = np.empty((0, 6))
        rhip = np.empty((0, 2))
        rph = np.empty(0, np.int64)
        rf = np.empty((0, 2))
        run_cycle(P, TH[i], THD[i], start_side, rt, rth, rthd, rhip, rph, rf, RES[i])
