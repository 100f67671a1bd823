"""What does one ``ModelOptions`` field (a float or a switch) do to the pilot's periodic gaits?
docs/model.md 4 and 6 use it for the additions tried and not kept (scripts/heel_off_probe.py
adds the heel-off's own columns to it).

For each value of the option: the pilot of Table 2-1 at the three Table 2-7 conditions (0 / 3.4 /
6.9 N m/deg, AFO on the left, cycle from the right toe-off, default lumped parameters and options
otherwise), the fast periodic search as scripts/model_report.py runs it (cold, then warm from the
previous condition's state, the better kept), plus a warm search from the previous value's better
state at the same condition (continuation in the value; reported beside, not mixed in); at each
found gait the forward pass's E, min front-foot vertical force per double stance, min swing-toe
clearance, steps, swings, double stances, SIs, speed, positive joint work, torque impulse, peak
swing knee flexion and the back knee at the toe-offs; and the pilot's Table 2-5 sensitivity grid
(no AFO) complete / plausible counts.

    .venv/bin/python scripts/option_probe.py push_off_rise_s 0,0.03,0.05,0.1,0.15,0.2 \
        [--out docs/figures/push_off_rise_s_probe.json] [--no-grid]
    .venv/bin/python scripts/option_probe.py gastrocnemius_knee_ratio 0,0.05,0.1,0.2,0.3,0.5 \
        --out docs/figures/gastrocnemius_probe.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence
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

CONDITIONS = {"NAFO": 0.0, "AFO1": 3.4, "AFO2": 6.9}  # Table 2-7's names, k_AFO N m/deg
WARM_EVALUATIONS = 1200  # model_report.py's warm continuation budget


def _side(k: float) -> str:
    return "left" if k > 0 else "none"


def search(pilot: Anthropometry, k: float, options: ModelOptions,
           seed: np.ndarray | None) -> SearchResult:
    """model_report.py's fast search: cold without a seed, else warm from it."""
    if seed is None:
        return fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=k,
                           afo_side=_side(k), options=options)
    return fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=k, afo_side=_side(k),
                       options=options, seeds=np.asarray(seed, float)[None, :], warm=True,
                       max_evaluations=WARM_EVALUATIONS)


def _finite(x: Any) -> float | None:
    return float(x) if x is not None and math.isfinite(float(x)) else None


Extra = Callable[[Anthropometry, float, ModelOptions, SearchResult], dict[str, Any]]
"""What a probe adds to each complete gait (pilot, k_AFO, options, the search's result)."""


def gait_at(pilot: Anthropometry, k: float, options: ModelOptions, found: SearchResult,
            extra: Extra | None = None) -> dict[str, Any]:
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
    if extra is not None:
        out.update(extra(pilot, k, options, found))
    return out


def _periodic(c: dict[str, Any]) -> bool:
    return c["search_E"] is not None and c["search_E"] <= PERIODIC_E_MAX


def _better(c: dict[str, Any]) -> dict[str, Any]:
    """The condition's gait of lower E of the two searches."""
    cont = c.get("from_previous_value")
    if cont is not None and cont["search_E"] is not None and (
            c["search_E"] is None or cont["search_E"] < c["search_E"]):
        return cont
    return c


