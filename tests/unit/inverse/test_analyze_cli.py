"""``afogait analyze`` end to end on a session that ``afogait synth`` recorded from the model."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.cli import main

DATA = Path(__file__).parent / "data"
SUBJECT_ARGS = ["--stature", "1.78", "--mass", "68.4", "--sex", "male"]


@pytest.fixture(scope="module")
def session_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "session.csv"
    truth = out.with_name("truth.json")
    code = main(
        [
            "synth",
            *SUBJECT_ARGS,
            "--k-afo",
            "3.4",
            "--afo-side",
            "left",
            "--cycles",
            "4",
            "--seed",
            "2",
            "--initial",
            str(DATA / "walking_initial_state.json"),
            "--quiet",
            "-o",
            str(out),
            "--truth",
            str(truth),
        ]
    )
    assert code == 0
    return out


def test_analyze_prints_cycles_and_a_summary_and_reports_progress_on_stderr(
    session_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # --options as for simulate: the pilot's model is the same under either constants scaling,
    # so the unscaled one changes nothing here but the switch each entry reports
    options = tmp_path / "options.json"
    options.write_text(json.dumps({"constants_scaling": "none"}))
    capsys.readouterr()
    code = main(
        [
            "analyze",
            str(session_file),
            *SUBJECT_ARGS,
            "--k-afo",
            "3.4",
            "--afo-side",
            "left",
            "--workers",
            "2",
            "--options",
            str(options),
            "--json",
        ]
    )
    captured = capsys.readouterr()
    assert code == 0
    doc = json.loads(captured.out)
    assert "analyze" in captured.err  # the progress bar
    assert doc["cycles"], "the session has walking cycles"
    for cycle in doc["cycles"]:
        assert set(cycle) >= {
            "index",
            "initial_conditions",
            "lumped_parameters",
            "gait",
            "constraint_residuals",
            "feasible",
        }
        assert "trajectory" not in cycle  # only with --trajectories
        assert cycle["model_options"]["constants_scaling"] == "none"
    summary = doc["summary"]
    assert summary["n_cycles"] == len(doc["cycles"])
    assert summary["n_feasible"] == sum(c["feasible"] for c in doc["cycles"])
    assert summary["n_feasible"] + summary["n_excluded"] == summary["n_cycles"]
    for stats in summary["gait"].values():
        assert set(stats) == {"mean", "sd", "n"}


def test_a_missing_file_is_an_input_error_with_exit_code_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["analyze", str(tmp_path / "nope.csv"), *SUBJECT_ARGS, "--afo-side", "left"])
    assert code == 2
    assert "nope.csv" in capsys.readouterr().err


def test_a_bad_subject_is_named(session_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(
        ["analyze", str(session_file), "--stature", "3.5", "--mass", "68", "--sex", "male",
         "--afo-side", "left", "--quiet"]
    )
    assert code == 2
    assert "stature_m" in capsys.readouterr().err


def test_a_bad_model_option_is_named_before_any_solving(
    session_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    options = tmp_path / "options.json"
    options.write_text(json.dumps({"constants_scaling": "cubic"}))
    code = main(["analyze", str(session_file), *SUBJECT_ARGS, "--afo-side", "left", "--quiet",
                 "--options", str(options)])
    err = capsys.readouterr().err
    assert code == 2
    assert "constants_scaling" in err and "similarity" in err and "Traceback" not in err


def test_a_cell_over_csvs_field_limit_is_located_not_a_traceback(
    session_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = session_file.read_text().splitlines()
    header = next(k for k, line in enumerate(lines) if line.startswith("t_s"))
    cells = lines[header + 5].split(",")
    cells[2] = "x" * 140_000
    lines[header + 5] = ",".join(cells)
    bad = tmp_path / "longcell.csv"
    bad.write_text("\n".join(lines) + "\n")
    code = main(["analyze", str(bad), *SUBJECT_ARGS, "--afo-side", "left", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert f"row {header + 6}" in err and "not a number" in err and "Traceback" not in err
    assert len(err.splitlines()) == 1
