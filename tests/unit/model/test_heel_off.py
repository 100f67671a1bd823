"""A heel-off of the flat single-stance foot, ``ModelOptions.stance_heel_off``: when the heel's
vertical ground force (``dynamics.stance_heel_force``, the fixed foot's moment balance about the
ankle) reaches zero, the stance leg goes on over its toe with the ankle locked, and the other
heel's strike starts a double stance with the back heel up. Off it changes no bit of the model;
without an AFO the stance ankle carries no torque and the heel never comes off. The recorded
trajectory is checked against the geometry it implies (the toe on the ground, the footprint)."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from app.errors import InputError
from app.model import dynamics as d
from app.model import kernel as K  # noqa: N812
from app.model.parameters import DEFAULT_LUMPED_PARAMETERS, ModelOptions
from app.model.params_vector import parameter_vector
from app.model.phase import PhaseSystem
from tests.unit.model.conftest import PASSIVE, ZERO_LUMPED
from tests.unit.model.data.make_gastrocnemius_reference import CONDITIONS, REC_NAMES, afo_side
from tests.unit.model.test_kernel_fast_path import (
    CONFIGS,
    KernelAndReference,
    _phase,
    random_state,
)

REF = np.load(Path(__file__).parent / "data" / "gastrocnemius_off_reference.npz")
LEFT, RIGHT = 0, 1


def _P(pilot, on: bool, k_afo: float, params=DEFAULT_LUMPED_PARAMETERS, side=None,
       options: ModelOptions | None = None) -> np.ndarray:
    options = replace(options or ModelOptions(), stance_heel_off=on)
    return parameter_vector(pilot, params, k_afo_nm_per_deg=k_afo,
                            afo_side=side or afo_side(k_afo), options=options)


def _record(P: np.ndarray, th_deg, thd_deg, nmax: int = 2400) -> dict[str, np.ndarray]:
    """The kernel's recorded pass from the right toe-off (the cycle's first phase is the left
    single stance)."""
    arrays = {"t": np.zeros(nmax), "th": np.zeros((nmax, 6)), "thd": np.zeros((nmax, 6)),
              "hip": np.zeros((nmax, 2)), "phase": np.zeros(nmax, np.int64),
              "f": np.zeros((nmax, 2))}
    res = np.zeros(K.NRES)
    K.run_cycle(P, np.radians(np.asarray(th_deg, float)),
                np.radians(np.asarray(thd_deg, float)), RIGHT,
                *(arrays[n] for n in REC_NAMES), res)
    n = int(res[K.R_NREC])
    return {"res": res, **{name: a[:n] for name, a in arrays.items()}}


def _reduced(th: np.ndarray, thd: np.ndarray, s: int) -> np.ndarray:
    """The reduced state y = [q, qd] of a single stance on side s from seed-order angles."""
    o = 1 - s
    q = [th[3 * s] - th[3 * s + 1], th[3 * o], th[3 * o] - th[3 * o + 1],
         th[3 * o] - th[3 * o + 1] + th[3 * o + 2]]
    qd = [thd[3 * s] - thd[3 * s + 1], thd[3 * o], thd[3 * o] - thd[3 * o + 1],
          thd[3 * o] - thd[3 * o + 1] + thd[3 * o + 2]]
    return np.array(q + qd)


def _config(th: np.ndarray, s: int, mode: int, py: float) -> np.ndarray:
    C = np.zeros(d.NC)
    C[d.C_TYPE] = d.TYPE_A
    C[d.C_ST] = s
    C[d.C_MODE] = mode
    C[d.C_THK] = th[3 * s + 1]
    C[d.C_THA] = th[3 * s + 2] if mode != d.MODE_ANKLE else 0.0
    C[d.C_PY] = py
    return C


def _e(phi: float) -> np.ndarray:
    return np.array([np.sin(phi), -np.cos(phi)])


def _foot(P: np.ndarray, th: np.ndarray, hip: np.ndarray, side: int):
    """Heel and toe positions (m; x from the cycle's start hip) of the foot on ``side`` from
    the recorded hip and joint angles (foot pitch = shank pitch phi_S + ankle angle)."""
    thigh = th[3 * side]
    shank = thigh - th[3 * side + 1]
    pitch = shank + th[3 * side + 2]
    ankle = hip + P[d.P_L1] * _e(thigh) + P[d.P_L2] * _e(shank)
    return (ankle + P[d.P_AHL] * _e(pitch + P[d.P_BHL]),
            ankle + P[d.P_AT] * _e(pitch + P[d.P_BT]))


def _heel_force(P: np.ndarray, C: np.ndarray, t: float, y: np.ndarray) -> float:
    """dynamics.stance_heel_force at y with dynamics' accelerations."""
    system = PhaseSystem(P, C)
    qdd = system.rhs(t, y)[d.NQ:]
    q, qd = y[:d.NQ].copy(), y[d.NQ:].copy()
    return d.stance_heel_force(P, C, q, qd, qdd, *system.tables, system.bm, np.zeros(d.NQ),
                               np.zeros(d.NQ), np.zeros((2, d.NQ)), np.zeros(2), np.zeros(2))[2]


def _on_toe(rec: dict[str, np.ndarray], phase: int, side: int) -> np.ndarray:
    """Records of that single stance on the toe: the stance ankle locked (rate exactly 0)."""
    return np.flatnonzero((rec["phase"] == phase) & (rec["thd"][:, 3 * side + 2] == 0.0))


@pytest.mark.parametrize("name", sorted(CONDITIONS))
def test_off_it_reproduces_the_pilot_cycles_of_the_model_before_it_bit_for_bit(pilot,
                                                                             name) -> None:
    k, th, thd = CONDITIONS[name]
    got = _record(_P(pilot, False, k), th, thd)
    assert got["res"][K.R_STATUS] == 1.0
    for key in ("res", *REC_NAMES):
        want = REF[f"{name}/{key}"]
        assert got[key].shape == want.shape, key
        assert np.array_equal(got[key], want, equal_nan=True), key


def test_without_an_afo_the_heel_never_comes_off(pilot) -> None:
    """The no-AFO pilot cycle is bit-identical with the option on: the heel force of both flat
    single stances stays well above zero (the ankle has no torque; only the ankle's position
    over the foot and the friction's moment share the load between heel and toe)."""
    k, th, thd = CONDITIONS["k0"]
    P = _P(pilot, True, k)
    got = _record(P, th, thd)
    for key in ("res", *REC_NAMES):
        assert np.array_equal(got[key], REF[f"k0/{key}"], equal_nan=True), key
    weight = pilot.body_mass_kg * 9.81
    for phase, side in ((0, LEFT), (2, RIGHT)):
        rows = np.flatnonzero(got["phase"] == phase)
        assert _on_toe(got, phase, side).size == 0
        heel = [_heel_force(P, _config(got["th"][i], side, d.MODE_ANKLE, pilot.ankle_height_m),
                            got["t"][i], _reduced(got["th"][i], got["thd"][i], side))
                for i in rows[::10]]
        assert min(heel) > 0.1 * weight


def test_at_6_9_the_afo_side_heel_comes_off_where_its_force_reaches_zero(pilot) -> None:
    k, th, thd = CONDITIONS["k6.9"]
    P = _P(pilot, True, k)
    rec = _record(P, th, thd)
    res = rec["res"]
    assert res[K.R_STATUS] == 1.0
    toe = _on_toe(rec, 0, LEFT)
    assert toe.size > 10
    i = toe[0]
    t_off = rec["t"][i]
    assert res[K.R_T] < t_off < res[K.R_T + 1]
    assert np.all(np.diff(toe) == 1)  # on the toe from the heel-off to the heel strike
    assert rec["phase"][toe[-1] + 1] == 1
    # the heel force of the flat foot, from dynamics at the recorded states: positive until
    # the heel-off and, extrapolated to it, zero (the weight is 671 N)
    flat = _config(rec["th"][i - 1], LEFT, d.MODE_ANKLE, pilot.ankle_height_m)
    f = [_heel_force(P, flat, rec["t"][j], _reduced(rec["th"][j], rec["thd"][j], LEFT))
         for j in (i - 2, i - 1)]
    assert 0.0 < f[1] < f[0]
    t1, t2 = rec["t"][i - 2], rec["t"][i - 1]
    at_event = f[1] + (f[1] - f[0]) / (t2 - t1) * (t_off - t2)
    assert abs(at_event) < 0.5
    # the ankle is locked at its heel-off angle (dorsiflexed, AFO loaded): k q0 ~ l_toe N
    locked = rec["th"][toe, 2]
    assert np.all(locked == locked[0]) and 0.15 < locked[0] < 0.35
    assert abs(locked[0] - rec["th"][i - 1, 2]) < np.radians(0.5)


def test_through_the_toe_phase_the_toe_stays_on_the_ground_and_the_heel_rises(pilot) -> None:
    k, th, thd = CONDITIONS["k6.9"]
    P = _P(pilot, True, k)
    rec = _record(P, th, thd)
    toe = _on_toe(rec, 0, LEFT)
    feet = [_foot(P, rec["th"][j], rec["hip"][j], LEFT) for j in toe]
    heel = np.array([f[0] for f in feet])
    tip = np.array([f[1] for f in feet])
    assert np.max(np.abs(tip[:, 1])) <= 1e-3
    assert np.max(np.abs(tip[:, 0] - tip[0, 0])) <= 1e-3
    assert abs(heel[0, 1]) <= 1e-3 and np.all(np.diff(heel[:, 1]) > 0.0)
    assert heel[-1, 1] > 0.02


def test_the_double_stance_after_it_starts_with_the_back_heel_up_on_the_same_toe(pilot) -> None:
    """The right heel strike ends the left toe phase: the left foot is the back foot, its heel
    up and its toe where it was; the right step is measured to the left footprint (the back toe
    less a foot length), not to the raised heel."""
    k, th, thd = CONDITIONS["k6.9"]
    P = _P(pilot, True, k)
    rec = _record(P, th, thd)
    res = rec["res"]
    toe = _on_toe(rec, 0, LEFT)
    footprint_toe = _foot(P, rec["th"][toe[0]], rec["hip"][toe[0]], LEFT)[1]
    ds = np.flatnonzero(rec["phase"] == 1)
    assert rec["t"][ds[0]] == res[K.R_T + 1]
    for j in ds:
        heel, tip = _foot(P, rec["th"][j], rec["hip"][j], LEFT)
        assert np.max(np.abs(tip - footprint_toe)) <= 1e-3
        assert heel[1] > 0.02
    # the AFO-side ankle enters the double stance at the locked angle (rates continuous)
    assert abs(rec["th"][ds[0], 2] - rec["th"][toe[-1], 2]) < np.radians(0.5)
    front_heel = _foot(P, rec["th"][ds[0]], rec["hip"][ds[0]], RIGHT)[0]
    assert abs(front_heel[1]) <= 1e-3
    footprint_heel = footprint_toe[0] - pilot.heel_length_m - pilot.toe_length_m
    assert res[K.R_SL + RIGHT] == pytest.approx(front_heel[0] - footprint_heel, abs=1e-3)
    # the heel-up back foot is what unloads the AFO at the start of that double stance: the
    # AFO-side ankle is less dorsiflexed than with the flat foot to the heel strike
    off = _record(_P(pilot, False, k), th, thd)
    ds_off = np.flatnonzero(off["phase"] == 1)
    assert rec["th"][ds[0], 2] < off["th"][ds_off[0], 2] - np.radians(5.0)


def test_energy_is_conserved_in_the_toe_phase_without_actuation(pilot) -> None:
    """Springs, push-off, knee stop and Baumgarte terms off; an AFO on the stance side for the
    heel-off (it is locked, so it does no work, on the toe). The toe phase then has no
    actuation: kinetic + potential energy of dynamics' toe-pivot system at the recorded states
    is constant (the kernel's RK4 at its 2 ms step: 1e-10 of it measured)."""
    _, th, thd = CONDITIONS["k6.9"]
    P = _P(pilot, True, 6.9, params=ZERO_LUMPED, side="left", options=PASSIVE)
    rec = _record(P, th, thd)
    toe = _on_toe(rec, 0, LEFT)
    assert toe.size > 200  # 0.4 s on the toe (then the unsprung swing leg lets it fall)
    energy = []
    for j in toe:
        C = _config(rec["th"][j], LEFT, d.MODE_TOE, 0.0)
        y = _reduced(rec["th"][j], rec["thd"][j], LEFT)
        system = PhaseSystem(P, C)
        C[d.C_PY] = rec["hip"][j, 1] - system.point_m(d.PT_HIP, y[:d.NQ])[1]  # the toe height
        assert abs(C[d.C_PY]) <= 1e-3
        energy.append(PhaseSystem(P, C).energy_j(y))
    e = np.array(energy)
    assert np.max(np.abs(e - e[0])) <= 1e-8 * abs(e[0])


def test_the_kernel_equals_dynamics_with_the_option(pilot) -> None:
    """The heel force of the kernel's event function equals dynamics.stance_heel_force bit for
    bit (either stance side, the AFO on either side), its vertical part equals the kernel's
    support force, and the option leaves the hot path's accelerations equal to dynamics'."""
    rng = np.random.default_rng(23)
    work = KernelAndReference()
    scratch = (np.zeros(d.NQ), np.zeros(d.NQ), np.zeros((2, d.NQ)), np.zeros(2), np.zeros(2))
    n_heel = 0
    for side in ("left", "right"):
        P = _P(pilot, True, 6.9, side=side)
        for kind, st, mode, bflat in CONFIGS:
            C = _phase(rng, kind, st, mode, bflat)
            work.build(P, C)
            for _ in range(4):
                y = random_state(rng)
                t = float(rng.uniform(0.0, 0.8))
                ok = work.assert_accel_equal(P, C, t, y)
                if kind != d.TYPE_A or mode != d.MODE_ANKLE or not ok:
                    continue
                qdd, lam, KS = work.qdd, work.lam, work.KS
                want = d.stance_heel_force(P, C, y[:d.NQ], y[d.NQ:], qdd, *work.tables, work.bm,
                                           *scratch)
                assert K._heel_force(KS, y, *qdd) == want
                assert K._vertical_support(KS, y, *qdd, 0.0, 0.0) == want[0]
                assert K._events(KS, y, lam[1], lam[2])[1] == want[2]  # KS holds this qdd
                n_heel += 1
    assert n_heel == 32  # 2 AFO sides x 2 stance sides x 2 back-heel flags x 4 states


def test_the_heel_force_is_the_moment_balance_of_the_fixed_foot(pilot) -> None:
    """N_heel (l_heel + l_toe) = l_toe N + h F_x - m_3 g (l_toe - l_heel) / 2 + k_AFO q_0: the
    AFO's term is linear in k_AFO and the stance ankle angle, the rest does not see the AFO."""
    rng = np.random.default_rng(29)
    tables = d.new_tables()
    bm, bI, bw = np.zeros(d.NB), np.zeros(d.NB), np.zeros(d.NB, np.int64)
    scratch = (np.zeros(d.NQ), np.zeros(d.NQ), np.zeros((2, d.NQ)), np.zeros(2), np.zeros(2))
    C = _phase(rng, d.TYPE_A, 0, d.MODE_ANKLE, 0.0)
    lh, lt, h = pilot.heel_length_m, pilot.toe_length_m, pilot.ankle_height_m
    for _ in range(10):
        y = np.concatenate([rng.uniform(-0.5, 0.5, d.NQ), rng.uniform(-3, 3, d.NQ)])
        qdd = rng.uniform(-20, 20, d.NQ)
        out = []
        for k in (0.0, 6.9):
            P = _P(pilot, True, k, side="left")
            d.build_reduced(P, C, *tables, bm, bI, bw)
            out.append(d.stance_heel_force(P, C, y[:d.NQ], y[d.NQ:], qdd, *tables, bm,
                                           *scratch))
        (N0, Fx0, heel0), (N1, Fx1, heel1) = out
        assert (N0, Fx0) == (N1, Fx1)
        assert heel1 - heel0 == pytest.approx(np.radians(1) ** -1 * 6.9 * y[0] / (lh + lt))
        assert heel0 * (lh + lt) == pytest.approx(
            lt * N0 + h * Fx0 - 9.81 * pilot.foot_kg * (lt - lh) / 2)


def test_the_option_is_packed_and_validated(pilot) -> None:
    assert d.P_HEELOFF < d.NP and len(_P(pilot, False, 3.4)) == d.NP
    assert _P(pilot, False, 3.4)[d.P_HEELOFF] == 0.0
    assert _P(pilot, True, 3.4)[d.P_HEELOFF] == 1.0
    assert ModelOptions().stance_heel_off is False
    assert ModelOptions.from_dict({"stance_heel_off": True}).stance_heel_off is True
    with pytest.raises(InputError) as err:
        ModelOptions.from_dict({"stance_heel_off": "yes"})
    assert err.value.problems[0].field == "stance_heel_off"
    assert err.value.problems[0].message == "'yes' must be true or false"
