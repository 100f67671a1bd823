"""Round trip of the inverse mode on synthetic sessions, and the seed's Table 3-5 conditions.

    .venv/bin/python scripts/make_inverse_figures.py [--cycles 40] [--workers 2] [--quick]

1. For 3 anthropometries x 3 AFO stiffnesses: ``app.imu.forward.synthesize_session`` (the
   forward model with per-cycle initial states and lumped parameters varied, BNO055-class
   noise) -> CSV -> ``app.analysis.session.analyze_session`` -> compare the session summary
   and every matched cycle with the truth. Writes ``docs/figures/inverse_roundtrip.json`` and
   the predicted-vs-true scatter plots ``docs/figures/inverse_scatter_*.png``.
2. Each condition of the seed's Table 3-5 as one cycle's constraints (Table 3-4 anthropometry,
   the condition's AFO stiffness on the left) -> ``solve_cycle`` -> forward pass; compared with
   Table 3-8 in ``docs/figures/inverse_table_3_8.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.analysis.session import analyze_session  # noqa: E402
from app.imu.forward import SynthConfig, synthesize_session  # noqa: E402
from app.imu.synthetic import session_to_csv  # noqa: E402
from app.model.anthropometry import Anthropometry  # noqa: E402
from app.model.inverse import CycleTargets, simulate_solution, solve_cycle  # noqa: E402

FIGURES = ROOT / "docs" / "figures"
TABLES = ROOT / "tests" / "unit" / "inverse" / "data" / "chapter3_tables.json"

SUBJECTS = [
    {"stature_m": 1.78, "mass_kg": 68.4, "sex": "male"},
    {"stature_m": 1.62, "mass_kg": 56.0, "sex": "female"},
    {"stature_m": 1.90, "mass_kg": 95.0, "sex": "male"},
    # a fourth body: the model walks no no-AFO session for the 1.90 m one (docs/inverse.md)
    {"stature_m": 1.70, "mass_kg": 62.0, "sex": "female"},
]
STIFFNESSES_NM_PER_DEG = [0.0, 3.4, 6.9]
SESSION_METRICS = [
    "step_length_left_m",
    "step_length_right_m",
    "swing_time_left_s",
    "swing_time_right_s",
    "si_step_length_pct",
    "walking_speed_m_s",
]
TARGETS = {
    "step_length_left_m": 0.03,
    "step_length_right_m": 0.03,
    "swing_time_left_s": 0.01,
    "swing_time_right_s": 0.01,
    "si_step_length_pct": 3.0,
    "walking_speed_m_s": 0.05,
}


def seed_side_from_model(lumped_model: dict, afo_side: str) -> dict:
    """``app.model`` left/right numbering -> Table 3-1's (side 1 = AFO side); defaults filled."""
    from app.model.inverse import seed_side_to_model
    from app.model.parameters import LumpedParameters

    full = {**LumpedParameters().to_dict(), **lumped_model}
    return seed_side_to_model(full, afo_side)  # the swap is its own inverse


