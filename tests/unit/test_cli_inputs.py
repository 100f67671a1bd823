"""Bad files and options given to the CLI: one line on stderr naming what is wrong, exit 2,
never a traceback."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.cli import main
from app.errors import InputError
from app.model.parameters import ModelOptions

SUBJECT = ["--stature", "1.78", "--mass", "68.4", "--sex", "male"]


def _one_line_error(capsys: pytest.CaptureFixture[str], code: int, *words: str) -> str:
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    for w in words:
        assert w in err, err
    return err


@pytest.mark.parametrize("option", ["--initial", "--params", "--anthropometry", "--options"])
def test_simulate_names_a_file_that_is_not_utf8(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], option: str
) -> None:
    bad = tmp_path / "latin1.json"
    bad.write_bytes(b'{"caf\xe9": 1}')
    code = main(["simulate", *SUBJECT, option, str(bad)])
    _one_line_error(capsys, code, "not UTF-8", option.strip("-"))


def test_whatif_names_an_analysis_file_that_is_not_utf8(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "analysis.json"
    bad.write_bytes(b"\xff\xfe{}")
    code = main(["whatif", *SUBJECT, "--from-analysis", str(bad)])
    _one_line_error(capsys, code, "not UTF-8", "from_analysis")


@pytest.mark.parametrize(
    ("options", "field", "words"),
    [
        ([1, 2, 3], "options", "must be a JSON object"),
        ("fast", "options", "must be a JSON object"),
        ({"dt_s": "fast"}, "dt_s", '"fast" is not a number'),
        ({"dt_s": None}, "dt_s", "null is not a number"),
        ({"dt_s": True}, "dt_s", "true is not a number"),
        ({"impact": ["plastic"]}, "impact", "is not a string"),
    ],
)
def test_simulate_options_of_the_wrong_json_type_are_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], options: object, field: str, words: str
) -> None:
    path = tmp_path / "options.json"
    path.write_text(json.dumps(options))
    code = main(["simulate", *SUBJECT, "--options", str(path)])
    _one_line_error(capsys, code, f"field '{field}'", words)


def test_model_options_from_a_dict_keep_accepting_json_integers() -> None:
    assert ModelOptions.from_dict({"dt_s": 0.001, "knee_stop_k_nm_per_rad": 900}) == ModelOptions(
        dt_s=0.001, knee_stop_k_nm_per_rad=900.0)
    assert ModelOptions.from_dict(None) == ModelOptions.from_dict({}) == ModelOptions()
    with pytest.raises(InputError) as info:
        ModelOptions.from_dict([])  # type: ignore[arg-type]
    assert info.value.problems[0].field == "options"


def test_synth_outputs_get_the_umasks_permissions_and_a_failed_write_keeps_older_files(
        tmp_path) -> None:
    import os
    import stat

    from app.commands.synth import _write_all

    old = os.umask(0o022)
    try:
        session, truth = tmp_path / "s.csv", tmp_path / "t.json"
        _write_all([(session, "a\n"), (truth, "{}")])
        assert stat.S_IMODE(session.stat().st_mode) == 0o644
        assert stat.S_IMODE(truth.stat().st_mode) == 0o644
        # the second target cannot be replaced (a non-empty folder): nothing new is left, the
        # session written by the earlier run stays as it was
        blocked = tmp_path / "blocked"
        blocked.mkdir()
        (blocked / "x").write_text("x")
        with pytest.raises(InputError):
            _write_all([(session, "b\n"), (blocked, "{}")])
        assert session.read_text() == "b\n"  # its own rename had succeeded: overwritten, kept
        fresh = tmp_path / "fresh.csv"
        with pytest.raises(InputError):
            _write_all([(fresh, "c\n"), (blocked, "{}")])
        assert not fresh.exists()  # created by the failed run: removed
        assert sorted(p.name for p in tmp_path.iterdir()) == ["blocked", "s.csv", "t.json"]
    finally:
        os.umask(old)


def test_a_synth_write_that_fails_before_any_rename_leaves_no_temporary(tmp_path) -> None:
    """The second temporary cannot be made (its folder is gone): the first one, already
    written, is removed and nothing is renamed into place."""
    from app.commands.synth import _write_all

    with pytest.raises(InputError, match="cannot write"):
        _write_all([(tmp_path / "s.csv", "a\n"), (tmp_path / "gone" / "t.json", "{}")])
    assert list(tmp_path.iterdir()) == []


def test_a_synth_write_whose_chmod_fails_closes_and_removes_its_temporary(
    tmp_path, monkeypatch
) -> None:
    """fchmod refused on the first temporary: its descriptor is closed (the file object owns it
    before the chmod), the temporary is removed, and the error names the output."""
    import os

    from app.commands import synth

    opened: list[int] = []
    real_mkstemp = synth.tempfile.mkstemp

    def mkstemp(*args, **kwargs):
        fd, name = real_mkstemp(*args, **kwargs)
        opened.append(fd)
        return fd, name

    def refuse(fd: int, mode: int) -> None:
        raise PermissionError(1, "Operation not permitted", "s.csv")

    monkeypatch.setattr(synth.tempfile, "mkstemp", mkstemp)
    monkeypatch.setattr(synth.os, "fchmod", refuse)
    with pytest.raises(InputError, match="cannot write"):
        synth._write_all([(tmp_path / "s.csv", "a\n")])
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(OSError):
        os.fstat(opened[0])  # closed


@pytest.mark.parametrize("seed", ["-3", "-1"])
@pytest.mark.parametrize("command", ["synth", "analyze"])
def test_a_negative_seed_is_refused_naming_seed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str, seed: str
) -> None:
    """A negative seed was numpy's traceback ("expected non-negative integer")."""
    if command == "synth":
        args = ["synth", *SUBJECT, "--afo-side", "left", "-o", str(tmp_path / "s.csv"),
                "--truth", str(tmp_path / "t.json")]
    else:
        example = Path(__file__).resolve().parents[2] / "docs/examples/walk_canonical.csv"
        args = ["analyze", str(example), *SUBJECT, "--k-afo", "3.4", "--afo-side", "left"]
    code = main([*args, "--seed", seed, "--quiet"])
    _one_line_error(capsys, code, "field 'seed'", "is negative; give an integer >= 0")
    assert not (tmp_path / "s.csv").exists()
