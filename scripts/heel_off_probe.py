"""Does a heel-off of the flat single-stance foot (``ModelOptions.stance_heel_off``) unload the
AFO before double stance, and with it the front foot's negative vertical force? (docs/model.md
6: the stance foot stays flat until the other heel strikes; the AFO conditions' worst front-foot
force is the AFO spring's recoil at the back ankle, 22-23 deg dorsiflexed after the flat-foot
single stance.)

Option off and on: the pilot of Table 2-1 at the three Table 2-7 conditions (0 / 3.4 / 6.9 N
m/deg, AFO on the left, cycle from the right toe-off, default lumped parameters and options
otherwise), the fast periodic search as scripts/model_report.py runs it (cold, then warm from the
previous condition's state, the better kept); with the option on also a warm search from the
option-off state at the same condition (continuation; reported beside, not mixed in). At each
found gait: the forward pass's E, min front-foot vertical force in double stance, min swing-toe
clearance, steps, swings, double stances, SIs, speed, and the heel-off of each single stance
(its time as a fraction of that single stance, the locked ankle angle, the back ankle at the next
heel strike); and the pilot's Table 2-5 sensitivity grid (no AFO) complete / plausible counts.

    .venv/bin/python scripts/heel_off_probe.py [--out docs/figures/heel_off_probe.json]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from app.model import kernel as K  # noqa: N812
from app.model.anthropometry import Anthropometry, pilot_subject
from app.model.cycle import run_forward
from app.model.parameters import (
    DEFAULT_LUMPED_PARAMETERS,
    ModelOptions,
    default_lumped_parameters,
)
from app.model.params_vector import parameter_vector
from app.model.search import (
    PERIODIC_E_MAX,
    PLAUSIBLE_STEP_OVER_STATURE,
    PLAUSIBLE_SWING_S,
    SearchResult,
    fast_search,
)
from app.model.sensitivity import run_sensitivity_grid, sensitivity_table

CONDITIONS = {"NAFO": 0.0, "AFO1": 3.4, "AFO2": 6.9}  # Table 2-7's names, k_AFO N m/deg
WARM_EVALUATIONS = 1200  # model_report.py's warm continuation budget


def _side(k: float) -> str:
    return "left" if k > 0 else "none"


def _search(pilot: Anthropometry, k: float, options: ModelOptions,
            seed: np.ndarray | None) -> SearchResult:
    if seed is None:
        return fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=k,
                           afo_side=_side(k), options=options)
    return fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=k, afo_side=_side(k),
                       options=options, seeds=np.asarray(seed, float)[None, :], warm=True,
                       max_evaluations=WARM_EVALUATIONS)


def _finite(x: Any) -> float | None:
    return float(x) if x is not None and math.isfinite(float(x)) else None


def heel_offs(pilot: Anthropometry, k: float, options: ModelOptions,
              theta_rad: np.ndarray, thetadot_rad_s: np.ndarray) -> dict[str, Any]:
    """The kernel's recorded pass from the state: each single stance's heel-off (the first
    record of it on the toe, where the stance ankle is locked: its rate exactly 0)."""
    P = parameter_vector(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=k,
                         afo_side=_side(k), options=options)
    nmax = int(4 * options.max_phase_time_s / options.dt_s) + 400
    rec = (np.zeros(nmax), np.zeros((nmax, 6)), np.zeros((nmax, 6)), np.zeros((nmax, 2)),
           np.zeros(nmax, np.int64), np.zeros((nmax, 2)))
    res = np.zeros(K.NRES)
    K.run_cycle(P, theta_rad, thetadot_rad_s, 1, *rec, res)
    n = int(res[K.R_NREC])
    t, th, thd, phase = rec[0][:n], rec[1][:n], rec[2][:n], rec[4][:n]
    out: dict[str, Any] = {}
    # the cycle starts at the right toe-off: phase 0 is the left (AFO-side) single stance,
    # phase 2 the right one
    for k_phase, side, name in ((0, 0, "left"), (2, 1, "right")):
        start, end = res[K.R_T + k_phase], res[K.R_T + k_phase + 1]
        on_toe = np.flatnonzero((phase == k_phase) & (thd[:, 3 * side + 2] == 0.0))
        entry: dict[str, Any] = {"heel_off": bool(on_toe.size)}
        if on_toe.size and math.isfinite(end):
            i = on_toe[0]
            entry.update(time_s=float(t[i]), fraction_of_single_stance=float(
                (t[i] - start) / (end - start)), locked_ankle_deg=float(
                np.degrees(th[i, 3 * side + 2])))
        elif math.isfinite(end):
            last = np.flatnonzero(phase == k_phase)[-1]  # the flat foot at the heel strike
            entry["ankle_at_heel_strike_deg"] = float(np.degrees(th[last, 3 * side + 2]))
        out[name] = entry
    return out


def gait_at(pilot: Anthropometry, k: float, options: ModelOptions,
            found: SearchResult) -> dict[str, Any]:
    """The forward pass from the search's state: what the probe reports of it."""
    r = run_forward(pilot, DEFAULT_LUMPED_PARAMETERS, found.initial_state, k_afo_nm_per_deg=k,
                    afo_side=_side(k), output_dt_s=0.001, options=options)
    out: dict[str, Any] = {"search_E": _finite(found.global_error),
                           "reduced_state": found.to_dict()["reduced_state"],
                           "status": r.status, "forward_E": _finite(r.global_error)}
    if not r.complete:
        out.update(phase=r.phase, reason=r.reason)
        return out
    g = r.gait
    (s_lo, s_hi), (w_lo, w_hi) = PLAUSIBLE_STEP_OVER_STATURE, PLAUSIBLE_SWING_S
    steps = (g["step_length_over_stature_left"], g["step_length_over_stature_right"])
    swings = (g["swing_time_left_s"], g["swing_time_right_s"])
    th0, thd0 = _arrays(found)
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
        plausible=bool(all(s_lo <= s <= s_hi for s in steps)
                       and all(w_lo <= w <= w_hi for w in swings)),
        events_s=[float(x) for x in r.events_s],  # type: ignore[arg-type]
        heel_off=heel_offs(pilot, k, options, th0, thd0),
    )
    return out