def ideal_constraints(truth: dict, *, contralateral: bool = True) -> list[dict]:
    """Each truth cycle's constraints as a perfect IMU would measure them on that cycle alone:
    the cycle re-simulated from its own initial state and parameters, events t0/t1/t4, shank
    pitch and joint-rate pitch rate at t0, at t1 as the solver defines it (the mean of the
    states either side of the heel-strike impact, ``ModelEvaluator.hs_rate_mode``), and at t4.

    (``afogait synth`` strings non-periodic model cycles together by blending each cycle's end
    into the next one's start over its stance, so the *session's* pitch rate at a cycle's next
    toe-off is the next cycle's, not its own: a constraint no model cycle can meet exactly.)

    The pitch and rate at t4 are the kernel's state at the toe-off event itself (the solver's
    own definition, ``ModelEvaluator``): the 1 ms trajectory's last sample precedes t4 by up to
    1.6 ms, and the shank accelerates there at up to 16 000 deg/s^2 on long-stance cycles, so
    that sample's rate was up to 32 deg/s off the model's value at t4 (measured on the pilot
    session, 3.4 Nm/deg).

    With ``contralateral`` each cycle also carries ``double_stance_2_s`` (model t4 - t3, the
    other leg's heel strike to the AFO toe-off) and ``shank_pitch_contralateral_hs_deg`` (the
    AFO shank's pitch at t3) and ``shank_pitch_mid_support_deg`` (the AFO shank's pitch
    halfway from t1 to t3): the optional seventh, eighth and ninth constraints, exact here as
    the other six are."""
    from dataclasses import replace

    from app.model.anthropometry import Anthropometry as Anth
    from app.model.cycle import simulate
    from app.model.inverse import (
        LUMPED_NAMES,
        PRE_TOE_OFF_S,
        CycleTargets,
        ModelEvaluator,
        mid_support_time_s,
    )
    from app.model.parameters import LumpedParameters

    anth = Anth.from_dict(truth["anthropometry"])
    out = []
    for c in truth["cycles"]:
        res = simulate(
            anth,
            LumpedParameters.from_dict(c["lumped_parameters"] or {}),
            k_afo_nm_per_deg=truth["k_afo_nm_per_deg"],
            afo_side=truth["afo_side"],
            start_side=truth["afo_side"],
            initial_state=c["initial_state"],
            output_dt_s=0.001,
        )
        if not res.complete:
            continue
        d = res.to_dict()
        side = 0 if truth["afo_side"] == "left" else 1
        t = np.asarray(d["trajectory"]["t_s"])
        th = np.asarray(d["trajectory"]["theta_deg"])
        thd = np.asarray(d["trajectory"]["thetadot_deg_s"])
        pitch = th[:, 3 * side + 1] - th[:, 3 * side]
        rate = thd[:, 3 * side + 1] - thd[:, 3 * side]
        t0, t1, _, t3, t4 = d["events_s"]
        i1 = int(np.searchsorted(t, t1 - 1e-9))
        st, lp = c["initial_state"], c["lumped_parameters"] or {}
        x = [st["theta_deg"][3 * side], st["theta_deg"][3 * side + 2],
             st["thetadot_deg_s"][3 * side], st["thetadot_deg_s"][3 * side + 2]]
        seed_lp = seed_side_from_model(lp, truth["afo_side"])
        x += [seed_lp[n] for n in LUMPED_NAMES]
        p3 = float(np.interp(t3, t, pitch))
        pm = float(np.interp(mid_support_time_s(t1, t3), t, pitch))
        probe = CycleTargets(t1 - t0, t4 - t1, (pitch[0], pitch[i1], pitch[-1]),
                             (rate[0], rate[i1], rate[-1]), double_stance_2_s=t4 - t3,
                             shank_pitch_contralateral_hs_deg=p3,
                             shank_pitch_mid_support_deg=pm)
        ev = ModelEvaluator(anth, probe, k_afo_nm_per_deg=truth["k_afo_nm_per_deg"],
                            afo_side=truth["afo_side"])
        at_events = ev(np.array([x]))
        p1, r1 = pitch[i1], rate[i1]
        if at_events.complete[0]:
            # the solver's own definitions at t1 (the mean of the states either side of the
            # heel-strike impact, ``hs_rate_mode``) and at t4 (the toe-off event itself)
            p1, r1, pitch[-1], rate[-1] = at_events.features[0, 2:6]
            p3 = float(at_events.features[0, 7])  # the kernel's state at the impact
            pm = float(at_events.features[0, 8])  # the solver's records
        pre: dict = {}
        if PRE_TOE_OFF_S is not None:
            # the t2 readings PRE_TOE_OFF_S before the toe-off, as the solver reads them (its
            # step records at t1 + stance - dt); from the 1 ms trajectory if the run fails
            at = t4 - PRE_TOE_OFF_S
            pre = {"dt_s": PRE_TOE_OFF_S, "shank_pitch_deg": float(np.interp(at, t, pitch)),
                   "shank_pitch_rate_deg_s": float(np.interp(at, t, rate))}
            probe_pre = replace(probe, pre_toe_off_s=PRE_TOE_OFF_S,
                                shank_pitch_pre_toe_off_deg=pre["shank_pitch_deg"],
                                shank_pitch_rate_pre_toe_off_deg_s=pre["shank_pitch_rate_deg_s"])
            before = ModelEvaluator(anth, probe_pre, k_afo_nm_per_deg=truth["k_afo_nm_per_deg"],
                                    afo_side=truth["afo_side"])(np.array([x]))
            if before.complete[0]:
                pre["shank_pitch_deg"], pre["shank_pitch_rate_deg_s"] = (
                    float(v) for v in before.features[0, 4:6])
        out.append(
            {
                "index": c["index"],
                "t_toe_off_s": c["t_toe_off_s"],
                "t_heel_strike_s": c["t_heel_strike_s"],
                "t_next_toe_off_s": c["t_next_toe_off_s"],
                "swing_time_s": t1 - t0,
                "stance_time_s": t4 - t1,
                "shank_pitch_deg": [pitch[0], p1, pitch[-1]],
                "shank_pitch_rate_deg_s": [rate[0], r1, rate[-1]],
                "quality": {"source": "ideal"},
                **({"double_stance_2_s": t4 - t3, "shank_pitch_contralateral_hs_deg": p3,
                    "shank_pitch_mid_support_deg": pm} if contralateral else {}),
                **({"pre_toe_off": pre} if pre else {}),
            }
        )
    return out


PER_CYCLE_METRICS = [*SESSION_METRICS, "swing_pct_left", "swing_pct_right"]
"""Per-cycle comparisons: the session metrics plus each side's swing time in % of the cycle
(the unit of the seed's per-cycle swing-time RMSE, 2 %)."""


def _with_swing_pct(gait: dict) -> dict:
    out = dict(gait)
    cycle = gait.get("cycle_time_s")
    for side in ("left", "right"):
        sw = gait.get(f"swing_time_{side}_s")
        out[f"swing_pct_{side}"] = None if sw is None or not cycle else 100.0 * sw / cycle
    return out


