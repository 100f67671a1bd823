"""`afogait synth` on the real forward model (app.model.cycle.simulate), end to end.

The start state is a complete (not yet periodic) cycle of the pilot subject (Table
2-1, measured anthropometry) with a 3.4 Nm/deg AFO on the left, found by the model's grid
search; it is stored in tests/data so that the test does not run the 3-minute search.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.cli import main
from app.imu.forward import round_trip_errors
from app.imu.io import load_session
from app.imu.pipeline import extract_cycles

DATA = Path(__file__).resolve().parents[2] / "data"


def run_synth(tmp_path: Path, *extra: str) -> tuple[Path, dict]:
    out, truth = tmp_path / "session.csv", tmp_path / "truth.json"
    code = main(
        [
            "synth",
            "--stature",
            "1.78",
            "--mass",
            "68.4",
            "--sex",
            "male",
            "--k-afo",
            "3.4",
            "--afo-side",
            "left",
            "--cycles",
            "8",
            "--seed",
            "3",
            "--quiet",
            "--anthropometry",
            str(DATA / "pilot_anthropometry.json"),
            "--initial",
            str(DATA / "pilot_afo_left_initial_state.json"),
            "-o",
            str(out),
            "--truth",
            str(truth),
            *extra,
        ]
    )
    assert code == 0
    return out, json.loads(truth.read_text())


def test_synth_writes_a_valid_session_and_its_truth(tmp_path):
    out, truth = run_synth(tmp_path)
    session = load_session(out.read_bytes(), source_name=out.name)
    assert session.metadata.side == "left" and session.has_orientation
    assert len(truth["cycles"]) == 8
    for c in truth["cycles"]:
        assert c["t_toe_off_s"] < c["t_heel_strike_s"] < c["t_next_toe_off_s"]
        assert c["t_next_toe_off_s"] <= session.t_s[-1] + 1e-6
        assert set(c["gait"]) >= {"swing_time_left_s", "step_length_left_m"}
    assert truth["summary"]["gait"]["swing_time_left_s"]["mean"] > 0
    ex = extract_cycles(session, afo_side="left", min_cycles=1)
    rt = round_trip_errors(ex, truth)
    # a smoke test of the chain on a model still in development; the accuracy table is
    # produced by bench/bench_imu_round_trip.py and reported in docs/imu.md
    assert rt["n_matched"] >= 4
    assert rt["hs_s"]["median"] < 0.05 and rt["swing_s"]["median"] < 0.05
    assert rt["pitch_hs_deg"]["median"] < 5.0


def test_synth_json_output_and_noise_options(tmp_path):
    out = tmp_path / "s.json"
    code = main(
        [
            "synth",
            "--stature",
            "1.78",
            "--mass",
            "68.4",
            "--sex",
            "male",
            "--afo-side",
            "left",
            "--k-afo",
            "3.4",
            "--cycles",
            "3",
            "--quiet",
            "--orientation",
            "none",
            "--noise-scale",
            "0",
            "--anthropometry",
            str(DATA / "pilot_anthropometry.json"),
            "--initial",
            str(DATA / "pilot_afo_left_initial_state.json"),
            "-o",
            str(out),
            "--truth",
            str(tmp_path / "t.json"),
        ]
    )
    assert code == 0
    session = load_session(out.read_bytes(), source_name="s.json")
    assert not session.has_orientation


def test_synth_rejects_bad_options(tmp_path, capsys):
    code = main(
        [
            "synth",
            "--stature",
            "1.78",
            "--mass",
            "68.4",
            "--sex",
            "male",
            "--afo-side",
            "left",
            "--noise-scale",
            "-1",
            "-o",
            str(tmp_path / "s.csv"),
            "--truth",
            str(tmp_path / "t.json"),
        ]
    )
    assert code == 2 and "noise_scale" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(
            [
                "synth",
                "--stature",
                "1.78",
                "--mass",
                "68.4",
                "--sex",
                "male",
                "--afo-side",
                "none",
                "-o",
                "x",
                "--truth",
                "y",
            ]
        )


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        (["--noise-gyr", "-1"], "gyr_noise_deg_s"),
        (["--initial", "/nonexistent.json"], "initial"),
        (["--anthropometry", "/nonexistent.json"], "anthropometry"),
    ],
)
def test_synth_option_rejections_name_the_field(tmp_path, capsys, extra, field):
    code = main(
        [
            "synth",
            "--stature",
            "1.78",
            "--mass",
            "68.4",
            "--sex",
            "male",
            "--afo-side",
            "left",
            "-o",
            str(tmp_path / "s.csv"),
            "--truth",
            str(tmp_path / "t.json"),
            *extra,
        ]
    )
    assert code == 2 and f"field '{field}'" in capsys.readouterr().err