def _arrays(found: SearchResult) -> tuple[np.ndarray, np.ndarray]:
    s = found.initial_state
    return (np.radians(np.asarray(s.theta_deg, float)),
            np.radians(np.asarray(s.thetadot_deg_s, float)))


def probe(pilot: Anthropometry, on: bool,
          off_states: dict[str, list[float]] | None) -> dict[str, Any]:
    options = ModelOptions(stance_heel_off=on)
    entry: dict[str, Any] = {"stance_heel_off": on, "conditions": {}, "states": {}}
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
        if off_states is not None:  # continuation from the option-off gait
            cont = _search(pilot, k, options, np.asarray(off_states[name]))
            cond["from_off_state"] = gait_at(pilot, k, options, cont)
        prev_state = found.reduced
        entry["conditions"][name] = cond
        entry["states"][name] = found.reduced.tolist()
        print(f"heel off {on}: {name} E {found.global_error:.2f} ({how})"
              + (f", from the off state {cond['from_off_state']['search_E']}"
                 if "from_off_state" in cond else ""), flush=True)
    t = time.perf_counter()
    run = run_sensitivity_grid(pilot, default_lumped_parameters(pilot), k_afo_nm_per_deg=0.0,
                               afo_side="none", options=options)
    table = sensitivity_table(run)
    entry["pilot_grid"] = {key: table[key] for key in
                           ("states", "complete", "complete_and_plausible", "min_E")}
    entry["pilot_grid"]["seconds"] = time.perf_counter() - t
    entry["periodic_at_all_three"] = all(
        c["search_E"] is not None and c["search_E"] <= PERIODIC_E_MAX
        for c in entry["conditions"].values())
    return entry