def probe_value(pilot: Anthropometry, option: str, value: float | bool,
                previous: dict[str, list[float]] | None, grid: bool,
                extra: Extra | None = None) -> dict[str, Any]:
    """One value of the option at the three conditions (and the grid): see the module doc."""
    options = ModelOptions(**{option: value})
    entry: dict[str, Any] = {"value": value, "conditions": {}, "states": {}}
    prev_state: np.ndarray | None = None
    for name, k in CONDITIONS.items():
        t = time.perf_counter()
        found = search(pilot, k, options, None)
        how = "cold"
        if prev_state is not None:  # model_report.py: also from the previous condition's state
            warm = search(pilot, k, options, prev_state)
            if warm.global_error < found.global_error:
                found, how = warm, "warm from the previous condition"
        cond = {"k_afo_nm_per_deg": k, "search": how, **gait_at(pilot, k, options, found, extra),
                "seconds": time.perf_counter() - t}
        best = found  # the next value continues from the better of the two searches
        if previous is not None:  # continuation in the value
            cont = search(pilot, k, options, np.asarray(previous[name]))
            cond["from_previous_value"] = gait_at(pilot, k, options, cont, extra)
            if cont.global_error < found.global_error:
                best = cont
        prev_state = found.reduced
        entry["conditions"][name] = cond
        entry["states"][name] = best.reduced.tolist()
        print(f"{option} {value}: {name} E {found.global_error:.2f} ({how})"
              + (f", from the previous value {cond['from_previous_value']['search_E']}"
                 if "from_previous_value" in cond else ""), flush=True)
    if grid:
        t = time.perf_counter()
        run = run_sensitivity_grid(pilot, default_lumped_parameters(pilot), k_afo_nm_per_deg=0.0,
                                   afo_side="none", options=options)
        table = sensitivity_table(run)
        entry["pilot_grid"] = {key: table[key] for key in
                               ("states", "complete", "complete_and_plausible", "min_E")}
        entry["pilot_grid"]["seconds"] = time.perf_counter() - t
    conds = list(entry["conditions"].values())
    entry["periodic_at_all_three"] = all(_periodic(c) for c in conds)
    entry["periodic_at_all_three_either_search"] = all(_periodic(_better(c)) for c in conds)
    entry["plausible_and_periodic_at_all_three_either_search"] = all(
        _periodic(_better(c)) and _better(c).get("plausible", False) for c in conds)
    return entry


def _fmt(x: Any, spec: str) -> str:
    return "—" if x is None else format(x, spec)


def _value(v: float | bool) -> str:
    return ("on" if v else "off") if isinstance(v, bool) else f"{v:g}"


Column = tuple[str, Callable[[dict[str, Any]], str]]
"""An extra column of the gait table: its header and how a complete gait's cell reads."""


def _row(value: float | bool, name: str, how: str, c: dict[str, Any],
         columns: Sequence[Column]) -> str:
    if c["status"] != "complete":
        return (f"| {_value(value)} | {name} | {how} | {_fmt(c['search_E'], '.2f')} | "
                f"incomplete ({c['phase']}: {c['reason']}) |" + " |" * (7 + len(columns)))
    fronts = c["min_front_vertical_force_per_double_stance_n"]
    return (
        f"| {_value(value)} | {name} | {how} | {c['search_E']:.2f} | "
        f"{_fmt(fronts[0], '.0f')} / {_fmt(fronts[1], '.0f')} | "
        f"{1000 * c['min_swing_toe_clearance_m']:.1f} | "
        f"{c['step_length_left_m']:.2f} / {c['step_length_right_m']:.2f} | "
        f"{c['swing_time_left_s']:.2f} / {c['swing_time_right_s']:.2f} | "
        f"{c['double_stance_1_s']:.2f} / {c['double_stance_2_s']:.2f} | "
        f"{c['si_step_length_pct']:.1f} / {c['si_swing_time_pct']:.1f} | "
        f"{c['walking_speed_m_s']:.2f} | "
        + "".join(f"{cell(c)} | " for _, cell in columns)
        + f"{'yes' if c['plausible'] else 'no'} |")