def compare(result: dict, truth: dict) -> dict:
    """Session-mean errors and per-cycle pairs of an analysis against the truth.

    ``session_error``: the summary's mean (feasible cycles only, the exclusion rule) minus the
    truth's mean over every truth cycle, what a clinician's number is judged by.
    ``matched_error``: the same over the matched feasible cycles only (predicted minus true of
    the same cycles), which separates the solver's error from the exclusion's selection."""
    summary = result["summary"]
    session_errors = {}
    for m in SESSION_METRICS:
        pred = summary["gait"].get(m, {}).get("mean")
        true = truth["summary"]["gait"].get(m, {}).get("mean")
        session_errors[m] = None if pred is None or true is None else pred - true
    to_true = np.array([c["t_toe_off_s"] for c in truth["cycles"]])
    pairs = []
    for c in result["cycles"]:
        if not c["feasible"] or c.get("t_toe_off_s") is None:
            continue
        k = int(np.argmin(np.abs(to_true - c["t_toe_off_s"])))
        if abs(to_true[k] - c["t_toe_off_s"]) > 0.1:
            continue
        pairs.append({"pred": _with_swing_pct(c["gait"]),
                      "true": _with_swing_pct(truth["cycles"][k]["gait"])})
    per_cycle = {}
    matched = {}
    for m in PER_CYCLE_METRICS:
        ok = [p for p in pairs if p["pred"].get(m) is not None and p["true"].get(m) is not None]
        d = [p["pred"][m] - p["true"][m] for p in ok]
        per_cycle[m] = {
            "rmse": float(math.sqrt(np.mean(np.square(d)))) if d else None,
            "pairs": [[p["true"][m], p["pred"][m]] for p in ok],
        }
        matched[m] = float(np.mean(d)) if d else None
    times = [c["solver"]["wall_time_s"] for c in result["cycles"]]
    return {
        "n_cycles": summary["n_cycles"],
        "n_feasible": summary["n_feasible"],
        "n_matched": len(pairs),
        "session_error": session_errors,
        "matched_error": matched,
        "within_target": {
            m: (e is not None and abs(e) <= TARGETS[m]) for m, e in session_errors.items()
        },
        "per_cycle": per_cycle,
        "pred_mean": {m: summary["gait"].get(m, {}).get("mean") for m in SESSION_METRICS},
        "solve_s_median": float(np.median(times)) if times else None,
    }


def _tag(subject: dict, k_afo: float) -> str:
    return f"{subject['stature_m']:.2f}_{subject['sex']}_{k_afo:g}"


def recompare(rows: list[dict], dump: Path) -> list[dict]:
    """Rebuild every row's comparisons from the ``--dump`` files of the run that made it (the
    truth, the constraints and both analyses), keeping its timings and commit stamp."""
    out = []
    for r in rows:
        path = dump / f"{_tag(r['subject'], r['k_afo_nm_per_deg'])}.json"
        if "error" in r or not path.exists():
            out.append(r)
            continue
        d = json.loads(path.read_text())
        r = dict(r)
        r["ideal"] = compare(d["ideal"], d["truth"])
        r["pipeline"] = compare(d["pipeline"], d["truth"]) if d.get("pipeline") else None
        out.append(r)
    return out


def round_trip(
    subject: dict, k_afo: float, *, cycles: int, workers: int, seed: int, pipeline: bool = True,
    dump: Path | None = None, contralateral: bool = True, sample_rate_hz: float = 100.0,
    solver_seed: int = 0, reuse_dump: bool = False, options: Any = None,
) -> dict:
    """One synthetic session through the inverse mode twice: from the IMU pipeline's
    constraints (``analyze_session`` on the CSV) and from ideal per-cycle constraints
    (:func:`ideal_constraints`, isolating the inverse solver); both compared with the truth.
    ``solver_seed`` is the inverse solver's seed (the synthesiser's is ``seed``); with
    ``reuse_dump`` the session and its truth are read back from ``dump`` when a previous run
    wrote them there (the synthesiser is deterministic, so this only saves its time)."""
    from app.analysis.session import analyze_cycles
    cfg = SynthConfig(
        stature_m=subject["stature_m"],
        mass_kg=subject["mass_kg"],
        sex=subject["sex"],
        k_afo_nm_per_deg=k_afo,
        afo_side="left",
        cycles=cycles,
        seed=seed,
        sample_rate_hz=sample_rate_hz,
    )
    t0 = time.perf_counter()
    tag = _tag(subject, k_afo)
    if reuse_dump and dump is not None and (dump / f"{tag}.csv").exists():
        raw = (dump / f"{tag}.csv").read_bytes()
        truth = json.loads((dump / f"{tag}.json").read_text())["truth"]
    else:
        synth = synthesize_session(cfg)
        raw = session_to_csv(synth.session).encode()
        truth = synth.truth
    t1 = time.perf_counter()
    result = None
    if pipeline:
        result = analyze_session(
            raw,
            source_name="synthetic.csv",
            content_type="text/csv",
            subject=subject,
            k_afo_nm_per_deg=k_afo,
            afo_side="left",
            workers=workers,
            seed=solver_seed,
            contralateral=contralateral,
            options=options,
        )
    t2 = time.perf_counter()
    ideal = ideal_constraints(truth, contralateral=contralateral)
    from_ideal = analyze_cycles(
        ideal, subject=subject, k_afo_nm_per_deg=k_afo, afo_side="left", workers=workers,
        seed=solver_seed, options=options,
    )
    t3 = time.perf_counter()
    if dump is not None:  # everything, for diagnosis (not part of the docs)
        dump.mkdir(parents=True, exist_ok=True)
        suffix = f"_solver{solver_seed}" if solver_seed else ""
        record = json.dumps({"truth": truth, "ideal_constraints": ideal, "ideal": from_ideal,
                             "pipeline": result}, default=float)
        (dump / f"{tag}{suffix}.json").write_text(record)
        if not (dump / f"{tag}.json").exists():  # the session's truth, for --reuse-dump
            (dump / f"{tag}.json").write_text(record)
        (dump / f"{tag}.csv").write_bytes(raw)
    return {
        "subject": subject,
        "k_afo_nm_per_deg": k_afo,
        "sample_rate_hz": sample_rate_hz,
        "solver_seed": solver_seed,
        "n_truth_cycles": len(truth["cycles"]),
        # how the synthesiser strung the cycles (an unchained join's blend makes that cycle's
        # recorded constraints not its own, so the pipeline path is then not a fair test)
        "joins": truth.get("joins"),
        "truth_mean": {m: truth["summary"]["gait"].get(m, {}).get("mean") for m in SESSION_METRICS},
        "ideal": compare(from_ideal, truth),
        "pipeline": compare(result, truth) if result is not None else None,
        "synth_s": t1 - t0,
        "analyze_pipeline_s": t2 - t1,
        "analyze_ideal_s": t3 - t2,
    }


