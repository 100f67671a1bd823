"""Fixture documents in the API's shapes for the dashboard tests that run without the service.

The joint-angle curves are a smooth kinematic walking pattern made up for the UI tests (not a
model output): right toe-off starts the cycle, phases SW, DS, SS, DS of the right leg. The hip
height of each sample puts the stance foot on the ground (its lowest point, heel or toe, at
y = 0; in double stance the lower of the two feet) through the model's own body geometry
(app.model.kinematics.body_points), and the swing foot stays above the ground, so a mocked
session page shows no model-limitation caption.
"""

from __future__ import annotations

import itertools
import math

from app.analysis.session import BASIS_NOTES, summary_basis
from app.model.anthropometry import Anthropometry
from app.model.kinematics import body_points

ANTHROPOMETRY = {
    "upper_leg_m": 0.41, "lower_leg_m": 0.40, "ankle_height_m": 0.07, "foot_length_m": 0.22,
    "heel_length_m": 0.05, "upper_leg_kg": 9.0, "lower_leg_kg": 3.0, "foot_kg": 1.0,
    "upper_body_kg": 42.4,
}
BODY = Anthropometry.from_measured(stature_m=1.78, body_mass_kg=68.4, sex="male", **ANTHROPOMETRY)
""":data:`ANTHROPOMETRY` as the model's body (a 1.78 m, 68.4 kg man's masses add up)."""
PHASE_ENDS = (("SW", 0.32), ("DS", 0.48), ("SS", 0.79), ("DS", 0.95))
STANCE = {"SW": ("left",), "SS": ("right",), "DS": ("left", "right")}
"""The feet on the ground in each phase of the right leg (SW: the right leg swings)."""

LEG_KEYFRAMES = (
    # (fraction of the leg's own cycle from its toe-off, hip, knee, ankle in degrees)
    (0.0, -6.7, 39.7, -12.6),  # toe-off
    (0.12, 8.5, 62.9, -6.9),  # knee's peak flexion
    (0.22, 25.0, 46.3, 2.1),  # mid-swing
    (0.34, 20.7, 5.7, 0.7),  # heel strike
    (0.42, 14.1, 14.1, -0.5),  # loading
    (0.505, 17.3, 10.1, 1.0),  # the other leg's toe-off
    (0.67, 2.7, 3.7, 7.4),  # mid-stance
    (0.832, -15.3, 22.9, 6.7),  # the other leg's heel strike
)
"""One leg's joint angles, joined by half-cosine blends (fitted once so that both feet meet
the ground in double stance, the front one within its first 30 ms, and the swing foot clears
it by 7 mm or more from 50 ms after toe-off)."""


def _phase(t: float) -> str:
    for name, end in PHASE_ENDS:
        if t <= end + 1e-9:
            return name
    return PHASE_ENDS[-1][0]


def _leg(u: float) -> tuple[float, float, float]:
    """(hip, knee, ankle) in degrees at fraction u of a leg's own cycle, u = 0 at toe-off."""
    frames = (*LEG_KEYFRAMES, (1.0, *LEG_KEYFRAMES[0][1:]))
    for (u0, *a0), (u1, *a1) in itertools.pairwise(frames):
        if u <= u1:
            w = (1 - math.cos(math.pi * (u - u0) / (u1 - u0))) / 2
            hip, knee, ankle = (x + (y - x) * w for x, y in zip(a0, a1, strict=True))
            return hip, knee, ankle
    return LEG_KEYFRAMES[0][1:]


def stance_hip_height_m(theta_deg: list[float], phase: str) -> float:
    """The hip height that puts the lowest point (heel or toe) of the phase's stance feet on
    the ground, from the model's body geometry."""
    points = body_points(BODY, theta_deg, [0.0, 0.0])
    return -min(float(points[f"{part}_{side}"][1])
                for side in STANCE[phase] for part in ("heel", "toe"))


def trajectory(cycle_time_s: float = 0.95, speed_m_s: float = 1.3, dt: float = 0.01) -> dict:
    n = round(cycle_time_s / dt) + 1
    t_s, theta, phase, hip_xy = [], [], [], []
    for i in range(n):
        t = i * dt
        u = t / cycle_time_s
        right = _leg(u % 1.0)
        left = _leg((u + 0.5) % 1.0)
        t_s.append(round(t, 6))
        theta.append([*left, *right])
        phase.append(_phase(t * 0.95 / cycle_time_s))
        hip_xy.append([speed_m_s * t, round(stance_hip_height_m(theta[-1], phase[-1]), 6)])
    return {"t_s": t_s, "theta_deg": theta, "thetadot_deg_s": [[0.0] * 6 for _ in t_s],
            "phase": phase, "hip_xy_m": hip_xy}


