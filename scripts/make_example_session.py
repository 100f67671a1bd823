"""Regenerate ``docs/examples/walk_canonical.csv``, the README quickstart's session.

    .venv/bin/python scripts/make_example_session.py [--check]

An ``afogait synth`` session (the forward model's gait with cycle-to-cycle variability, seen by
the simulated IMU on the AFO calf) of the quickstart's patient: 1.72 m, 68 kg, female, a
1.2 Nm/deg AFO on the left. Its metadata lines are the quickstart device's (serial BNO055-0042,
the serial the README registers, and a start time), so the upload gets a recording date. The
inverse mode fits its cycles, so the quickstart shows feasible cycles, trends and FHIR
Observations (the example before 2026-12-25, made with the analytic test walk, had none fitted
under the model's current defaults). ``--check``: analyse the file and print its summary.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.cli import main  # noqa: E402

EXAMPLE = ROOT / "docs" / "examples" / "walk_canonical.csv"
PATIENT = {"stature": "1.72", "mass": "68", "sex": "female", "k_afo": "1.2", "side": "left"}
HEADER = [
    "# device_serial: BNO055-0042",
    "# sample_rate_hz: 100.0",
    "# placement: afo_calf",
    "# side: left",
    "# firmware: afo-logger 1.3",
    "# start_time: 2026-11-30T09:15:00+00:00",
]
CYCLES, SEED = 6, 7


def synthesize() -> str:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        code = main(["synth", "--stature", PATIENT["stature"], "--mass", PATIENT["mass"],
                     "--sex", PATIENT["sex"], "--k-afo", PATIENT["k_afo"], "--afo-side",
                     PATIENT["side"], "--cycles", str(CYCLES), "--seed", str(SEED), "-o",
                     str(out / "walk.csv"), "--truth", str(out / "truth.json"), "--quiet"])
        if code != 0:
            raise SystemExit(code)
        lines = (out / "walk.csv").read_text().splitlines()
    data = [line for line in lines if not line.startswith("#")]
    return "\n".join([*HEADER, *data]) + "\n"


def check() -> None:
    from app.analysis.session import analyze_session

    doc = analyze_session(EXAMPLE.read_bytes(), source_name=EXAMPLE.name,
                          content_type="text/csv",
                          subject={"stature_m": float(PATIENT["stature"]),
                                   "mass_kg": float(PATIENT["mass"]), "sex": PATIENT["sex"]},
                          k_afo_nm_per_deg=float(PATIENT["k_afo"]), afo_side=PATIENT["side"],
                          workers=2)
    s = doc["summary"]
    print(json.dumps({"n_cycles": s["n_cycles"], "n_feasible": s["n_feasible"],
                      **{k: s["gait"][k]["mean"] for k in
                         ("walking_speed_m_s", "si_step_length_pct") if k in s["gait"]}}))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="analyse it and print the summary")
    args = parser.parse_args()
    if not args.check:
        EXAMPLE.write_text(synthesize())
        print(f"wrote {EXAMPLE.relative_to(ROOT)}")
    check()