def _fmt(x: Any, spec: str) -> str:
    return "—" if x is None else format(x, spec)


def _heel(c: dict[str, Any]) -> str:
    parts = []
    for side in ("left", "right"):
        h = c["heel_off"][side]
        if h.get("heel_off"):
            parts.append(f"{h['fraction_of_single_stance']:.2f} ({h['locked_ankle_deg']:.1f}°)")
        else:
            parts.append("none" + (f" ({h['ankle_at_heel_strike_deg']:.1f}°)"
                                   if "ankle_at_heel_strike_deg" in h else ""))
    return " / ".join(parts)


def _row(on: bool, name: str, how: str, c: dict[str, Any]) -> str:
    label = "on" if on else "off"
    if c["status"] != "complete":
        return (f"| {label} | {name} | {how} | {_fmt(c['search_E'], '.2f')} | "
                f"incomplete ({c['phase']}: {c['reason']}) |" + " |" * 8)
    fronts = c["min_front_vertical_force_per_double_stance_n"]
    return (
        f"| {label} | {name} | {how} | {c['search_E']:.2f} | "
        f"{_fmt(fronts[0], '.0f')} / {_fmt(fronts[1], '.0f')} | "
        f"{1000 * c['min_swing_toe_clearance_m']:.1f} | "
        f"{c['step_length_left_m']:.2f} / {c['step_length_right_m']:.2f} | "
        f"{c['swing_time_left_s']:.2f} / {c['swing_time_right_s']:.2f} | "
        f"{c['double_stance_1_s']:.2f} / {c['double_stance_2_s']:.2f} | "
        f"{c['si_step_length_pct']:.1f} / {c['si_swing_time_pct']:.1f} | "
        f"{c['walking_speed_m_s']:.2f} | {_heel(c)} | "
        f"{'yes' if c['plausible'] else 'no'} |")


def markdown(entries: list[dict[str, Any]]) -> str:
    """The probe's tables: every found gait (search "report": model_report.py's cold/warm
    search; "from off": warm from the option-off gait), then the grid counts."""
    head = ("| heel off | condition | search | E | min front Fy DS 1 / DS 2 (N) "
            "| clearance (mm) | step L / R (m) | swing L / R (s) | DS 1 / 2 (s) "
            "| SI step / swing (%) | speed (m/s) "
            "| heel-off, fraction of single stance L / R (locked ankle) | plausible |")
    lines = [head, "|" + "---|" * 13]
    for e in entries:
        for name, c in e["conditions"].items():
            lines.append(_row(e["stance_heel_off"], name, "report", c))
            if "from_off_state" in c:
                lines.append(_row(e["stance_heel_off"], name, "from off", c["from_off_state"]))
    lines += ["", "| heel off | periodic at all three (report search) | pilot grid complete "
              "| plausible | grid min E |", "|---|---|---|---|---|"]
    for e in entries:
        grid = e["pilot_grid"]
        lines.append(f"| {'on' if e['stance_heel_off'] else 'off'} | "
                     f"{'yes' if e['periodic_at_all_three'] else 'no'} | {grid['complete']} | "
                     f"{grid['complete_and_plausible']} | {_fmt(grid['min_E'], '.1f')} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs/figures/heel_off_probe.json")
    args = ap.parse_args()
    pilot = pilot_subject()
    t = time.perf_counter()
    off = probe(pilot, False, None)
    on = probe(pilot, True, off["states"])
    out = {"what": "scripts/heel_off_probe.py: pilot, Table 2-7 conditions (AFO left, cycle "
                   "from the right toe-off), fast search as scripts/model_report.py, option "
                   "stance_heel_off off and on; pilot Table 2-5 grid without an AFO",
           "seconds": time.perf_counter() - t, "entries": [off, on]}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1, default=float) + "\n")
    print(markdown([off, on]))


if __name__ == "__main__":
    main()
