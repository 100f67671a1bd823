"""The forward pass over one gait cycle: :func:`simulate` (seed Section 2.2, Fig. 2-3, 2-4).

Inputs in the interface units (m, kg, N m/deg, deg, deg/s); the compiled kernel
(:mod:`app.model.kernel`) works in SI/radians. The result's :meth:`SimulationResult.to_dict`
is exactly the ``afogait simulate --json`` document (issue 2 contract).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.errors import InputError
from app.model import kernel as K  # noqa: N812
from app.model.anthropometry import Anthropometry
from app.model.gait import error_vectors, global_error, symmetry_indices_pct, walking_speeds_m_s
from app.model.parameters import LumpedParameters, ModelOptions, default_lumped_parameters
from app.model.params_vector import parameter_vector
from app.model.state import InitialState, complete_state, initial_state_front_leg_straight

AFO_SIDES = ("left", "right", "none")
K_AFO_RANGE_NM_PER_DEG = (0.0, 20.0)
OUTPUT_DT_RANGE_S = (0.001, 0.1)

DEFAULT_REDUCED_STATE = {
    "front_hip_deg": 5.3033,
    "back_hip_deg": -16.4633,
    "back_knee_deg": 24.7708,
    "front_hip_rate_deg_s": -40.0616,
    "back_hip_rate_deg_s": 289.8922,
    "back_knee_rate_deg_s": 450.9124,
}
"""Documented fallback initial state: the pilot's periodic no-AFO state found by the fast search
with the default model (E = 0.49, docs/model.md 5.5); used by the benchmarks and by callers that
want a complete cycle without running a search."""


def gait_of_results(RES: np.ndarray, start_side: str) -> dict[str, np.ndarray]:
    """The timing and step outputs of complete cycles' kernel rows (n x ``K.NRES``), one array
    per output: step lengths (heel to heel, ``K.R_SL``), swing, stance and double-stance times
    from the five events (Fig. 2-3: the start leg swings t0..t1 and stands t1..t4, the other
    swings t2..t3 and, periodically, stands t3..t4 and t0..t2), the cycle time, the walking
    speed and the two symmetry indices (Eq. 3-1). The forward pass's ``gait`` and the
    search's spread of periodic gaits (:func:`app.model.search.fast_search`) both use it."""
    t = RES[:, K.R_T:K.R_T + 5]
    sl_left, sl_right = RES[:, K.R_SL], RES[:, K.R_SL + 1]
    sw_start, sw_other = t[:, 1] - t[:, 0], t[:, 3] - t[:, 2]
    st_start = t[:, 4] - t[:, 1]
    st_other = (t[:, 4] - t[:, 3]) + (t[:, 2] - t[:, 0])
    if start_side == "right":
        sw_r, sw_l, st_r, st_l = sw_start, sw_other, st_start, st_other
    else:
        sw_l, sw_r, st_l, st_r = sw_start, sw_other, st_start, st_other
    cycle = t[:, 4] - t[:, 0]
    return {
        "step_length_left_m": sl_left,
        "step_length_right_m": sl_right,
        "swing_time_left_s": sw_l,
        "swing_time_right_s": sw_r,
        "stance_time_left_s": st_l,
        "stance_time_right_s": st_r,
        "double_stance_1_s": t[:, 2] - t[:, 1],
        "double_stance_2_s": t[:, 4] - t[:, 3],
        "cycle_time_s": cycle,
        "walking_speed_m_s": walking_speeds_m_s(sl_left, sl_right, cycle),
        "si_step_length_pct": symmetry_indices_pct(sl_right, sl_left),
        "si_swing_time_pct": symmetry_indices_pct(sw_r, sw_l),
    }


def phase_names(start_side: str) -> tuple[str, str, str, str]:
    """Labels of the four phases of a cycle that starts at ``start_side``'s toe-off."""
    other = "left" if start_side == "right" else "right"
    return (
        f"swing_{start_side}",
        f"double_stance_{start_side}_front",
        f"swing_{other}",
        f"double_stance_{other}_front",
    )