def relaxed_table_options() -> object:
    """The documented relaxation tried on Table 3-5 (docs/inverse.md): a box wider than
    ``MODEL_BOX`` (back hip -70..10 deg and -400..800 deg/s, back ankle -60..40 deg and
    -1500..800 deg/s, every stiffness up to the model's 200) and a much larger search (2048 +
    512 candidates, 8 continuations, 8 000 runs); the tolerances stay the seed's."""
    from dataclasses import replace

    from app.model.inverse import MODEL_BOX, anchor_options

    wide = MODEL_BOX.replaced(
        theta_11_deg=(-70, 10), theta_13_deg=(-60, 40), thetadot_11_deg_s=(-400, 800),
        thetadot_13_deg_s=(-1500, 800), k_122=(1, 200), k_222=(1, 200), k_113=(1, 200),
        k_123=(1, 200), k_213=(1, 200), k_223=(1, 200),
    )
    return replace(anchor_options(), box=wide, n_global=2048, n_neighbourhood=512,
                   n_local_starts=8, max_evaluations=8000, max_continuation_evaluations=600)


WIDE_WARM_START_PARAMETERS = (266.3, 18.3, 1.54, 59.9, 34.0)
"""k_i12, k_i22, r_i32, k_i13, k_i23 (both sides) of the double-stance-bounded pilot calibration
(docs/model.md 6): a gait with 0.18-0.28 s double stances, nearer the seed's subjects' timing
than the defaults' 0.44 s."""
WIDE_WARM_START_CONDITIONS = (-5.0, -15.0, 380.0, -40.0)
"""theta_11, theta_13 (deg), thetadot_11, thetadot_13 (deg/s): near that gait's toe-off."""


def wide_table_options() -> object:
    """A second documented relaxation (2026-12-23): :func:`relaxed_table_options`' box with k_i12
    up to 300 and a search of 4096 + 2048 candidates, 16 continuations, 30 000 runs; the seed's
    tolerances."""
    from dataclasses import replace

    relaxed = relaxed_table_options()
    wide = relaxed.box.replaced(k_112=(1, 300), k_212=(1, 300))
    return replace(relaxed, box=wide, n_global=4096, n_neighbourhood=2048,
                   n_local_starts=16, max_evaluations=30000, max_continuation_evaluations=1500)


def _bands(sol: object) -> float:
    """The worst residual in tolerance bands (inf for a cycle that did not complete)."""
    if not sol.complete:
        return math.inf
    return float(np.max(np.abs(sol.residuals) / sol.tolerances))


def _solve_condition_wide(targets: CycleTargets, anth: Anthropometry, k_afo: float) -> dict:
    """:func:`wide_table_options` from the double-stance-bounded calibration's gait (seeds 0
    and 1), then up to six restarts (seeds 0-5, 1024 + 1024 candidates) from the best point so
    far, stopping at the first feasible one."""
    from dataclasses import replace

    from app.model.inverse import LUMPED_NAMES

    opts = wide_table_options()
    warm = [*WIDE_WARM_START_CONDITIONS, *(WIDE_WARM_START_PARAMETERS * 2)]
    assert len(warm) == 4 + len(LUMPED_NAMES)
    t0 = time.perf_counter()
    runs = 0
    best = None
    for seed in (0, 1):
        sol = solve_cycle(targets, anth, k_afo_nm_per_deg=k_afo, afo_side="left", seed=seed,
                          warm_start=[warm], options=opts)
        runs += sol.n_evaluations
        if best is None or _bands(sol) < _bands(best):
            best = sol
    refine = replace(opts, n_global=1024, n_neighbourhood=1024)
    for seed in range(6):
        if best.feasible:
            break
        sol = solve_cycle(targets, anth, k_afo_nm_per_deg=k_afo, afo_side="left", seed=seed,
                          warm_start=[list(best.variables_dict().values())], options=refine)
        runs += sol.n_evaluations
        if _bands(sol) < _bands(best):
            best = sol
    return {**_outputs(best, anth, k_afo, time.perf_counter() - t0),
            "n_evaluations": runs, "worst_bands": _bands(best)}


