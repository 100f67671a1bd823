"""Does a biarticular (gastrocnemius) push-off fix the swing-toe scuff or the negative front-foot
force of double stance? (docs/model.md 6; ``ModelOptions.gastrocnemius_knee_ratio``)

For each ratio (the back knee's flexing torque in double stance over the active push-off torque
r_i32 M0 fade): the pilot of Table 2-1 at the three Table 2-7 conditions (0 / 3.4 / 6.9 N m/deg,
AFO on the left, cycle from the right toe-off, default lumped parameters and options otherwise),
the fast periodic search as scripts/model_report.py runs it (cold, then warm from the previous
condition's state, the better kept), plus a warm search from the previous ratio's better state
at the same condition (continuation in the ratio; reported beside, not mixed in), and at each
found gait the forward pass's clearance, front-foot force, steps, swings, double stances, speed,
SIs, peak swing knee flexion and back knee at the toe-offs; and the pilot's Table 2-5
sensitivity grid (no AFO) complete / plausible counts.

    .venv/bin/python scripts/gastrocnemius_probe.py [--out docs/figures/gastrocnemius_probe.json]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from app.model.anthropometry import Anthropometry, pilot_subject
from app.model.cycle import run_forward
from app.model.parameters import (
    DEFAULT_LUMPED_PARAMETERS,
    ModelOptions,
    default_lumped_parameters,
)
from app.model.search import (
    PERIODIC_E_MAX,
    PLAUSIBLE_STEP_OVER_STATURE,
    PLAUSIBLE_SWING_S,
    SearchResult,
    fast_search,
)
from app.model.sensitivity import run_sensitivity_grid, sensitivity_table

RATIOS = (0.0, 0.05, 0.1, 0.2, 0.3, 0.5)
"""The brief's ratios and 0.05 (a finer step of the continuation, and the smallest share)."""
CONDITIONS = {"NAFO": 0.0, "AFO1": 3.4, "AFO2": 6.9}  # Table 2-7's names, k_AFO N m/deg
WARM_EVALUATIONS = 1200  # model_report.py's warm continuation budget


def _search(pilot: Anthropometry, k: float, options: ModelOptions,
            seed: np.ndarray | None) -> SearchResult:
    side = "left" if k > 0 else "none"
    if seed is None:
        return fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=k, afo_side=side,
                           options=options)
    return fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=k, afo_side=side,
                       options=options, seeds=np.asarray(seed, float)[None, :], warm=True,
                       max_evaluations=WARM_EVALUATIONS)


def _finite(x: Any) -> float | None:
    return float(x) if x is not None and math.isfinite(float(x)) else None


