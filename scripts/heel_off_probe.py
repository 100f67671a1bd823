"""Does a heel-off of the flat single-stance foot (``ModelOptions.stance_heel_off``) unload the
AFO before double stance, and with it the front foot's negative vertical force? (docs/model.md
4, addition 12, and 6: the stance foot stays flat until the other heel strikes; the AFO
conditions' worst front-foot force is the AFO spring's recoil at the back ankle, 22-23 deg
dorsiflexed after the flat-foot single stance.)

scripts/option_probe.py's protocol for the option off and on (the "on" searches also continue
from the "off" states), with each single stance's heel-off added at every found gait: its time
as a fraction of that single stance and the locked ankle angle, or the ankle at the heel strike
where the heel stays down.

    .venv/bin/python scripts/heel_off_probe.py [--out docs/figures/heel_off_probe.json]
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np
from option_probe import run_probe

from app.model import kernel as K  # noqa: N812
from app.model.anthropometry import Anthropometry
from app.model.parameters import DEFAULT_LUMPED_PARAMETERS, ModelOptions
from app.model.params_vector import parameter_vector
from app.model.search import SearchResult


def heel_offs(pilot: Anthropometry, k: float, options: ModelOptions,
              found: SearchResult) -> dict[str, Any]:
    """The kernel's recorded pass from the search's state: each single stance's heel-off (the
    first record of it on the toe, where the stance ankle is locked: its rate exactly 0)."""
    side_of_afo = "left" if k > 0 else "none"
    P = parameter_vector(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=k,
                         afo_side=side_of_afo, options=options)
    state = found.initial_state
    theta = np.radians(np.asarray(state.theta_deg, float))
    thetadot = np.radians(np.asarray(state.thetadot_deg_s, float))
    nmax = int(4 * options.max_phase_time_s / options.dt_s) + 400
    rec = (np.zeros(nmax), np.zeros((nmax, 6)), np.zeros((nmax, 6)), np.zeros((nmax, 2)),
           np.zeros(nmax, np.int64), np.zeros((nmax, 2)))
    res = np.zeros(K.NRES)
    K.run_cycle(P, theta, thetadot, 1, *rec, res)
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
    return {"heel_off": out}


def heel_cell(c: dict[str, Any]) -> str:
    parts = []
    for side in ("left", "right"):
        h = c["heel_off"][side]
        if h.get("heel_off"):
            parts.append(f"{h['fraction_of_single_stance']:.2f} ({h['locked_ankle_deg']:.1f}°)")
        else:
            parts.append("none" + (f" ({h['ankle_at_heel_strike_deg']:.1f}°)"
                                   if "ankle_at_heel_strike_deg" in h else ""))
    return " / ".join(parts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="docs/figures/heel_off_probe.json")
    args = ap.parse_args()
    run_probe("stance_heel_off", [False, True], out=args.out, extra=heel_offs,
              what="scripts/heel_off_probe.py: scripts/option_probe.py stance_heel_off off,on "
                   "with each single stance's heel-off",
              columns=[("heel-off, fraction of single stance L / R (locked ankle)",
                        heel_cell)])


if __name__ == "__main__":
    main()