def trajectory_sides(patient: dict) -> dict:
    """The trajectory route's ``start_side`` and ``afo_side``: :func:`trajectory` starts at the
    right leg's toe-off (``_leg(u)`` of the right leg has u = 0 at t = 0)."""
    return {"start_side": "right", "afo_side": patient["afo_side"]}


GAIT_KEYS = ("step_length_left_m", "step_length_right_m", "swing_time_left_s", "swing_time_right_s",
             "stance_time_left_s", "stance_time_right_s", "cycle_time_s", "walking_speed_m_s",
             "si_step_length_pct", "si_swing_time_pct", "energy_j")


def gait(step_left: float, step_right: float, swing_left: float, swing_right: float,
         cycle: float = 0.95) -> dict:
    si = lambda a, b: 200 * abs(b - a) / (a + b)  # noqa: E731
    return {
        "step_length_left_m": step_left, "step_length_right_m": step_right,
        "swing_time_left_s": swing_left, "swing_time_right_s": swing_right,
        "stance_time_left_s": cycle - swing_left, "stance_time_right_s": cycle - swing_right,
        "cycle_time_s": cycle, "walking_speed_m_s": (step_left + step_right) / cycle,
        "si_step_length_pct": si(step_left, step_right),
        "si_swing_time_pct": si(swing_left, swing_right),
        "energy_j": 40.0,
    }


def cycles(n: int = 8, infeasible: tuple[int, ...] = (3,)) -> list[dict]:
    out = []
    for i in range(n):
        feasible = i not in infeasible
        out.append({
            "index": i, "feasible": feasible, "status": "feasible" if feasible else "infeasible",
            "message": "constraints met" if feasible else "constraints not met: worst swing_time_s",
            "gait": gait(0.60 + 0.01 * i, 0.66, 0.33, 0.31 + 0.002 * i) if feasible else None,
            "constraint_residuals": {"swing_time_s": 0.002 * (i + 1) if feasible else 0.08,
                                     "pitch_hs_deg": -0.3},
            "tolerances": {"swing_time_s": 0.01, "pitch_hs_deg": 1.0},
        })
    return out


def summary(cycle_list: list[dict]) -> dict:
    feasible = [c for c in cycle_list if c["feasible"]]
    stats = {}
    for key in GAIT_KEYS:
        values = [c["gait"][key] for c in feasible]
        mean = sum(values) / len(values)
        sd = (sum((v - mean) ** 2 for v in values) / (len(values) - 1)) ** 0.5
        stats[key] = {"mean": mean, "sd": sd, "n": len(values)}
    return {"n_cycles": len(cycle_list), "n_feasible": len(feasible),
            "n_excluded": len(cycle_list) - len(feasible),
            "excluded_indices": [c["index"] for c in cycle_list if not c["feasible"]],
            "gait": stats, "si_of_means": {"si_step_length_pct": 5.0, "si_swing_time_pct": 4.0},
            # what afogait analyze adds for a left AFO (these cycles carry no residuals, so the
            # right step counts as the model's estimate)
            "basis": summary_basis(feasible, "left"), "basis_notes": dict(BASIS_NOTES)}


def whatif(stiffnesses: list[float], objective: str = "si_step_length") -> dict:
    results = []
    for k in stiffnesses:
        step_left = 0.58 + 0.012 * k
        doc = {
            "k_afo": k,
            "status": "complete",
            "periodic": True,
            "global_error": 0.5,
            "anthropometry": ANTHROPOMETRY,
            "gait": gait(step_left, 0.66, 0.35 - 0.004 * k, 0.31, 0.95 + 0.005 * k),
            "trajectory": trajectory(0.95 + 0.005 * k),
            # as the service stores a point on a session's fitted parameters
            "adaptation": {"mode": "minimal", "max_abs_change_pct": 2.0 * k},
        }
        results.append(doc)
    key = {
        "si_step_length": lambda r: r["gait"]["si_step_length_pct"],
        "walking_speed": lambda r: -r["gait"]["walking_speed_m_s"],
    }[objective]
    best = min(results, key=key)
    return {
        "results": results,
        "recommendation": {
            "k_afo": best["k_afo"],
            "objective": objective,
            "reason": f"best {objective.replace('_', ' ')} among {len(results)} periodic gaits",
        },
        "lumped_parameters_source": "mean of 12 feasible cycles of session s-1",
        "adaptation": "minimal",
        "calibration": {"k_afo": 3.4, "periodic": True, "max_abs_change_pct": 21.4},
    }