def table_3_5_conditions(relaxed: bool = False, wide: bool = False) -> list[dict]:
    """Each Table 3-5 condition (means) as one cycle's constraints, solved and simulated; with
    ``relaxed`` also with :func:`relaxed_table_options` (entry ``relaxed``), with ``wide`` also
    by :func:`_solve_condition_wide` (entry ``wide``)."""
    tables = json.loads(TABLES.read_text())
    t35, t34, t38 = tables["table_3_5"], tables["table_3_4"], tables["table_3_8"]
    k_afo = [0.0, t34["afo_stiffness_table"]["AFO1"], t34["afo_stiffness_table"]["AFO2"]]
    out = []
    for subject in ("subject_1", "subject_2"):
        s = t34[subject]
        anth = Anthropometry.from_measured(
            stature_m=s["stature_m"],
            body_mass_kg=s["body_mass_kg"],
            sex=s["sex"],
            upper_leg_m=s["upper_leg_m"],
            lower_leg_m=s["lower_leg_m"],
            ankle_height_m=s["ankle_height_m"],
            heel_length_m=s["heel_m"],
            forefoot_m=s["forefoot_m"],
            midfoot_m=s["midfoot_m"],
            upper_leg_kg=s["upper_leg_kg"],
            lower_leg_kg=s["lower_leg_kg"],
            foot_kg=s["foot_kg"],
            upper_body_kg=s["upper_body_kg"],
        )
        for j, condition in enumerate(t35["columns"]):
            row = {k: v[j]["mean"] for k, v in t35[subject].items() if k != "n"}
            targets = CycleTargets(
                swing_time_s=row["t_sw"],
                stance_time_s=row["t_st"],
                shank_pitch_deg=(row["theta_t0"], row["theta_t1"], row["theta_t2"]),
                shank_pitch_rate_deg_s=(row["thetadot_t0"], row["thetadot_t1"], row["thetadot_t2"]),
            )
            from app.model.inverse import anchor_options

            entry = _solve_condition(targets, anth, k_afo[j], anchor_options())
            seed_p = {k: v["P"][j]["mean"] for k, v in t38[subject].items() if "P" in v}
            seed_o = {k: v["O"][j]["mean"] for k, v in t38[subject].items() if "O" in v}
            row_out = {
                "subject": subject,
                "condition": condition,
                "k_afo_nm_per_deg": k_afo[j],
                **entry,
                "seed_predicted": seed_p,
                "seed_observed": seed_o,
            }
            print(f"{subject} {condition}: feasible={entry['feasible']} {entry['message']} "
                  f"({entry['solve_s']:.1f} s)", flush=True)
            if relaxed:
                row_out["relaxed"] = _solve_condition(targets, anth, k_afo[j],
                                                      relaxed_table_options())
                r = row_out["relaxed"]
                print(f"  relaxed: feasible={r['feasible']} {r['message']} "
                      f"({r['solve_s']:.1f} s)", flush=True)
            if wide:
                row_out["wide"] = _solve_condition_wide(targets, anth, k_afo[j])
                r = row_out["wide"]
                print(f"  wide: feasible={r['feasible']} {r['message']} "
                      f"({r['solve_s']:.1f} s)", flush=True)
            out.append(row_out)
    return out


def _solve_condition(targets: CycleTargets, anth: Anthropometry, k_afo: float,
                     options: object) -> dict:
    """One Table 3-5 condition solved from ``prior_vector(anth)`` with ``options``: the solution,
    its residuals and the forward pass's Table 3-8 outputs."""
    from app.model.inverse import prior_vector

    t0 = time.perf_counter()
    sol = solve_cycle(targets, anth, k_afo_nm_per_deg=k_afo, afo_side="left", seed=0,
                      warm_start=[prior_vector(anth)], options=options)
    return _outputs(sol, anth, k_afo, time.perf_counter() - t0)


def _outputs(sol: object, anth: Anthropometry, k_afo: float, elapsed: float) -> dict:
    """A Table 3-5 solution's residuals, variables and forward pass in Table 3-8's terms."""
    sim = simulate_solution(sol, anth, k_afo_nm_per_deg=k_afo, afo_side="left")
    gait = sim.to_dict(include_trajectory=False)["gait"] if sim is not None else {}
    cycle = gait.get("cycle_time_s")
    ours = {}
    if sim is not None and sim.complete:
        peak_knee = (gait.get("peak_theta_deg") or {}).get("max", [None, None])[1]
        ours = {
            "impaired_step_length_m": gait["step_length_left_m"],
            "unimpaired_step_length_m": gait["step_length_right_m"],
            "t_sw_pct": 100 * gait["swing_time_left_s"] / cycle,
            "t_ds1_pct": 100 * gait["double_stance_1_s"] / cycle,
            "t_ss_pct": 100 * (gait["swing_time_right_s"]) / cycle,
            "t_ds2_pct": 100 * gait["double_stance_2_s"] / cycle,
            "speed_m_s": gait["walking_speed_m_s"],
            "max_knee_flexion_deg": peak_knee,
        }
    return {
        "feasible": sol.feasible,
        "message": sol.message,
        "residuals": sol.residuals_dict(),
        "n_evaluations": sol.n_evaluations,
        "solve_s": elapsed,
        "variables": sol.variables_dict(),
        "ours": ours,
    }