def _clean(x: Any) -> Any:
    """NaN/inf -> None, numpy -> python, recursively (the JSON has no NaN)."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


@dataclass
class SimulationResult:
    """One forward pass (see :func:`simulate`)."""

    status: str
    phase: str | None
    reason: str | None
    anthropometry: Anthropometry
    params: LumpedParameters
    k_afo_nm_per_deg: float
    afo_side: str
    start_side: str
    options: ModelOptions
    initial_state: InitialState
    events_s: list[float | None]
    end_theta_deg: np.ndarray | None
    end_thetadot_deg_s: np.ndarray | None
    e_theta_deg: np.ndarray | None
    e_thetadot_deg_s: np.ndarray | None
    global_error: float | None
    gait: dict[str, Any]
    diagnostics: dict[str, Any]
    t_s: np.ndarray = field(repr=False)
    theta_deg: np.ndarray = field(repr=False)
    thetadot_deg_s: np.ndarray = field(repr=False)
    phase_labels: list[str] = field(repr=False)
    hip_xy_m: np.ndarray = field(repr=False)
    vertical_force_n: np.ndarray = field(repr=False)
    periodic: bool | None = None
    """The periodic-state search's verdict on this cycle (:func:`simulate` without an initial
    state: :attr:`closes_periodically`); None when no search ran (an explicit initial state)."""

    @property
    def complete(self) -> bool:
        return self.status == "complete"

    @property
    def closes_periodically(self) -> bool:
        """Whether this pass is a periodic gait: a complete cycle with global error E <=
        :data:`app.model.search.PERIODIC_E_MAX`, judged on this pass itself (the search's own E
        can differ slightly: its state goes through degrees), as a what-if point is."""
        from app.model.search import PERIODIC_E_MAX

        return bool(self.complete and self.global_error is not None
                    and self.global_error <= PERIODIC_E_MAX)

    def to_dict(self, *, include_trajectory: bool = True) -> dict[str, Any]:
        """The ``afogait simulate --json`` document."""
        d: dict[str, Any] = {
            "status": self.status,
            "phase": self.phase,
            "reason": self.reason,
            "anthropometry": self.anthropometry.to_dict(),
            "lumped_parameters": self.params.to_dict(),
            "lumped_unit": self.options.lumped_unit,
            "k_afo_nm_per_deg": self.k_afo_nm_per_deg,
            "afo_side": self.afo_side,
            "start_side": self.start_side,
            "initial_state": self.initial_state.to_dict(),
            "end_state": None
            if self.end_theta_deg is None
            else {
                "theta_deg": self.end_theta_deg,
                "thetadot_deg_s": self.end_thetadot_deg_s,
            },
            "error_vectors": None
            if self.e_theta_deg is None
            else {"e_theta_deg": self.e_theta_deg, "e_thetadot_deg_s": self.e_thetadot_deg_s},
            "global_error": self.global_error,
            "periodic": self.periodic,
            "events_s": self.events_s,
            "event_names": ["toe_off", "heel_strike", "toe_off", "heel_strike", "toe_off"],
            "phase_names": list(phase_names(self.start_side)),
            "gait": self.gait,
            "diagnostics": self.diagnostics,
            "options": self.options.to_dict(),
        }
        if include_trajectory:
            d["trajectory"] = {
                "t_s": self.t_s,
                "theta_deg": self.theta_deg,
                "thetadot_deg_s": self.thetadot_deg_s,
                "phase": self.phase_labels,
                "hip_xy_m": self.hip_xy_m,
            }
        return _clean(d)


def validate_common(k_afo_nm_per_deg: Any, afo_side: Any, start_side: Any) -> float:
    """Check the AFO and side inputs; returns k_afo as float."""
    lo, hi = K_AFO_RANGE_NM_PER_DEG
    try:
        k = float(k_afo_nm_per_deg)
    except (TypeError, ValueError):
        raise InputError(f"must be a number in [{lo:g}, {hi:g}] Nm/deg", field="k_afo") from None
    if not math.isfinite(k) or not lo <= k <= hi:
        raise InputError(
            f"{k_afo_nm_per_deg!r} is outside the allowed range [{lo:g}, {hi:g}] Nm/deg",
            field="k_afo",
        )
    if afo_side not in AFO_SIDES:
        raise InputError(f"{afo_side!r} is not one of 'left', 'right', 'none'", field="afo_side")
    if start_side not in ("left", "right"):
        raise InputError(f"{start_side!r} is not one of 'left', 'right'", field="start_side")
    if afo_side == "none" and k != 0.0:
        raise InputError("k_afo must be 0 when afo_side is 'none'", field="k_afo")
    return k


def coerce_initial_state(
    anthropometry: Anthropometry, initial_state: Any, start_side: str
) -> InitialState:
    """InitialState or {theta_deg, thetadot_deg_s} -> InitialState (dependents recomputed)."""
    if isinstance(initial_state, InitialState):
        if initial_state.start_side != start_side:
            raise InputError(
                f"initial state is for start_side {initial_state.start_side!r}, not "
                f"{start_side!r}",
                field="start_side",
            )
        return initial_state
    if not isinstance(initial_state, dict):
        raise InputError("must be an object {theta_deg: [6], thetadot_deg_s: [6]}",
                         field="initial")
    unknown = sorted(set(initial_state) - {"theta_deg", "thetadot_deg_s"})
    if unknown:
        raise InputError(f"unknown key(s) {', '.join(unknown)}; allowed: theta_deg, "
                         "thetadot_deg_s", field=unknown[0])
    for key in ("theta_deg", "thetadot_deg_s"):
        if key not in initial_state:
            raise InputError("missing", field=key)
    return complete_state(
        anthropometry,
        initial_state["theta_deg"],
        initial_state["thetadot_deg_s"],
        start_side=start_side,
    )


def default_initial_state(anthropometry: Anthropometry, start_side: str) -> InitialState:
    """The documented fallback state :data:`DEFAULT_REDUCED_STATE`."""
    return initial_state_front_leg_straight(
        anthropometry, start_side=start_side, **DEFAULT_REDUCED_STATE
    )


def simulate(
    anthropometry: Anthropometry,
    params: LumpedParameters | None = None,
    *,
    k_afo_nm_per_deg: float = 0.0,
    afo_side: str = "none",
    start_side: str = "right",
    initial_state: InitialState | dict | None = None,
    output_dt_s: float = 0.005,
    options: ModelOptions | None = None,
) -> SimulationResult:
    """One gait cycle from ``start_side``'s toe-off (seed Fig. 2-3), never raising for a gait
    that does not complete (status "incomplete" with phase and reason).

    ``params`` None: the body's defaults (:func:`default_lumped_parameters`);
    ``initial_state`` None: the periodic-state search of :mod:`app.model.search`, whose verdict
    the result's ``periodic`` carries (:attr:`SimulationResult.closes_periodically`); with an
    explicit ``initial_state`` no search runs and ``periodic`` is None."""
    params = params or default_lumped_parameters(anthropometry)
    options = options or ModelOptions()
    k = validate_common(k_afo_nm_per_deg, afo_side, start_side)
    try:
        odt = float(output_dt_s)
    except (TypeError, ValueError):
        raise InputError("must be a number", field="output_dt_s") from None
    if not OUTPUT_DT_RANGE_S[0] <= odt <= OUTPUT_DT_RANGE_S[1]:
        raise InputError(
            f"{output_dt_s!r} is outside [{OUTPUT_DT_RANGE_S[0]}, {OUTPUT_DT_RANGE_S[1]}] s",
            field="output_dt_s",
        )
    if initial_state is None:
        from app.model.search import find_periodic_state

        found = find_periodic_state(
            anthropometry, params, k_afo_nm_per_deg=k, afo_side=afo_side,
            start_side=start_side, options=options,
        )
        result = run_forward(anthropometry, params, found.initial_state, k_afo_nm_per_deg=k,
                             afo_side=afo_side, output_dt_s=odt, options=options)
        result.periodic = result.closes_periodically
        return result
    init = coerce_initial_state(anthropometry, initial_state, start_side)
    return run_forward(anthropometry, params, init, k_afo_nm_per_deg=k, afo_side=afo_side,
                       output_dt_s=odt, options=options)


def run_forward(
    anthropometry: Anthropometry,
    params: LumpedParameters,
    init: InitialState,
    *,
    k_afo_nm_per_deg: float,
    afo_side: str,
    output_dt_s: float = 0.005,
    options: ModelOptions,
) -> SimulationResult:
    """The forward pass from a complete :class:`InitialState` (inputs already validated)."""
    start_side = init.start_side
    P = parameter_vector(anthropometry, params, k_afo_nm_per_deg=k_afo_nm_per_deg,
                         afo_side=afo_side, options=options)
    th0 = np.radians(np.asarray(init.theta_deg, float))
    thd0 = np.radians(np.asarray(init.thetadot_deg_s, float))
    nmax = int(4 * options.max_phase_time_s / options.dt_s) + 400
    rt = np.zeros(nmax)
    rth = np.zeros((nmax, 6))
    rthd = np.zeros((nmax, 6))
    rhip = np.zeros((nmax, 2))
    rph = np.zeros(nmax, np.int64)
    rf = np.zeros((nmax, 2))
    res = np.zeros(K.NRES)
    K.run_cycle(P, th0, thd0, 1 if start_side == "right" else 0, rt, rth, rthd, rhip, rph, rf,
                res)
    return result_from_kernel(anthropometry, params, init, res, rt, rth, rthd, rhip, rph, rf,
                              k_afo_nm_per_deg=k_afo_nm_per_deg, afo_side=afo_side,
                              output_dt_s=output_dt_s, options=options)


def result_from_kernel(
    anthropometry: Anthropometry,
    params: LumpedParameters,
    init: InitialState,
    res: np.ndarray,
    rt: np.ndarray,
    rth: np.ndarray,
    rthd: np.ndarray,
    rhip: np.ndarray,
    rph: np.ndarray,
    rf: np.ndarray,
    *,
    k_afo_nm_per_deg: float,
    afo_side: str,
    output_dt_s: float,
    options: ModelOptions,
) -> SimulationResult:
    """Assemble the result (gait outputs, error vectors, resampled trajectory)."""
    start_side = init.start_side
    names = phase_names(start_side)
    complete = res[K.R_STATUS] == 1.0
    n = int(res[K.R_NREC])
    events = [None if not np.isfinite(x) else float(x) for x in res[K.R_T:K.R_T + 5]]
    # ---- trajectory resampled on a uniform grid (its last step 0.5-1.5 x output_dt_s) ----
    if n >= 2:
        t_rec = rt[:n]
        t_end = t_rec[-1]
        t_out = np.arange(0.0, t_end + 1e-12, output_dt_s)
        if t_out[-1] < t_end - 1e-9:
            # end on the record's last instant (t4 for a complete cycle, whose end state the
            # kernel records), moving the last grid point there when it is closer than half
            # a step: no sliver of an interval for a numerical derivative to blow up
            if len(t_out) > 1 and t_end - t_out[-1] < 0.5 * output_dt_s:
                t_out[-1] = t_end
            else:
                t_out = np.append(t_out, t_end)
        th_out = np.stack([np.interp(t_out, t_rec, rth[:n, i]) for i in range(6)], axis=1)
        thd_out = np.stack([np.interp(t_out, t_rec, rthd[:n, i]) for i in range(6)], axis=1)
        hip_out = np.stack([np.interp(t_out, t_rec, rhip[:n, i]) for i in range(2)], axis=1)
        f_out = np.stack([np.interp(t_out, t_rec, rf[:n, i]) for i in range(2)], axis=1)
        idx = np.clip(np.searchsorted(t_rec, t_out, side="right") - 1, 0, n - 1)
        labels = [names[int(rph[i])] for i in idx]
    else:
        t_out = np.zeros(1)
        th_out = np.asarray(init.theta_deg, float)[None, :].copy()
        thd_out = np.asarray(init.thetadot_deg_s, float)[None, :].copy()
        th_out = np.radians(th_out)
        thd_out = np.radians(thd_out)
        hip_out = np.zeros((1, 2))
        f_out = np.zeros((1, 2))
        labels = [names[0]]
    th_out = np.degrees(th_out)
    thd_out = np.degrees(thd_out)
    # ---- gait outputs ----
    sl_left, sl_right = float(res[K.R_SL]), float(res[K.R_SL + 1])
    gait: dict[str, Any] = dict.fromkeys(
        ("step_length_left_m", "step_length_right_m", "swing_time_left_s", "swing_time_right_s",
         "stance_time_left_s", "stance_time_right_s", "double_stance_1_s", "double_stance_2_s",
         "cycle_time_s", "walking_speed_m_s", "si_step_length_pct", "si_swing_time_pct",
         "energy_j", "torque_impulse_nms", "step_length_over_stature_left",
         "step_length_over_stature_right", "hip_displacement_m"))
    end_th = end_thd = e = ed = None
    E = None
    if complete:
        gait.update({k: float(v[0]) for k, v in gait_of_results(res[None, :], start_side).items()})
        gait.update(
            energy_j=float(res[K.R_WORK]),
            torque_impulse_nms=float(res[K.R_IMPULSE]),
            step_length_over_stature_left=sl_left / anthropometry.stature_m,
            step_length_over_stature_right=sl_right / anthropometry.stature_m,
            hip_displacement_m=float(res[K.R_HIPDX]),
        )
        end_th = np.degrees(res[K.R_TH_END:K.R_TH_END + 6])
        end_thd = np.degrees(res[K.R_THD_END:K.R_THD_END + 6])
        e, ed = error_vectors(init.theta_deg, init.thetadot_deg_s, end_th, end_thd)
        E = global_error(e, ed)
        rom = th_out.max(axis=0) - th_out.min(axis=0)
        gait["rom_deg"] = rom
        gait["peak_theta_deg"] = {"max": th_out.max(axis=0), "min": th_out.min(axis=0)}
    diagnostics = {
        "transition_residual_deg": math.degrees(res[K.R_RESID_TH]),
        "transition_residual_deg_s": math.degrees(res[K.R_RESID_THD]),
        "min_front_vertical_force_n": float(res[K.R_MINFRONT])
        if res[K.R_MINFRONT] < 1e8 else None,
        "min_front_vertical_force_per_double_stance_n": [
            float(x) if x < 1e8 else None for x in res[K.R_STEPFRONTMIN:K.R_STEPFRONTMIN + 2]
        ],
        "min_swing_toe_clearance_m": float(res[K.R_MINCLEAR]) if res[K.R_MINCLEAR] < 1e8
        else None,
        "foot_flat_s": [float(x) for x in res[K.R_TFF:K.R_TFF + 2]],
        # [left, right]; null for a strike the pass did not reach
        "heel_height_before_strike_m": [
            float(x) if math.isfinite(x) else None
            for x in res[K.R_HS_HEEL_PRE:K.R_HS_HEEL_PRE + 2]
        ],
        "vertical_force_n": {"front_or_stance": f_out[:, 0], "back_toe": f_out[:, 1]},
    }
    phase_idx = int(res[K.R_PHASE])
    reason_code = int(res[K.R_REASON])
    status = "complete" if complete else "incomplete"
    phase = None
    reason = None
    if not complete:
        phase = "initial" if phase_idx < 0 else names[phase_idx]
        reason = K.REASONS.get(reason_code, "unknown")
    return SimulationResult(
        status=status,
        phase=phase,
        reason=reason,
        anthropometry=anthropometry,
        params=params,
        k_afo_nm_per_deg=k_afo_nm_per_deg,
        afo_side=afo_side,
        start_side=start_side,
        options=options,
        initial_state=init,
        events_s=events,
        end_theta_deg=end_th,
        end_thetadot_deg_s=end_thd,
        e_theta_deg=e,
        e_thetadot_deg_s=ed,
        global_error=E,
        gait=gait,
        diagnostics=diagnostics,
        t_s=t_out,
        theta_deg=th_out,
        thetadot_deg_s=thd_out,
        phase_labels=labels,
        hip_xy_m=hip_out,
        vertical_force_n=f_out,
    )