def gait_at(pilot: Anthropometry, k: float, options: ModelOptions,
            found: SearchResult) -> dict[str, Any]:
    """The forward pass from the search's state: what the probe reports of it."""
    side = "left" if k > 0 else "none"
    r = run_forward(pilot, DEFAULT_LUMPED_PARAMETERS, found.initial_state, k_afo_nm_per_deg=k,
                    afo_side=side, output_dt_s=0.001, options=options)
    out: dict[str, Any] = {"search_E": _finite(found.global_error),
                           "reduced_state": found.to_dict()["reduced_state"],
                           "status": r.status, "forward_E": _finite(r.global_error)}
    if not r.complete:
        out.update(phase=r.phase, reason=r.reason)
        return out
    g = r.gait
    t0, t1, t2, t3, t4 = (float(x) for x in r.events_s)  # type: ignore[arg-type]
    th = r.theta_deg  # seed order: left hip, knee, ankle, right hip, knee, ankle
    phases = np.asarray(r.phase_labels)
    # the cycle starts at the right toe-off: the right leg swings first (t0..t1), the left
    # leg is the back leg of the first double stance and toes off at t2, then swings (t2..t3)
    swing_r = phases == "swing_right"
    swing_l = phases == "swing_left"
    (s_lo, s_hi), (w_lo, w_hi) = PLAUSIBLE_STEP_OVER_STATURE, PLAUSIBLE_SWING_S
    steps = (g["step_length_over_stature_left"], g["step_length_over_stature_right"])
    swings = (g["swing_time_left_s"], g["swing_time_right_s"])
    out.update(
        min_swing_toe_clearance_m=r.diagnostics["min_swing_toe_clearance_m"],
        min_front_vertical_force_n=r.diagnostics["min_front_vertical_force_n"],
        min_front_vertical_force_per_double_stance_n=r.diagnostics[
            "min_front_vertical_force_per_double_stance_n"],
        step_length_left_m=g["step_length_left_m"], step_length_right_m=g["step_length_right_m"],
        step_length_over_stature_left=steps[0], step_length_over_stature_right=steps[1],
        swing_time_left_s=swings[0], swing_time_right_s=swings[1],
        double_stance_1_s=g["double_stance_1_s"], double_stance_2_s=g["double_stance_2_s"],
        cycle_time_s=g["cycle_time_s"], walking_speed_m_s=g["walking_speed_m_s"],
        si_step_length_pct=g["si_step_length_pct"], si_swing_time_pct=g["si_swing_time_pct"],
        positive_joint_work_j=g["energy_j"], torque_impulse_nms=g["torque_impulse_nms"],
        peak_swing_knee_flexion_left_deg=float(th[swing_l, 1].max()) if swing_l.any() else None,
        peak_swing_knee_flexion_right_deg=float(th[swing_r, 4].max()) if swing_r.any() else None,
        back_knee_at_toe_off_left_deg=float(np.interp(t2, r.t_s, th[:, 1])),
        back_knee_at_toe_off_right_deg=float(np.interp(t4, r.t_s, th[:, 4])),
        plausible=bool(all(s_lo <= s <= s_hi for s in steps)
                       and all(w_lo <= w <= w_hi for w in swings)),
        events_s=[t0, t1, t2, t3, t4],
    )
    return out


def probe_ratio(pilot: Anthropometry, ratio: float,
                previous: dict[str, list[float]] | None) -> dict[str, Any]:
    options = ModelOptions(gastrocnemius_knee_ratio=ratio)
    entry: dict[str, Any] = {"ratio": ratio, "conditions": {}}
    prev_state: np.ndarray | None = None
    for name, k in CONDITIONS.items():
        t = time.perf_counter()
        found = _search(pilot, k, options, None)
        how = "cold"
        if prev_state is not None:  # model_report.py: also from the previous condition's state
            warm = _search(pilot, k, options, prev_state)
            if warm.global_error < found.global_error:
                found, how = warm, "warm from the previous condition"
        cond = {"k_afo_nm_per_deg": k, "search": how, **gait_at(pilot, k, options, found),
                "seconds": time.perf_counter() - t}
        best = found  # the next ratio continues from the better of the two searches
        if previous is not None and name in previous:  # continuation in the ratio
            cont = _search(pilot, k, options, np.asarray(previous[name]))
            cond["from_previous_ratio"] = gait_at(pilot, k, options, cont)
            if cont.global_error < found.global_error:
                best = cont
        prev_state = found.reduced
        entry["conditions"][name] = cond
        entry.setdefault("_states", {})[name] = best.reduced.tolist()
        print(f"ratio {ratio}: {name} E {found.global_error:.2f} ({how})"
              + (f", from the previous ratio {cond['from_previous_ratio']['search_E']}"
                 if "from_previous_ratio" in cond else ""), flush=True)
    t = time.perf_counter()
    run = run_sensitivity_grid(pilot, default_lumped_parameters(pilot), k_afo_nm_per_deg=0.0,
                               afo_side="none", options=options)
    table = sensitivity_table(run)
    entry["pilot_grid"] = {key: table[key] for key in
                           ("states", "complete", "complete_and_plausible", "min_E")}
    entry["pilot_grid"]["seconds"] = time.perf_counter() - t
    def better(c: dict[str, Any]) -> dict[str, Any]:
        """The condition's gait of lower E of the two searches."""
        cont = c.get("from_previous_ratio")
        if cont is not None and cont["search_E"] is not None and (
                c["search_E"] is None or cont["search_E"] < c["search_E"]):
            return cont
        return c

    def periodic(c: dict[str, Any]) -> bool:
        return c["search_E"] is not None and c["search_E"] <= PERIODIC_E_MAX

    conds = list(entry["conditions"].values())
    entry["periodic_at_all_three"] = all(periodic(c) for c in conds)
    entry["periodic_at_all_three_either_search"] = all(periodic(better(c)) for c in conds)
    entry["plausible_and_periodic_at_all_three_either_search"] = all(
        periodic(better(c)) and better(c).get("plausible", False) for c in conds)
    return entry