SCATTER_METRICS = (
    ("step_length_left_m", "step length, AFO side (m)"),
    ("step_length_right_m", "step length, other side (m)"),
    ("swing_time_left_s", "swing time, AFO side (s)"),
    ("swing_time_right_s", "swing time, other side (s)"),
    ("walking_speed_m_s", "walking speed (m/s)"),
)


def scatter_plots(rows: list[dict]) -> None:
    """Predicted vs true per cycle (feasible, matched cycles), one figure per metric with the
    ideal-constraint path on the left and the IMU-pipeline path on the right."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for metric, label in SCATTER_METRICS:
        fig, axes = plt.subplots(1, 2, figsize=(8.0, 4.0), sharex=True, sharey=True)
        allv = []
        for ax, mode in zip(axes, ("ideal", "pipeline"), strict=True):
            for colour, r in enumerate(rows):  # one colour per condition in both panels
                if not r.get(mode):
                    continue
                pairs = np.array(r[mode]["per_cycle"][metric]["pairs"])
                if pairs.size == 0:
                    continue
                subject = r["subject"]
                tag = (f"{subject['stature_m']:.2f} m {subject['sex'][0]}, "
                       f"{r['k_afo_nm_per_deg']:g} Nm/deg")
                ax.scatter(pairs[:, 0], pairs[:, 1], s=7, label=tag, color=f"C{colour % 10}")
                allv.extend(pairs.ravel().tolist())
            ax.set_title(f"{mode} constraints", fontsize=9)
            ax.set_xlabel(f"true {label}", fontsize=8)
            ax.legend(fontsize=5)
        if allv:
            lo, hi = min(allv), max(allv)
            for ax in axes:
                ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
        axes[0].set_ylabel(f"predicted {label}", fontsize=8)
        fig.tight_layout()
        fig.savefig(FIGURES / f"inverse_scatter_{metric}.png", dpi=120)
        plt.close(fig)


def _fmt(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:+.{digits}f}"


def _cell(err: float | None, target: float, digits: int) -> str:
    if err is None:
        return "-"
    return f"{err:+.{digits}f}" + ("" if abs(err) <= target else " ✗")


def markdown_report(path: Path = FIGURES / "inverse_roundtrip.json") -> str:
    """The docs tables from the JSON files this script wrote (the round trip's from ``path``)."""
    lines = []
    if path.exists():
        rows = json.loads(path.read_text())
        cols = ["step_length_left_m", "step_length_right_m", "swing_time_left_s",
                "swing_time_right_s", "si_step_length_pct", "walking_speed_m_s"]
        digits = {m: (1 if m.startswith("si") else 3) for m in cols}
        lines += [
            "Session-mean errors (summary over the feasible cycles minus the truth over all "
            "cycles; ✗ = outside the target), and in brackets the same over the matched "
            "feasible cycles only:",
            "",
            "| body | k_AFO | path | feasible | step L | step R | swing L | swing R | SI step (pp) "
            "| speed | commit |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            b = r["subject"]
            body = f"{b['stature_m']:.2f} m {b['mass_kg']:g} kg {b['sex']}"
            unchained = (r.get("joins") or {}).get("unchained", 0)
            if unchained:
                body += f" ({unchained} unchained joins)"
            if "error" in r:
                lines.append(f"| {body} | {r['k_afo_nm_per_deg']:g} | - | synth failed: "
                             f"{r['error'][:90]} | | | | | | | {r.get('commit', '')} |")
                continue
            for mode in ("ideal", "pipeline"):
                x = r.get(mode)
                if not x:
                    continue
                cells = []
                for m in cols:
                    c = _cell(x["session_error"][m], TARGETS[m], digits[m])
                    me = (x.get("matched_error") or {}).get(m)
                    if me is not None:
                        c += f" ({me:+.{digits[m]}f})"
                    cells.append(c)
                lines.append(f"| {body} | {r['k_afo_nm_per_deg']:g} | {mode} | "
                             f"{x['n_feasible']}/{x['n_cycles']} | " + " | ".join(cells)
                             + f" | {r.get('commit', '')} |")
        lines += [
            "",
            "Per-cycle RMSE over the matched feasible cycles (seed Chapter 3: step length "
            "0.07 m, swing time 2 % of the cycle):",
            "",
            "| body | k_AFO | path | n | step L (m) | step R (m) | swing L (% cycle) "
            "| swing R (% cycle) | speed (m/s) |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            if "error" in r:
                continue
            b = r["subject"]
            body = f"{b['stature_m']:.2f} m {b['sex']}"
            for mode in ("ideal", "pipeline"):
                x = r.get(mode)
                if not x:
                    continue
                pc = x["per_cycle"]
                vals = []
                for m in ("step_length_left_m", "step_length_right_m", "swing_pct_left",
                          "swing_pct_right", "walking_speed_m_s"):
                    v = (pc.get(m) or {}).get("rmse")
                    vals.append("-" if v is None else f"{v:.3f}" if "pct" not in m
                                else f"{v:.2f}")
                lines.append(f"| {body} | {r['k_afo_nm_per_deg']:g} | {mode} | {x['n_matched']} "
                             f"| " + " | ".join(vals) + " |")
        lines.append("")
    path = FIGURES / "inverse_table_3_8.json"
    if path.exists():
        rows = json.loads(path.read_text())
        keys = ["impaired_step_length_m", "unimpaired_step_length_m", "t_sw_pct", "t_ds1_pct",
                "t_ss_pct", "t_ds2_pct", "speed_m_s"]
        lines += [
            "| subject | condition | feasible | worst residual | " + " | ".join(keys) + " |",
            "|---|---|---|---|" + "---|" * len(keys),
        ]
        for r in rows:
            cells = []
            for k in keys:
                ours = r["ours"].get(k)
                seed_p = r["seed_predicted"].get(k)
                seed_o = r["seed_observed"].get(k)
                ours_s = "-" if ours is None else f"{ours:.2f}"
                cells.append(f"{ours_s} (P {seed_p if seed_p is not None else '-'}, "
                             f"O {seed_o if seed_o is not None else '-'})")
            lines.append(f"| {r['subject']} | {r['condition']} | {r['feasible']} | "
                         f"{r['message'][:70]} | " + " | ".join(cells) + " |")
        relaxed = [r for r in rows if r.get("relaxed")]
        if relaxed:
            names = ["swing_time_s", "stance_time_s", "shank_pitch_t1_deg",
                     "shank_pitch_rate_t1_deg_s", "shank_pitch_t2_deg", "shank_pitch_rate_t2_deg_s"]
            lines += ["", "Relaxed search (`relaxed_table_options`): residuals of the best point",
                      "", "| subject | condition | feasible | runs | " + " | ".join(names) + " |",
                      "|---|---|---|---|" + "---|" * len(names)]
            for r in relaxed:
                x = r["relaxed"]
                res = [_fmt(x["residuals"].get(n), 3) for n in names]
                lines.append(f"| {r['subject']} | {r['condition']} | {x['feasible']} | "
                             f"{x['n_evaluations']} | " + " | ".join(res) + " |")
        wide = [r for r in rows if r.get("wide")]
        if wide:
            names = ["swing_time_s", "stance_time_s", "shank_pitch_t1_deg",
                     "shank_pitch_rate_t1_deg_s", "shank_pitch_t2_deg", "shank_pitch_rate_t2_deg_s"]
            keys = ["impaired_step_length_m", "unimpaired_step_length_m", "t_sw_pct",
                    "t_ds1_pct", "t_ss_pct", "t_ds2_pct", "speed_m_s"]
            lines += ["", "Wide search (`wide_table_options`, `_solve_condition_wide`): residuals "
                      "of the best point, its worst residual in bands, and its forward pass",
                      "", "| subject | condition | feasible | bands | runs | " + " | ".join(names)
                      + " | " + " | ".join(keys) + " |",
                      "|---|---|---|---|---|" + "---|" * (len(names) + len(keys))]
            for r in wide:
                x = r["wide"]
                res = [_fmt(x["residuals"].get(n), 3) for n in names]
                outs = []
                for k in keys:
                    ours = x["ours"].get(k)
                    outs.append(("-" if ours is None else f"{ours:.2f}")
                                + f" (O {r['seed_observed'].get(k, '-')})")
                lines.append(f"| {r['subject']} | {r['condition']} | {x['feasible']} | "
                             f"{x['worst_bands']:.2f} | {x['n_evaluations']} | "
                             + " | ".join(res) + " | " + " | ".join(outs) + " |")
    return "\n".join(lines)


def _commit() -> str:
    """The checked-out commit (and whether the tree differs from it), stamped on every row."""
    import os
    import subprocess

    if os.environ.get("INVERSE_FIGURES_COMMIT"):  # a run from an exported tree (git archive)
        return os.environ["INVERSE_FIGURES_COMMIT"]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, text=True,
                              capture_output=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "app/model", "app/imu",
                                "app/analysis"], cwd=ROOT, text=True,
                               capture_output=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty-app" if dirty else "")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=40)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="one subject, one stiffness")
    parser.add_argument(
        "--conditions",
        default=None,
        help="comma-separated indices into the 9 (subject, stiffness) conditions, subject-major "
        "(0-2: 1.78 m at 0/3.4/6.9, 3-5: 1.62 m, 6-8: 1.90 m, 9-11: 1.70 m); their rows "
        "replace the same "
        "conditions' rows in the existing JSON, the others are kept",
    )
    parser.add_argument("--skip-table", action="store_true")
    parser.add_argument("--table-relaxed", action="store_true",
                        help="also solve Table 3-5 with the documented wider box and budget")
    parser.add_argument("--table-wide", action="store_true",
                        help="also solve Table 3-5 with the wider box and budget, warm-started "
                        "from the double-stance-bounded calibration's gait")
    parser.add_argument("--skip-roundtrip", action="store_true")
    parser.add_argument("--skip-pipeline", action="store_true", help="ideal constraints only")
    parser.add_argument("--seed-constraints", action="store_true",
                        help="the seed's six constraints only (no contralateral heel strike)")
    parser.add_argument("--dump", type=Path, default=None,
                        help="directory for every condition's truth, constraints and results")
    parser.add_argument("--solver-seed", type=int, default=0,
                        help="the inverse solver's seed (both paths; the sessions keep theirs)")
    parser.add_argument("--reuse-dump", action="store_true",
                        help="read each session and its truth back from --dump when there")
    parser.add_argument("--report", action="store_true", help="print the docs tables and stop")
    parser.add_argument("--options", type=json.loads, default=None, metavar="JSON",
                        help="InverseOptions fields for both paths, e.g. "
                        "'{\"toe_off_reading\": \"before_toe_off\"}' (a variant, measured)")
    parser.add_argument("--pre-toe-off-s", type=float, default=None,
                        help="app.model.inverse.PRE_TOE_OFF_S for this run (both paths)")
    parser.add_argument("--sample-rate", type=float, default=100.0,
                        help="the synthetic sessions' IMU sample rate (Hz)")
    parser.add_argument("--out", type=Path, default=FIGURES / "inverse_roundtrip.json",
                        help="the round trip's JSON (another path: no scatter plots written; "
                        "add --skip-table to leave docs/figures alone)")
    parser.add_argument("--recompare", type=Path, default=None, metavar="DUMP_DIR",
                        help="rebuild the JSON's comparisons and the plots from a --dump "
                        "directory of the run that wrote it, then stop")
    args = parser.parse_args()
    variant = args.options is not None or args.pre_toe_off_s is not None
    if variant and args.out.resolve() == (FIGURES / "inverse_roundtrip.json").resolve():
        parser.error("--options / --pre-toe-off-s measure a variant: give --out (the docs' "
                     "figures are the defaults')")
    options = None
    if args.options:
        from app.model.inverse import InverseOptions

        options = InverseOptions(**args.options)
    if args.pre_toe_off_s is not None:
        import app.model.inverse

        app.model.inverse.PRE_TOE_OFF_S = args.pre_toe_off_s
    if args.report:
        print(markdown_report(args.out))
        return 0
    if args.recompare is not None:
        out_path = args.out
        rows = recompare(json.loads(out_path.read_text()), args.recompare)
        out_path.write_text(json.dumps(rows, indent=1))
        scatter_plots([r for r in rows if "ideal" in r])
        return 0
    FIGURES.mkdir(parents=True, exist_ok=True)
    if not args.skip_roundtrip:
        out_path = args.out
        conditions = [(s, k) for s in SUBJECTS for k in STIFFNESSES_NM_PER_DEG]
        chosen = list(range(len(conditions)))
        if args.quick:
            chosen = [1]
        if args.conditions:
            chosen = [int(x) for x in args.conditions.split(",")]
        rows = []
        if (args.quick or args.conditions) and out_path.exists():
            # keep the rows of earlier runs of this script (old-format rows lack the index)
            rows = [r for r in json.loads(out_path.read_text()) if "condition_index" in r]
        for i in chosen:
            subject, k_afo = conditions[i]
            try:
                row = round_trip(
                    subject,
                    k_afo,
                    cycles=args.cycles,
                    workers=args.workers,
                    seed=10 + i,
                    pipeline=not args.skip_pipeline,
                    dump=args.dump,
                    contralateral=not args.seed_constraints,
                    sample_rate_hz=args.sample_rate,
                    solver_seed=args.solver_seed,
                    reuse_dump=args.reuse_dump,
                    options=options,
                )
            except Exception as exc:  # report and continue: a condition synth cannot walk
                row = {"subject": subject, "k_afo_nm_per_deg": k_afo, "error": repr(exc)}
            row["condition_index"] = i
            row["commit"] = _commit()
            row["constraints"] = ("seed (6)" if args.seed_constraints
                                  else "seed + contralateral: 8 per cycle, the ninth at "
                                  "the anchors (" + ("InverseOptions " + json.dumps(
                                      args.options) + f", PRE_TOE_OFF_S {args.pre_toe_off_s}"
                                      if variant else "InverseOptions defaults") + ")")
            if variant:
                row["options"] = args.options
                row["pre_toe_off_s"] = args.pre_toe_off_s
            rows = [r for r in rows if r.get("condition_index") != i]
            rows.append(row)
            rows.sort(key=lambda r: r.get("condition_index", -1))
            brief = {k: v for k, v in row.items() if k not in ("ideal", "pipeline")}
            for mode in ("ideal", "pipeline"):
                if row.get(mode):
                    brief[mode] = {k: v for k, v in row[mode].items() if k != "per_cycle"}
            print(json.dumps(brief), flush=True)
            out_path.write_text(json.dumps(rows, indent=1))
        if out_path.resolve() == (FIGURES / "inverse_roundtrip.json").resolve():
            scatter_plots([r for r in rows if "ideal" in r])
    if not args.skip_table:
        table = table_3_5_conditions(relaxed=args.table_relaxed, wide=args.table_wide)
        (FIGURES / "inverse_table_3_8.json").write_text(json.dumps(table, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
