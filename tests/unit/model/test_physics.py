"""Physics of the phase equations: energy is conserved with all actuation off (each phase),
the stance/back contacts hold, and the whole cycle is mirror-symmetric."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from app.model import dynamics as d
from app.model.phase import PhaseSystem
from tests.unit.model.conftest import phase_config

RTOL_ENERGY = 1e-6


def _integrate(system: PhaseSystem, y0: np.ndarray, t_end: float = 0.3):
    return solve_ivp(system.rhs, (0.0, t_end), y0, method="DOP853", rtol=1e-11, atol=1e-12,
                     dense_output=False, t_eval=np.linspace(0, t_end, 31))


def _relative_drift(system: PhaseSystem, sol) -> float:
    e = np.array([system.energy_j(sol.y[:, i]) for i in range(sol.y.shape[1])])
    return float(np.max(np.abs(e - e[0])) / abs(e[0]))


@pytest.mark.parametrize("mode", [d.MODE_ANKLE, d.MODE_HEEL, d.MODE_TOE])
def test_single_stance_and_swing_conserve_energy_without_actuation(pilot, passive_P,
                                                                   mode) -> None:
    C = phase_config(pilot, kind=d.TYPE_A, mode=mode, thk=0.02, tha=-0.05)
    q0 = np.array([0.25, -0.3, -0.8, -0.9])
    C[d.C_A0] = q0[3] - q0[2]  # swing ankle locked at its initial angle
    system = PhaseSystem(passive_P, C)
    y0 = np.concatenate([q0, [-2.0, 3.0, 4.0, 4.0]])
    sol = _integrate(system, y0)
    assert sol.success
    assert _relative_drift(system, sol) <= RTOL_ENERGY


@pytest.mark.parametrize("bflat", [0.0, 1.0])
def test_double_stance_conserves_energy_and_keeps_the_back_toe_pinned(pilot, passive_P,
                                                                      bflat) -> None:
    C = phase_config(pilot, kind=d.TYPE_B, bflat=bflat)
    q0 = np.array([0.3, -0.35, -0.7, 0.0 if bflat else -0.3])
    probe = PhaseSystem(passive_P, C)
    C[d.C_TX], C[d.C_TY] = probe.point_m(d.PT_O_TOE, q0)
    system = PhaseSystem(passive_P, C)
    # rates consistent with the pinned toe (and the flat back foot): numerical Jacobian
    eps = 1e-7
    J = np.stack([(system.point_m(d.PT_O_TOE, q0 + eps * e) - system.point_m(d.PT_O_TOE, q0))
                  / eps for e in np.eye(4)], axis=1)
    if bflat:
        J = np.vstack([J, [0, 0, 0, 1]])
    free = np.array([-1.0, 0.5, 0.0, 0.0])
    qd0 = free - np.linalg.pinv(J) @ (J @ free)
    y0 = np.concatenate([q0, qd0])
    sol = _integrate(system, y0, t_end=0.15)
    assert sol.success
    assert _relative_drift(system, sol) <= RTOL_ENERGY
    toe = np.array([system.point_m(d.PT_O_TOE, sol.y[:4, i]) for i in range(sol.y.shape[1])])
    assert np.max(np.abs(toe - toe[0])) <= 1e-3  # m


def test_the_swing_leg_alone_is_a_double_pendulum_with_the_seed_mass_matrix(pilot,
                                                                           passive_P) -> None:
    """Eq. 2-5/2-6 corrected: thigh-shank block of M equals the uniform-rod double pendulum
    (2 M1 L1^2 term, not 12 M1 L1^2) plus the foot."""
    C = phase_config(pilot, kind=d.TYPE_A)
    system = PhaseSystem(passive_P, C)
    q = np.array([0.0, 0.3, -0.2, -0.2])
    M, _ = system.mass_matrix_and_bias(q, np.zeros(4))
    a = pilot
    L1, L2, M1, M2, M3 = a.upper_leg_m, a.lower_leg_m, a.upper_leg_kg, a.lower_leg_kg, a.foot_kg
    # rods: (M1/3 + M2) L1^2 about the hip for the thigh; the foot is carried at the ankle
    assert M[1, 1] == pytest.approx((M1 / 3 + M2 + M3) * L1**2, rel=1e-12)
    assert M[1, 2] == pytest.approx((M2 / 2 + M3) * L1 * L2 * np.cos(q[1] - q[2]), rel=1e-12)


# ---- whole cycle -------------------------------------------------------------------------
WALKING_STATE = dict(front_hip_deg=5.3033, back_hip_deg=-16.4633, back_knee_deg=24.7708,
                     front_hip_rate_deg_s=-40.0616, back_hip_rate_deg_s=289.8922,
                     back_knee_rate_deg_s=450.9124)
"""The default model's periodic no-AFO gait of the pilot (docs/model.md 5.5)."""