def _fmt(x: Any, spec: str) -> str:
    return "—" if x is None else format(x, spec)


def _row(ratio: float, name: str, how: str, c: dict[str, Any]) -> str:
    if c["status"] != "complete":
        return (f"| {ratio:g} | {name} | {how} | {_fmt(c['search_E'], '.2f')} | "
                f"incomplete ({c['phase']}: {c['reason']}) |" + " |" * 9)
    return (
        f"| {ratio:g} | {name} | {how} | {c['search_E']:.2f} | "
        f"{1000 * c['min_swing_toe_clearance_m']:.1f} | "
        f"{c['min_front_vertical_force_n']:.0f} | "
        f"{c['step_length_left_m']:.2f} / {c['step_length_right_m']:.2f} | "
        f"{c['swing_time_left_s']:.2f} / {c['swing_time_right_s']:.2f} | "
        f"{c['double_stance_1_s']:.2f} / {c['double_stance_2_s']:.2f} | "
        f"{c['walking_speed_m_s']:.2f} | "
        f"{c['si_step_length_pct']:.1f} / {c['si_swing_time_pct']:.1f} | "
        f"{_fmt(c['peak_swing_knee_flexion_left_deg'], '.1f')} / "
        f"{_fmt(c['peak_swing_knee_flexion_right_deg'], '.1f')} | "
        f"{c['back_knee_at_toe_off_left_deg']:.1f} / "
        f"{c['back_knee_at_toe_off_right_deg']:.1f} | "
        f"{'yes' if c['plausible'] else 'no'} |")


def markdown(entries: list[dict[str, Any]]) -> str:
    """The probe's tables: every found gait (search "report": model_report.py's cold/warm
    search; "ratio": warm from the previous ratio's state), then the grid counts."""
    head = ("| ratio | condition | search | E | clearance (mm) | min front Fy (N) "
            "| step L / R (m) | swing L / R (s) | DS 1 / 2 (s) | speed (m/s) "
            "| SI step / swing (%) | peak swing knee L / R (deg) "
            "| back knee at toe-off L / R (deg) | plausible |")
    lines = [head, "|" + "---|" * 14]
    for e in entries:
        for name, c in e["conditions"].items():
            lines.append(_row(e["ratio"], name, "report", c))
            if "from_previous_ratio" in c:
                lines.append(_row(e["ratio"], name, "ratio", c["from_previous_ratio"]))
    lines += ["", "| ratio | periodic at all three: report search / either search "
              "| and plausible (either) | pilot grid complete | plausible | grid min E |",
              "|---|---|---|---|---|---|"]
    for e in entries:
        grid = e["pilot_grid"]
        yes = {True: "yes", False: "no"}
        lines.append(f"| {e['ratio']:g} | {yes[e['periodic_at_all_three']]} / "
                     f"{yes[e['periodic_at_all_three_either_search']]} | "
                     f"{yes[e['plausible_and_periodic_at_all_three_either_search']]} | "
                     f"{grid['complete']} | {grid['complete_and_plausible']} | "
                     f"{_fmt(grid['min_E'], '.1f')} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs/figures/gastrocnemius_probe.json")
    ap.add_argument("--ratios", type=float, nargs="+", default=list(RATIOS))
    args = ap.parse_args()
    pilot = pilot_subject()
    t = time.perf_counter()
    entries: list[dict[str, Any]] = []
    previous: dict[str, list[float]] | None = None
    for ratio in args.ratios:
        entry = probe_ratio(pilot, ratio, previous)
        previous = entry.pop("_states")
        entry["states"] = previous
        entries.append(entry)
    out = {"what": "scripts/gastrocnemius_probe.py: pilot, Table 2-7 conditions (AFO left, "
                   "cycle from the right toe-off), fast search as scripts/model_report.py; "
                   "pilot Table 2-5 grid without an AFO",
           "seconds": time.perf_counter() - t, "ratios": entries}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1, default=float) + "\n")
    print(markdown(entries))


if __name__ == "__main__":
    main()
