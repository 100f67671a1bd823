"""Fixture documents in the API's shapes for the dashboard tests that run without the service.

The joint-angle curves are a smooth kinematic walking pattern made up for the UI tests (not a
model output): right toe-off starts the cycle, phases SW, DS, SS, DS of the right leg.
"""

from __future__ import annotations

import math

from app.analysis.session import BASIS_NOTES, summary_basis

ANTHROPOMETRY = {
    "upper_leg_m": 0.41, "lower_leg_m": 0.40, "ankle_height_m": 0.07, "foot_length_m": 0.22,
    "heel_length_m": 0.05, "upper_leg_kg": 9.0, "lower_leg_kg": 3.0, "foot_kg": 1.0,
    "upper_body_kg": 42.4,
}
PHASE_ENDS = (("SW", 0.32), ("DS", 0.48), ("SS", 0.79), ("DS", 0.95))


def _phase(t: float) -> str:
    for name, end in PHASE_ENDS:
        if t <= end + 1e-9:
            return name
    return PHASE_ENDS[-1][0]


def _leg(u: float) -> tuple[float, float, float]:
    """(hip, knee, ankle) in degrees at fraction u of a leg's own cycle, u = 0 at toe-off."""
    swing = 0.34
    if u < swing:
        s = u / swing
        hip = -20 + 42 * (1 - math.cos(math.pi * s)) / 2
        knee = 62 * math.sin(math.pi * min(1.0, s * 1.3)) ** 2 if s < 0.77 else 4 * (1 - s)
        ankle = -12 + 14 * s
    else:
        s = (u - swing) / (1 - swing)
        hip = 22 - 42 * s
        knee = 8 * math.sin(math.pi * s)
        ankle = 2 + 10 * math.sin(math.pi * s) - 14 * max(0.0, s - 0.8) / 0.2
    return hip, knee, ankle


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
        hip_xy.append([speed_m_s * t, 0.86 + 0.015 * math.cos(4 * math.pi * u)])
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