def _record(pilot, start_side: str):
    from app.model import kernel as K  # noqa: N812
    from app.model.parameters import LumpedParameters, ModelOptions
    from app.model.params_vector import parameter_vector
    from app.model.state import initial_state_front_leg_straight

    init = initial_state_front_leg_straight(pilot, start_side=start_side, **WALKING_STATE)
    P = parameter_vector(pilot, LumpedParameters(), k_afo_nm_per_deg=0.0, afo_side="none",
                         options=ModelOptions())
    n = 6000
    rec = (np.zeros(n), np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, 2)),
           np.zeros(n, np.int64), np.zeros((n, 2)))
    res = np.zeros(K.NRES)
    K.run_cycle(P, np.radians(init.theta_deg), np.radians(init.thetadot_deg_s),
                1 if start_side == "right" else 0, *rec, res)
    m = int(res[K.R_NREC])
    return res, tuple(r[:m] for r in rec)


def test_a_mirrored_initial_state_gives_the_mirrored_gait(pilot) -> None:
    from app.model import kernel as K  # noqa: N812

    res_r, rec_r = _record(pilot, "right")
    res_l, rec_l = _record(pilot, "left")
    assert res_r[K.R_STATUS] == 1.0 and res_l[K.R_STATUS] == 1.0
    assert np.allclose(res_r[K.R_T:K.R_T + 5], res_l[K.R_T:K.R_T + 5], atol=1e-9)
    assert res_r[K.R_SL] == pytest.approx(res_l[K.R_SL + 1], abs=1e-9)
    assert res_r[K.R_SL + 1] == pytest.approx(res_l[K.R_SL], abs=1e-9)
    # the stance shank's pitch at each heel strike (the inverse mode's eighth constraint)
    assert np.all(np.isfinite(res_r[K.R_HS_STANCE_PITCH:K.R_HS_STANCE_PITCH + 2]))
    assert res_r[K.R_HS_STANCE_PITCH] == pytest.approx(res_l[K.R_HS_STANCE_PITCH + 1], abs=1e-9)
    assert res_r[K.R_HS_STANCE_PITCH + 1] == pytest.approx(res_l[K.R_HS_STANCE_PITCH], abs=1e-9)
    th_r, th_l = rec_r[1], rec_l[1]
    assert th_r.shape == th_l.shape
    assert np.allclose(th_r[:, :3], th_l[:, 3:], atol=1e-9)
    assert np.allclose(th_r[:, 3:], th_l[:, :3], atol=1e-9)


def test_heel_on_ground_at_heel_strike_and_feet_on_ground_through_double_stance(pilot) -> None:
    from app.model import kernel as K  # noqa: N812
    from app.model.kinematics import body_points

    res, (_t, th, _, hip, phase, _) = _record(pilot, "right")
    assert res[K.R_STATUS] == 1.0
    pts = body_points(pilot, np.degrees(th), hip)
    for k, front, back in ((1, "right", "left"), (3, "left", "right")):
        rows = np.flatnonzero(phase == k)
        first = rows[0]
        # the striking foot is laid flat on the ground at heel strike: heel and toe down
        assert abs(pts[f"heel_{front}"][first, 1]) <= 1e-3
        assert abs(pts[f"toe_{front}"][first, 1]) <= 1e-3
        assert np.max(np.abs(pts[f"toe_{back}"][rows, 1])) <= 1e-3  # back toe on the ground
        # the front foot stays flat on the ground through double stance
        assert np.max(np.abs(pts[f"heel_{front}"][rows, 1])) <= 1e-3
        assert np.max(np.abs(pts[f"toe_{front}"][rows, 1])) <= 1e-3
    # single stance: the stance foot stays flat on the ground, heel and toe
    for k, stance in ((0, "left"), (2, "right")):
        rows = np.flatnonzero(phase == k)
        assert np.max(np.abs(pts[f"heel_{stance}"][rows, 1])) <= 1e-3
        assert np.max(np.abs(pts[f"toe_{stance}"][rows, 1])) <= 1e-3


def test_the_tilted_heel_before_the_strike_is_reported(pilot) -> None:
    """The default strike lays the foot flat when the flat foot would touch (the ankle at ankle
    height); the still-tilted foot's heel may be below the ground then, by as much as the
    diagnostic says. With the heel rocker the strike is the heel's own contact: on the ground."""
    from app.model.cycle import run_forward
    from app.model.parameters import LumpedParameters, ModelOptions
    from app.model.state import initial_state_front_leg_straight

    init = initial_state_front_leg_straight(pilot, **WALKING_STATE)
    flat = run_forward(pilot, LumpedParameters(), init, k_afo_nm_per_deg=0.0, afo_side="none",
                       options=ModelOptions())
    assert flat.complete
    heel_flat = flat.diagnostics["heel_height_before_strike_m"]
    assert all(-0.03 < h < 0.0 for h in heel_flat), heel_flat  # under the ground, < 3 cm
    rocker = run_forward(pilot, LumpedParameters(), init, k_afo_nm_per_deg=0.0,
                         afo_side="none", options=ModelOptions(heel_strike="heel_rocker"))
    reached = [h for h in rocker.diagnostics["heel_height_before_strike_m"] if h is not None]
    assert reached, rocker.reason
    assert all(abs(h) <= 1e-6 for h in reached), reached
