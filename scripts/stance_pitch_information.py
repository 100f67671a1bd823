"""How much the AFO shank's pitch over its stance says about the other leg's toe-off.

    .venv/bin/python scripts/stance_pitch_information.py [--stature 1.78 --mass 68.4
        --sex male --k-afo 3.4 --cycles 20 --seed 3]

An ``afogait synth`` session -> ``analyze_session`` (the IMU pipeline, with trajectories) ->
for every feasible cycle matched to the truth: the solved cycle's forward pass and the truth
cycle's, the AFO shank's pitch (Eq. 3-7, knee - hip) over the AFO stance (heel strike to next
toe-off, 60 points of normalised time), and how far apart they are (RMS, max) beside the
solution's error in the other leg's swing time and the first double stance (which ends at
that leg's toe-off). If solutions with a wrong unimpaired swing had visibly different stance
pitch traces, fitting the whole trace would pin that swing (docs/inverse.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.analysis.session import analyze_session, subject_anthropometry  # noqa: E402
from app.imu.forward import SynthConfig, synthesize_session  # noqa: E402
from app.imu.synthetic import session_to_csv  # noqa: E402
from app.model.cycle import run_forward  # noqa: E402
from app.model.parameters import LumpedParameters, ModelOptions  # noqa: E402
from app.model.state import InitialState  # noqa: E402


def stance_pitch(t_s: list[float], theta_deg: list[list[float]], events_s: list[float],
                 n: int = 60) -> np.ndarray:
    """The left (AFO) shank's pitch, theta_12 - theta_11, at n points of its stance."""
    th = np.asarray(theta_deg)
    u = np.linspace(0.0, 1.0, n)
    return np.interp(events_s[1] + u * (events_s[4] - events_s[1]), np.asarray(t_s),
                     th[:, 1] - th[:, 0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stature", type=float, default=1.78)
    ap.add_argument("--mass", type=float, default=68.4)
    ap.add_argument("--sex", default="male")
    ap.add_argument("--k-afo", type=float, default=3.4)
    ap.add_argument("--cycles", type=int, default=20)
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()
    subject = {"stature_m": args.stature, "mass_kg": args.mass, "sex": args.sex}
    a = subject_anthropometry(subject)
    synth = synthesize_session(SynthConfig(stature_m=args.stature, mass_kg=args.mass,
                                           sex=args.sex, k_afo_nm_per_deg=args.k_afo,
                                           afo_side="left", cycles=args.cycles, seed=args.seed))
    truth = synth.truth["cycles"]
    analysed = analyze_session(session_to_csv(synth.session).encode(), source_name="s.csv",
                               content_type="text/csv", subject=subject,
                               k_afo_nm_per_deg=args.k_afo, afo_side="left", workers=2,
                               include_trajectories=True)
    rows = []
    for c in analysed["cycles"]:
        if not c["feasible"]:
            continue
        tr = min(truth, key=lambda t: abs(t["t_toe_off_s"] - c["t_toe_off_s"]))
        if abs(tr["t_toe_off_s"] - c["t_toe_off_s"]) > 0.05:
            continue
        init = InitialState(tuple(tr["initial_state"]["theta_deg"]),
                            tuple(tr["initial_state"]["thetadot_deg_s"]), "left")
        f = run_forward(a, LumpedParameters.from_dict(tr["lumped_parameters"]), init,
                        k_afo_nm_per_deg=args.k_afo, afo_side="left", options=ModelOptions())
        d = (stance_pitch(c["trajectory"]["t_s"], c["trajectory"]["theta_deg"], c["events_s"])
             - stance_pitch(f.t_s, f.theta_deg, f.events_s))
        rows.append((c["gait"]["swing_time_right_s"] - tr["gait"]["swing_time_right_s"],
                     c["gait"]["double_stance_1_s"] - tr["gait"]["double_stance_1_s"],
                     float(np.sqrt(np.mean(d**2))), float(np.max(np.abs(d)))))
    r = np.array(rows)
    print("per matched feasible cycle: other-leg swing error (s), first double stance error "
          "(s), AFO stance pitch difference RMS and max (deg)")
    for row in r:
        print(f"  {row[0]:+.3f}  {row[1]:+.3f}  {row[2]:.2f}  {row[3]:.2f}")
    small = np.abs(r[:, 0]) < 0.005
    large = np.abs(r[:, 0]) >= 0.01
    print(f"{len(r)} cycles; median RMS pitch difference where |swing error| < 5 ms: "
          f"{np.median(r[small, 2]) if small.any() else float('nan'):.2f} deg "
          f"({int(small.sum())}); where >= 10 ms: "
          f"{np.median(r[large, 2]) if large.any() else float('nan'):.2f} deg "
          f"({int(large.sum())})")


if __name__ == "__main__":
    main()
