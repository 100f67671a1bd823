"""A synthetic IMU session from the forward model: cycles strung together, with their truth.

Each cycle is one ``app.model.cycle.simulate`` pass from an AFO-side toe-off to the next
(seed Fig. 2-3 / Chapter 3 convention: the cycle starts at the instrumented leg's TO), from a
periodic initial state perturbed per cycle, with per-cycle lumped parameters drawn around the
defaults (cycle-to-cycle variability). The AFO-side shank angle and the sensor point (on the
calf, a fraction of the shank below the knee, behind the shank axis) come from the trajectory
and ``app.model.kinematics.body_points``; consecutive cycles are joined by spreading the small
mismatch between one cycle's end and the next one's start (angle, position and their rates)
before the join (smoothstep for the values, a cubic Hermite term for the rates), so the
signals and their rates stay continuous: the shank angle's over the previous cycle's last
double stance, from the other leg's heel strike to the toe-off (at least
:attr:`SynthConfig.min_join_s`), so that everything up to that heel strike is recorded as the
cycle walked it; the sensor position's over the previous stance. (Until 2026-12-13 the angle's
spread began at the AFO heel strike too, which shifted the recorded pitch at the other leg's
heel strike by most of the mismatch, 3-8 deg on the 3.4 N m/deg sessions.) Where no draw
continues from the previous cycle's end (at 6.9 N m/deg many perturbed starts stall in double
stance), that previous cycle is drawn again (:attr:`SynthConfig.max_backtracks`); until
2026-12-23 the unperturbed periodic cycle was used instead, an unchained join that blended 3-10
deg of pitch into the previous stance (11 of 40 cycles of the 1.78 m, 6.9 N m/deg round-trip
session), so that cycle's recorded constraints were not its own. A standing lead-in
precedes the walk; one walk-in and one walk-out cycle are simulated but not listed, so that
every listed cycle is preceded and followed by a swing, as the event rules need. The IMU itself is
:func:`app.imu.synthetic.imu_from_kinematics`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.errors import InputError
from app.imu.session import ImuSession, SessionMetadata
from app.imu.synthetic import ImuNoise, SegmentKinematics, imu_from_kinematics, prepend_standing
from app.progress import ProgressCallback, no_progress

SIDE_INDEX = {"left": 0, "right": 1}


@dataclass(frozen=True)
class SynthConfig:
    """What to simulate and how much it varies from cycle to cycle."""

    stature_m: float
    mass_kg: float
    sex: str
    k_afo_nm_per_deg: float = 0.0
    afo_side: str = "left"
    cycles: int = 40
    seed: int = 0
    sample_rate_hz: float = 100.0
    noise: ImuNoise = field(default_factory=ImuNoise)
    orientation: str | None = "euler"
    standing_s: float = 3.0
    state_sd_deg: float = 1.0
    """SD of the perturbation of each independent initial angle (rates: 5 x this, deg/s)."""
    params_cv: float = 0.05
    """Coefficient of variation of each lumped parameter per cycle."""
    sensor_fraction_below_knee: float = 0.35
    sensor_behind_shank_m: float = 0.05
    max_tries_per_cycle: int = 20
    max_backtracks: int = 200
    """When no draw continues where the previous cycle ended, that cycle is drawn again, up to
    this many times per session; after that the unperturbed periodic cycle is used and its
    join is not chained (reported as ``join_mismatch_deg`` on the cycle before it and counted in
    the truth's ``joins.unchained``). The unlisted walk-in cycle is not drawn again: after it
    the periodic cycle follows, and only the walk-in's own stance takes the blend."""
    initial_state: dict | None = None
    """``{theta_deg, thetadot_deg_s}`` to start from; None runs the model's periodic search."""
    anthropometry: dict | None = None
    """Measured anthropometry (``Anthropometry.to_dict`` form); None: from stature and mass."""
    chain_pitch: bool = True
    """Start each cycle with the AFO shank's pitch and pitch rate where the previous one ended
    (the back knee and its rate set from the perturbed back hip), so that the recorded pitch and
    rate at every toe-off are both cycles' own; the other state entries are drawn around the
    periodic state. False: every entry drawn (the joins then blend a few degrees of mismatch
    into the previous cycle's push-off, and its next-toe-off pitch is not its own)."""
    min_join_s: float = 0.3
    """Shortest stretch (s) before a cycle's end over which the shank-angle mismatch with the
    next cycle's start is spread (the last double stance when it is longer)."""


@dataclass
class SynthResult:
    session: ImuSession
    truth: dict[str, Any]


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def _hermite_rate(u: np.ndarray) -> np.ndarray:
    """u^3 - u^2 on [0, 1]: zero value at both ends, zero slope at 0, unit slope at 1."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * (u - 1.0)


def _join_progress(t: np.ndarray, start_s: float) -> tuple[np.ndarray, float]:
    """(u, span): the blend's progress from ``start_s`` (0) to the end of ``t`` (1), clipped."""
    span = max(float(t[-1]) - start_s, 1e-6)
    return np.clip((t - start_s) / span, 0.0, 1.0), span


def _join_weights(t: np.ndarray, start_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Weights that spread a join's value and rate mismatch over ``t`` from ``start_s`` to the
    end: the value's (smoothstep, 0 -> 1) and the rate's (cubic Hermite, in s)."""
    u, span = _join_progress(t, start_s)
    return _smoothstep(u), span * _hermite_rate(u)


def _join_weight_rates(t: np.ndarray, start_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Time derivatives of :func:`_join_weights` (1/s and dimensionless), so that a blended
    angle's rate is blended consistently: 6u(1-u)/span and 3u^2 - 2u."""
    u, span = _join_progress(t, start_s)
    return 6.0 * u * (1.0 - u) / span, u * (3.0 * u - 2.0)


def _start_rate(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Second-order one-sided derivative of x at t[0]."""
    return np.gradient(x[:3], t[:3], axis=0, edge_order=2)[0]


def _end_rate(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Second-order one-sided derivative of x at t[-1]."""
    return np.gradient(x[-3:], t[-3:], axis=0, edge_order=2)[-1]


def _shank_and_sensor(
    anth: Any, traj: dict, side: int, cfg: SynthConfig, body_points: Callable
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t_s, shank absolute angle deg, its rate deg/s, sensor xy) of the AFO side along one
    trajectory; the rate is the model's own (joint rates), not a derivative of the samples."""
    t = np.asarray(traj["t_s"], dtype=float)
    theta = np.asarray(traj["theta_deg"], dtype=float)
    thetadot = np.asarray(traj["thetadot_deg_s"], dtype=float)
    hip = np.asarray(traj["hip_xy_m"], dtype=float)
    shank = theta[:, 3 * side] - theta[:, 3 * side + 1]  # hip - knee (seed: shank absolute)
    shank_rate = thetadot[:, 3 * side] - thetadot[:, 3 * side + 1]
    name = "left" if side == 0 else "right"
    pts = body_points(anth, theta, hip)
    knee = np.asarray(pts[f"knee_{name}"], dtype=float)
    ankle = np.asarray(pts[f"ankle_{name}"], dtype=float)
    pitch = -np.radians(shank)
    x_dir = np.column_stack([np.cos(pitch), -np.sin(pitch)])
    sensor = (
        knee + cfg.sensor_fraction_below_knee * (ankle - knee) - (cfg.sensor_behind_shank_m * x_dir)
    )
    return t, shank, shank_rate, sensor


def _draw_cycle(
    cfg: SynthConfig, walk: Callable[[Any, Any], dict[str, Any]], anth: Any, prior: Any,
    th0: np.ndarray, td0: np.ndarray, end: dict | None, side: int, rng: np.random.Generator,
) -> dict[str, Any] | None:
    """One complete cycle (``walk(params, initial_state)``) from the periodic state perturbed
    (angles ``state_sd_deg``, rates five times that, the body's prior parameters ``prior``
    by ``params_cv``), its AFO shank continuing ``end``'s pitch and
    rate; smaller perturbations after half the tries and the unperturbed state last. None when
    none of ``max_tries_per_cycle + 1`` draws completes."""
    from app.model.parameters import LUMPED_NAMES, LumpedParameters
    from app.model.state import complete_state

    for attempt in range(cfg.max_tries_per_cycle + 1):
        scale = 1.0 if attempt < cfg.max_tries_per_cycle // 2 else 0.5
        if attempt == cfg.max_tries_per_cycle:
            scale = 0.0
        th = th0 + scale * cfg.state_sd_deg * rng.standard_normal(6)
        td = td0 + scale * 5.0 * cfg.state_sd_deg * rng.standard_normal(6)
        if end is not None:  # the back (AFO) knee continues the previous shank pitch
            b = 3 * side
            th[b + 1] = th[b] + end["theta_deg"][b + 1] - end["theta_deg"][b]
            td[b + 1] = td[b] + end["thetadot_deg_s"][b + 1] - end["thetadot_deg_s"][b]
        values = {
            n: float(getattr(prior, n))
            * math.exp(scale * cfg.params_cv * rng.standard_normal())
            for n in LUMPED_NAMES
        }
        try:
            state = complete_state(anth, th.tolist(), td.tolist(), start_side=cfg.afo_side)
            params = LumpedParameters.from_dict(values)
        except InputError:
            continue
        res = walk(params, state)
        if res.get("status") == "complete":
            res["lumped_parameters"] = values
            return res
    return None


def synthesize_session(
    cfg: SynthConfig,
    *,
    progress: ProgressCallback = no_progress,
    simulate: Callable | None = None,
    body_points: Callable | None = None,
) -> SynthResult:
    """Run ``cfg.cycles`` forward cycles and record them with a calf IMU (see module doc)."""
    from app.model.anthropometry import anthropometry_from_stature
    from app.model.inverse import mid_support_time_s
    from app.model.parameters import DEFAULT_OPTIONS, prior_lumped_parameters

    real_model = simulate is None
    if simulate is None:
        from app.model.cycle import simulate as model_simulate

        simulate = model_simulate
    if body_points is None:
        from app.model.kinematics import body_points as model_body_points

        body_points = model_body_points
    if cfg.afo_side not in SIDE_INDEX:
        raise InputError("afo_side must be left or right", field="afo_side")
    if not 1 <= cfg.cycles <= 2000:
        raise InputError("cycles must be within [1, 2000]", field="cycles")
    side = SIDE_INDEX[cfg.afo_side]
    rng = np.random.default_rng(cfg.seed)
    if cfg.anthropometry is not None:
        from app.model.anthropometry import Anthropometry

        anth = Anthropometry.from_dict(cfg.anthropometry)
    else:
        anth = anthropometry_from_stature(cfg.stature_m, cfg.mass_kg, cfg.sex)

    def walk(params: Any, initial_state: Any) -> dict[str, Any]:
        """One cycle of this body and AFO from the AFO side's toe-off."""
        return simulate(anth, params, k_afo_nm_per_deg=cfg.k_afo_nm_per_deg,
                        afo_side=cfg.afo_side, start_side=cfg.afo_side,
                        initial_state=initial_state).to_dict()

    # the inverse mode's prior for this body (scaled from the pilot's as the shipped model's
    # constants are: ModelOptions.constants_scaling)
    prior = prior_lumped_parameters(anth, DEFAULT_OPTIONS.constants_scaling)
    progress(0.0, "periodic state")
    start: Any = cfg.initial_state  # {theta_deg, thetadot_deg_s}, an InitialState or None
    if start is None and real_model:
        # the prior's periodic state, searched at the model's step alone (coarse_share=0), as
        # the inverse mode's periodic start is: the prior rarely walks, where the two-step
        # search would run both searches, and the synthetic sessions (and docs/inverse.md's
        # figures on them) stay those of the one-step search (docs/model.md 5.8)
        from app.model.search import fast_search

        start = fast_search(anth, prior, k_afo_nm_per_deg=cfg.k_afo_nm_per_deg,
                            afo_side=cfg.afo_side, start_side=cfg.afo_side,
                            coarse_share=0.0).initial_state
    base = walk(prior, start)
    if base.get("status") != "complete":
        raise InputError(
            f"the forward model does not complete a cycle for this subject and AFO "
            f"({base.get('phase')}: {base.get('reason')})",
            field="k_afo",
        )
    th0 = np.asarray(base["initial_state"]["theta_deg"], dtype=float)
    td0 = np.asarray(base["initial_state"]["thetadot_deg_s"], dtype=float)
    pieces: list[dict[str, Any]] = []
    # one walk-in cycle after the standing transition and one walk-out cycle, both unlisted, so
    # that every listed cycle is preceded and followed by a swing, as the event rules need
    n_sim = cfg.cycles + 2
    backtracks_left = cfg.max_backtracks
    unchained = 0
    while len(pieces) < n_sim:
        end = pieces[-1].get("end_state") if pieces and cfg.chain_pitch else None
        res = _draw_cycle(cfg, walk, anth, prior, th0, td0, end, side, rng)
        if res is None and len(pieces) > 1:  # (the walk-in cycle stays)
            if backtracks_left > 0:
                # no walkable cycle starts where the previous one ended: draw that one again
                pieces.pop()
                backtracks_left -= 1
                continue
            unchained += 1  # a listed cycle's stance takes the blend
        pieces.append(base if res is None else res)  # base: the join is not chained
        progress(0.05 + 0.85 * len(pieces) / n_sim, f"cycle {len(pieces)}/{n_sim}")

    # String the cycles together.
    ts: list[np.ndarray] = []
    angs: list[np.ndarray] = []
    rates: list[np.ndarray] = []
    xys: list[np.ndarray] = []
    truth_cycles: list[dict[str, Any]] = []
    t_off = 0.0
    for i, res in enumerate(pieces):
        t, ang, rate, xy = _shank_and_sensor(anth, res["trajectory"], side, cfg, body_points)
        t = t - t[0]
        xy = xy.copy()
        xy[:, 0] += (float(xys[-1][-1, 0]) if xys else 0.0) - xy[0, 0]
        ev = np.asarray(res["events_s"], dtype=float) - float(res["trajectory"]["t_s"][0])
        if ts:
            # remove the duplicated boundary sample and blend the previous stance into ours
            prev_t, prev_ang, prev_rate, prev_xy = ts[-1], angs[-1], rates[-1], xys[-1]
            # (angle, position) and their rates, so that the join is C1: a rate step at the
            # join would be a step in the gyroscope and a spike in the accelerometer (a 1 m/s
            # sensor-velocity mismatch at 100 Hz read as a 12 g "toe-off impact")
            d_ang = ang[0] - prev_ang[-1]
            d_xy = xy[0] - prev_xy[-1]
            dd_ang = rate[0] - prev_rate[-1]
            dd_xy = _start_rate(t, xy) - _end_rate(prev_t, prev_xy)
            # the angle over the last double stance (the pitch at the other leg's heel strike
            # stays the cycle's own), the sensor's position over the whole stance (a velocity
            # mismatch spread over a short stretch would be a large false acceleration)
            join_from = min(truth_cycles[-1]["t_contralateral_heel_strike_s"],
                            prev_t[-1] - cfg.min_join_s)
            w, h = _join_weights(prev_t, join_from)
            angs[-1] = prev_ang + w * d_ang + h * dd_ang
            w_rate, h_rate = _join_weight_rates(prev_t, join_from)
            rates[-1] = prev_rate + w_rate * d_ang + h_rate * dd_ang
            # what the join blended into the previous cycle's recorded shank (its next-toe-off
            # pitch and rate are then this cycle's, not its own; 0 where the pitch is chained)
            truth_cycles[-1]["join_mismatch_deg"] = float(-d_ang)
            truth_cycles[-1]["join_mismatch_deg_s"] = float(-dd_ang)
            w, h = _join_weights(prev_t, truth_cycles[-1]["t_heel_strike_s"])
            xys[-1] = prev_xy + w[:, None] * d_xy + h[:, None] * dd_xy
            ts[-1], angs[-1], xys[-1] = prev_t[:-1], angs[-1][:-1], xys[-1][:-1]
            rates[-1] = rates[-1][:-1]
        ts.append(t + t_off)
        angs.append(ang)
        rates.append(rate)
        xys.append(xy)
        truth_cycles.append(
            {
                "index": i,
                "t_toe_off_s": float(t_off + ev[0]),
                "t_heel_strike_s": float(t_off + ev[1]),
                "t_contralateral_heel_strike_s": float(t_off + ev[3]),
                "t_next_toe_off_s": float(t_off + ev[4]),
                "gait": res.get("gait", {}),
                "initial_state": res.get("initial_state"),
                "lumped_parameters": res.get("lumped_parameters"),
            }
        )
        t_off += float(t[-1])
    kin = SegmentKinematics(
        t_s=np.concatenate(ts),
        shank_angle_deg=np.concatenate(angs),
        sensor_xy_m=np.vstack(xys),
        shank_rate_deg_s=np.concatenate(rates),
    )
    kin = prepend_standing(kin, standing_s=cfg.standing_s)
    truth_cycles = truth_cycles[1 : cfg.cycles + 1]
    for k, c in enumerate(truth_cycles):
        c["index"] = k
    lead = -float(kin.t_s[0])
    pitch_of = lambda at: float(-np.interp(at, kin.t_s, kin.shank_angle_deg))  # noqa: E731
    rate = -kin.angle_rate_deg_s()
    for c in truth_cycles:
        times = (c["t_toe_off_s"], c["t_heel_strike_s"], c["t_next_toe_off_s"])
        c["shank_pitch_deg"] = [pitch_of(x) for x in times]
        c["shank_pitch_rate_deg_s"] = [float(np.interp(x, kin.t_s, rate)) for x in times]
        c["shank_pitch_contralateral_hs_deg"] = pitch_of(c["t_contralateral_heel_strike_s"])
        c["shank_pitch_mid_support_deg"] = pitch_of(
            mid_support_time_s(c["t_heel_strike_s"], c["t_contralateral_heel_strike_s"]))
        for key in ("t_toe_off_s", "t_heel_strike_s", "t_contralateral_heel_strike_s",
                    "t_next_toe_off_s"):
            c[key] = c[key] + lead  # session time starts at the first standing sample
        c["swing_time_s"] = c["t_heel_strike_s"] - c["t_toe_off_s"]
        c["stance_time_s"] = c["t_next_toe_off_s"] - c["t_heel_strike_s"]
    progress(0.95, "IMU")
    meta = SessionMetadata(
        device_serial=f"SYNTH-{cfg.seed}",
        sample_rate_hz=cfg.sample_rate_hz,
        placement="afo_calf",
        side=cfg.afo_side,
        firmware="afogait-synth",
    )
    session = imu_from_kinematics(
        kin,
        sample_rate_hz=cfg.sample_rate_hz,
        noise=cfg.noise,
        rng=np.random.default_rng(cfg.seed + 1),
        orientation=cfg.orientation,
        metadata=meta,
        source_name="synthetic.csv",
    )
    truth = {
        "generator": "afogait synth",
        "subject": {"stature_m": cfg.stature_m, "mass_kg": cfg.mass_kg, "sex": cfg.sex},
        "anthropometry": anth.to_dict(),
        "k_afo_nm_per_deg": cfg.k_afo_nm_per_deg,
        "afo_side": cfg.afo_side,
        "seed": cfg.seed,
        "sample_rate_hz": cfg.sample_rate_hz,
        "standing_lead_in_s": lead,
        "cycles": truth_cycles,
        "summary": _summary(truth_cycles),
        "joins": {"redrawn_cycles": cfg.max_backtracks - backtracks_left,
                  "unchained": int(unchained)},
    }
    progress(1.0, "done")
    return SynthResult(session=session, truth=truth)


def _summary(cycles: list[dict]) -> dict:
    """``summary.gait.<metric>.mean/sd`` like analyze's, over the simulated cycles."""
    try:
        from app.analysis.session import summarize_cycles

        return summarize_cycles(
            [{"index": c["index"], "feasible": True, "gait": c["gait"]} for c in cycles]
        )
    except ImportError:  # pragma: no cover - the analysis package is part of the product
        pass
    gait: dict[str, dict[str, float | None]] = {}
    keys = sorted({k for c in cycles for k, v in c["gait"].items() if isinstance(v, float)})
    for k in keys:
        v = np.array([c["gait"][k] for c in cycles if isinstance(c["gait"].get(k), float)])
        gait[k] = {"mean": float(v.mean()), "sd": float(v.std(ddof=1)) if v.size > 1 else None}
    return {"n_cycles": len(cycles), "gait": gait}


def round_trip_errors(extraction: Any, truth: dict) -> dict[str, Any]:
    """Match detected cycles to the truth by toe-off time and summarise the errors.

    Returns the number matched and the median and max absolute errors of the TO and HS
    times (s), the swing time (s), the shank pitch at TO/HS/next TO (deg) and its rate there
    (deg/s: the inverse mode's 10 deg/s bands; at toe-off the rate changes by 2-8 deg/s per
    ms, so it carries the toe-off's timing error).
    """
    cycles = truth["cycles"]
    to = np.array([c["t_toe_off_s"] for c in cycles])
    rows = []
    for c in extraction.cycles:
        k = int(np.argmin(np.abs(to - c.t_toe_off_s)))
        if abs(to[k] - c.t_toe_off_s) > 0.2:
            continue
        t = cycles[k]
        rows.append(
            [
                c.t_toe_off_s - t["t_toe_off_s"],
                c.t_heel_strike_s - t["t_heel_strike_s"],
                c.swing_time_s - t["swing_time_s"],
                *(np.subtract(c.shank_pitch_deg, t["shank_pitch_deg"])),
                *(np.subtract(c.shank_pitch_rate_deg_s, t["shank_pitch_rate_deg_s"])),
            ]
        )
    names = ["to_s", "hs_s", "swing_s", "pitch_to_deg", "pitch_hs_deg", "pitch_next_to_deg",
             "rate_to_deg_s", "rate_hs_deg_s", "rate_next_to_deg_s"]
    err = np.abs(np.array(rows)) if rows else np.zeros((0, len(names)))
    out: dict[str, Any] = {
        "n_truth": len(cycles),
        "n_detected": len(extraction.cycles),
        "n_matched": len(rows),
    }
    for j, n in enumerate(names):
        out[n] = {
            "median": float(np.median(err[:, j])) if rows else None,
            "max": float(np.max(err[:, j])) if rows else None,
        }
    return out
