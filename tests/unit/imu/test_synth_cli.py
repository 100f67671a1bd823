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


def _synth_args(out: str, truth: str, *extra: str) -> list[str]:
    return ["synth", "--stature", "1.78", "--mass", "68.4", "--sex", "male", "--afo-side", "left",
            "--k-afo", "3.4", "--cycles", "3", "--quiet",
            "--anthropometry", str(DATA / "pilot_anthropometry.json"),
            "--initial", str(DATA / "pilot_afo_left_initial_state.json"),
            "-o", out, "--truth", truth, *extra]


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        (["--noise-acc", "nan"], "acc_noise_m_s2"),
        (["--noise-gyr", "inf"], "gyr_noise_deg_s"),
        (["--noise-scale", "nan"], "noise_scale"),
        (["--rate", "1e7"], "rate"),
        (["--rate", "5"], "rate"),
        (["--rate", "nan"], "rate"),
        (["--lead-in", "nan"], "lead_in"),
    ],
)
def test_synth_refuses_non_finite_noise_and_rates_out_of_range_before_any_work(
    tmp_path, capsys, extra, field
):
    out, truth = tmp_path / "s.csv", tmp_path / "t.json"
    assert main(_synth_args(str(out), str(truth), *extra)) == 2
    err = capsys.readouterr().err
    assert f"field '{field}'" in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("out", "truth", "field", "words"),
    [
        ("/nonexistent/dir/s.csv", "{tmp}/t.json", "output", "does not exist"),
        ("{tmp}", "{tmp}/t.json", "output", "is a folder"),
        ("{tmp}/s.csv", "/nonexistent/t.json", "truth", "does not exist"),
        ("{tmp}/s.csv", "{tmp}/s.csv", "truth", "same file"),
    ],
)
def test_synth_checks_every_output_path_before_writing_anything(
    tmp_path, capsys, out, truth, field, words
):
    code = main(_synth_args(out.format(tmp=tmp_path), truth.format(tmp=tmp_path)))
    err = capsys.readouterr().err
    assert code == 2 and f"field '{field}'" in err and words in err, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []  # no session written before the truth failed


def test_synth_leaves_no_partial_output_when_a_write_fails(tmp_path, capsys, monkeypatch):
    import app.commands.synth as synth

    real = synth.os.replace
    calls = []

    def fail_second(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(28, "No space left on device", str(dst))
        real(src, dst)

    monkeypatch.setattr(synth.os, "replace", fail_second)
    out, truth = tmp_path / "s.csv", tmp_path / "t.json"
    assert main(_synth_args(str(out), str(truth))) == 2
    assert "No space left" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # neither file, no temporaries