def markdown(option: str, entries: list[dict[str, Any]],
             columns: Sequence[Column] = ()) -> str:
    """The probe's tables: every found gait (search "report": model_report.py's cold/warm
    search; "continued": warm from the previous value's better state), then the summary."""
    head = (f"| {option} | condition | search | E | min front Fy DS 1 / DS 2 (N) "
            "| clearance (mm) | step L / R (m) | swing L / R (s) | DS 1 / 2 (s) "
            "| SI step / swing (%) | speed (m/s) | "
            + "".join(f"{h} | " for h, _ in columns) + "plausible |")
    lines = [head, "|" + "---|" * (12 + len(columns))]
    for e in entries:
        for name, c in e["conditions"].items():
            lines.append(_row(e["value"], name, "report", c, columns))
            if "from_previous_value" in c:
                lines.append(_row(e["value"], name, "continued", c["from_previous_value"],
                                  columns))
    lines += ["", f"| {option} | periodic at all three (report / either search) "
              "| plausible and periodic at all three (either) | pilot grid complete "
              "| plausible | grid min E |", "|---|---|---|---|---|---|"]
    yn = {True: "yes", False: "no"}
    for e in entries:
        grid = e.get("pilot_grid", {})
        lines.append(f"| {_value(e['value'])} | {yn[e['periodic_at_all_three']]} / "
                     f"{yn[e['periodic_at_all_three_either_search']]} | "
                     f"{yn[e['plausible_and_periodic_at_all_three_either_search']]} | "
                     f"{grid.get('complete', '—')} | {grid.get('complete_and_plausible', '—')} | "
                     f"{_fmt(grid.get('min_E'), '.1f')} |")
    return "\n".join(lines)


def parse_values(option: str, text: str) -> list[float | bool]:
    """The comma-separated values of a float or bool ``ModelOptions`` field."""
    types = {f.name: f.type for f in dataclasses.fields(ModelOptions)}
    kind = types[option]
    words = [w.strip() for w in text.split(",") if w.strip()]
    if kind == "bool":
        truth = {"on": True, "true": True, "1": True, "off": False, "false": False, "0": False}
        bad = [w for w in words if w.lower() not in truth]
        if bad:
            raise SystemExit(f"{option} is a switch: values are on/off (or true/false), not "
                             f"{', '.join(bad)}")
        return [truth[w.lower()] for w in words]
    if kind != "float":
        raise SystemExit(f"{option} is a {kind} field; the probe takes float or bool fields")
    return [float(w) for w in words]


def run_probe(option: str, values: Sequence[float | bool], *, grid: bool = True,
              out: str | None = None, what: str | None = None, extra: Extra | None = None,
              columns: Sequence[Column] = ()) -> list[dict[str, Any]]:
    """Probe every value in turn (each continues from the previous one's states), write the
    JSON (default docs/figures/<option>_probe.json) and print the markdown tables."""
    pilot = pilot_subject()
    t = time.perf_counter()
    entries: list[dict[str, Any]] = []
    for v in values:
        entries.append(probe_value(pilot, option, v, entries[-1]["states"] if entries else None,
                                   grid, extra))
    doc = {"what": what or (
               f"scripts/option_probe.py {option} {','.join(_value(v) for v in values)}: pilot, "
               "Table 2-7 conditions (AFO left, cycle from the right toe-off), fast search as "
               "scripts/model_report.py, continuation in the value; pilot Table 2-5 grid "
               "without an AFO"),
           "seconds": time.perf_counter() - t, "entries": entries}
    path = Path(out or f"docs/figures/{option}_probe.json")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1, default=float) + "\n")
    print(markdown(option, entries, columns))
    return entries


def main() -> None:
    fields = {f.name for f in dataclasses.fields(ModelOptions)}
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("option", choices=sorted(fields), metavar="OPTION",
                    help="a float or bool ModelOptions field")
    ap.add_argument("values", help="comma-separated values, the first normally the default "
                                   "(on/off for a switch)")
    ap.add_argument("--out", help="JSON file (default docs/figures/<option>_probe.json)")
    ap.add_argument("--no-grid", action="store_true", help="skip the pilot's sensitivity grid")
    args = ap.parse_args()
    run_probe(args.option, parse_values(args.option, args.values), grid=not args.no_grid,
              out=args.out)


if __name__ == "__main__":
    main()
