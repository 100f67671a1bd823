"""Round trip of the IMU pipeline on forward-model sessions: `afogait synth` -> extract_cycles.

Prints, per subject / AFO stiffness / noise level / orientation source, the number of cycles
matched and the median (max) absolute errors of TO, HS, swing time, the shank pitch at TO
and HS and its rate at TO (what the inverse mode's 10 deg/s bands meet), and, on the same
session, the TO error and pitch errors of the rules before 2026-12-13 (gyroscope toe-off
only; the accelerometer path without the ankle-rotation correction, the windowed force term,
the angular-acceleration term, the gate and the stride-tilt correction).
Run: .venv/bin/python bench/bench_imu_round_trip.py [--cycles 40] [--scales 1,0.92,1.06]
[--stiffness 0,3.4,6.9] [--noise 1,2] [--independent-starts]

The accelerometer-only rows use the orientation rows' session with its orientation columns
dropped (same accelerometer and gyroscope samples).

Subjects: the pilot (Table 2-1, measured) and the same body scaled by 0.92 and 1.06, each
started from the pilot state in tests/data (3.4 N m/deg, left) or, where that state does not
complete a cycle for the body and AFO, from the model's periodic-state search.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.errors import InputError  # noqa: E402
from app.imu.events import EventConfig  # noqa: E402
from app.imu.forward import SynthConfig, round_trip_errors, synthesize_session  # noqa: E402
from app.imu.orientation import PitchFilterConfig  # noqa: E402
from app.imu.pipeline import CycleRules, extract_cycles  # noqa: E402
from app.imu.synthetic import ImuNoise  # noqa: E402
from tests.pilot_bodies import scaled_pilot  # noqa: E402

PREVIOUS_EVENTS = EventConfig(to_push_off_window_s=None)
PREVIOUS_FILTER = PitchFilterConfig(
    accel_force_window_s=0.0,
    accel_gate_deg=0.0,
    accel_angacc_deg_per_deg_s2=0.0,
    ankle_offset_m=None,
)
PREVIOUS_RULES = CycleRules(stride_tilt_correction=False)

DATA = ROOT / "tests" / "data"


def fmt(d: dict, unit: float, digits: int) -> str:
    if d["median"] is None:
        return "-"
    return f"{d['median'] * unit:.{digits}f} ({d['max'] * unit:.{digits}f})"


def floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cycles", type=int, default=40)
    ap.add_argument("--scales", type=floats, default=[1.0, 0.92, 1.06])
    ap.add_argument("--stiffness", type=floats, default=[0.0, 3.4, 6.9])
    ap.add_argument("--noise", type=floats, default=[1.0, 2.0])
    ap.add_argument("--independent-starts", action="store_true",
                    help="draw every cycle's start on its own (SynthConfig.chain_pitch=False)")
    args = ap.parse_args()
    init = json.loads((DATA / "pilot_afo_left_initial_state.json").read_text())
    print(
        "| subject | k_AFO | noise | pitch from | matched | TO ms | HS ms | swing ms | "
        "pitch TO deg | pitch HS deg | rate TO deg/s | previous rules: TO ms | pitch TO deg | "
        "pitch HS deg |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for scale in args.scales:
        anth = scaled_pilot(scale)
        for k in args.stiffness:
            for noise_scale in args.noise:
                cfg = SynthConfig(
                    stature_m=anth["stature_m"],
                    mass_kg=anth["body_mass_kg"],
                    sex="male",
                    k_afo_nm_per_deg=k,
                    afo_side="left",
                    cycles=args.cycles,
                    seed=11,
                    noise=ImuNoise().scaled(noise_scale),
                    orientation="euler",
                    initial_state=init,
                    anthropometry=anth,
                    chain_pitch=not args.independent_starts,
                )
                label = f"| pilot x{scale:g} | {k:g} | x{noise_scale:g} | "
                start = ""
                try:
                    result = synthesize_session(cfg)
                except InputError:
                    # the stored pilot state does not walk for this body/AFO: start from
                    # the model's periodic-state search instead (a few seconds)
                    try:
                        result = synthesize_session(replace(cfg, initial_state=None))
                    except InputError as exc:
                        print(f"{label} - | model: {exc} |", flush=True)
                        break
                    start = " (searched start)"
                with_orientation = result.session
                without = replace(with_orientation, euler_deg=None, quat_wxyz=None)
                for source, session in (
                    ("orientation", with_orientation),
                    ("accelerometer", without),
                ):
                    ex = extract_cycles(session, afo_side="left", min_cycles=0)
                    rt = round_trip_errors(ex, result.truth)
                    old = extract_cycles(
                        session,
                        afo_side="left",
                        min_cycles=0,
                        events=PREVIOUS_EVENTS,
                        filter_config=PREVIOUS_FILTER,
                        rules=PREVIOUS_RULES,
                    )
                    ro = round_trip_errors(old, result.truth)
                    print(
                        f"{label}{source}{start} | {rt['n_matched']}/{rt['n_truth']} | "
                        f"{fmt(rt['to_s'], 1e3, 0)} | {fmt(rt['hs_s'], 1e3, 0)} | "
                        f"{fmt(rt['swing_s'], 1e3, 0)} | {fmt(rt['pitch_to_deg'], 1, 1)} | "
                        f"{fmt(rt['pitch_hs_deg'], 1, 1)} | {fmt(rt['rate_to_deg_s'], 1, 0)} | "
                        f"{fmt(ro['to_s'], 1e3, 0)} | "
                        f"{fmt(ro['pitch_to_deg'], 1, 1)} | {fmt(ro['pitch_hs_deg'], 1, 1)} |",
                        flush=True,
                    )


if __name__ == "__main__":
    main()
