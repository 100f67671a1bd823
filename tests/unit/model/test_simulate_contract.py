"""simulate() and `afogait simulate --json` follow the issue 2 contract."""

import json
import math

import pytest

from app.cli import main
from app.errors import InputError
from app.model.anthropometry import anthropometry_from_stature, pilot_subject
from app.model.cycle import simulate

INIT = {"theta_deg": [20, 0, -20, -15, 35, 0], "thetadot_deg_s": [-150, 0, 150, 150, 200, 0]}
GAIT_KEYS = {
    "step_length_left_m", "step_length_right_m", "swing_time_left_s", "swing_time_right_s",
    "stance_time_left_s", "stance_time_right_s", "cycle_time_s", "walking_speed_m_s",
    "si_step_length_pct", "si_swing_time_pct", "energy_j",
}
ANTHRO_KEYS = {"upper_leg_m", "lower_leg_m", "ankle_height_m", "foot_length_m",
               "heel_length_m", "upper_leg_kg", "lower_leg_kg", "foot_kg", "upper_body_kg"}


def _no_nan(x) -> bool:
    if isinstance(x, dict):
        return all(_no_nan(v) for v in x.values())
    if isinstance(x, list):
        return all(_no_nan(v) for v in x)
    return not (isinstance(x, float) and not math.isfinite(x))


def test_document_has_the_contract_keys_and_no_nan() -> None:
    doc = simulate(pilot_subject(), initial_state=INIT).to_dict()
    assert doc["status"] in ("complete", "incomplete")
    assert set(doc["anthropometry"]) >= ANTHRO_KEYS
    assert len(doc["initial_state"]["theta_deg"]) == 6
    assert len(doc["events_s"]) == 5
    assert set(doc["gait"]) >= GAIT_KEYS
    tr = doc["trajectory"]
    n = len(tr["t_s"])
    assert n >= 1 and len(tr["theta_deg"]) == n and len(tr["phase"]) == n
    assert all(len(row) == 6 for row in tr["thetadot_deg_s"])
    assert len(tr["hip_xy_m"]) == n and len(tr["hip_xy_m"][0]) == 2
    assert _no_nan(doc)
    json.dumps(doc, allow_nan=False)


def test_incomplete_gait_names_phase_and_reason() -> None:
    # a state that falls: far too slow to reach heel strike
    doc = simulate(pilot_subject(), initial_state={
        "theta_deg": [5, 0, -5, -5, 20, 0], "thetadot_deg_s": [0, 0, 0, 0, 0, 0]}).to_dict()
    if doc["status"] == "incomplete":
        assert doc["phase"] and doc["reason"]
        assert doc["global_error"] is None


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"k_afo_nm_per_deg": -1, "afo_side": "left"}, "k_afo"),
     ({"k_afo_nm_per_deg": 3.4, "afo_side": "middle"}, "afo_side"),
     ({"start_side": "up"}, "start_side"),
     ({"k_afo_nm_per_deg": 3.4, "afo_side": "none"}, "k_afo"),
     ({"output_dt_s": 5.0}, "output_dt_s")],
)
def test_bad_simulate_inputs_raise_input_error(kwargs, field) -> None:
    with pytest.raises(InputError) as exc:
        simulate(anthropometry_from_stature(1.78, 68.4, "male"), initial_state=INIT, **kwargs)
    assert exc.value.problems[0].field == field


def test_cli_prints_one_json_object(tmp_path, capsys) -> None:
    f = tmp_path / "init.json"
    f.write_text(json.dumps(INIT))
    code = main(["simulate", "--stature", "1.78", "--mass", "68.4", "--sex", "male",
                 "--initial", str(f), "--json"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["anthropometry"]["upper_leg_m"] == pytest.approx(0.257 * 1.78)


def test_cli_errors_go_to_stderr_with_nonzero_exit(tmp_path, capsys) -> None:
    f = tmp_path / "p.json"
    f.write_text('{"k_bad": 1}')
    code = main(["simulate", "--stature", "1.78", "--mass", "68.4", "--sex", "male",
                 "--params", str(f), "--initial", str(f), "--json"])
    assert code == 2
    err = capsys.readouterr().err
    assert "k_bad" in err


def test_cli_takes_measured_anthropometry_from_a_file(tmp_path, capsys) -> None:
    """--anthropometry (Table 3-4 form) replaces the Table 2-1 ratios; a bad file names it."""
    f = tmp_path / "init.json"
    f.write_text(json.dumps(INIT))
    a = tmp_path / "pilot.json"
    a.write_text(json.dumps(pilot_subject().to_dict()))
    code = main(["simulate", "--stature", "1.78", "--mass", "68.4", "--sex", "male",
                 "--anthropometry", str(a), "--initial", str(f), "--json"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["anthropometry"]["upper_leg_m"] == pytest.approx(pilot_subject().upper_leg_m)
    a.write_text("[1, 2]")
    code = main(["simulate", "--stature", "1.78", "--mass", "68.4", "--sex", "male",
                 "--anthropometry", str(a), "--initial", str(f), "--json"])
    assert code == 2
    assert "anthropometry" in capsys.readouterr().err


def test_cli_defaults_follow_the_body_unless_lumped_scaling_is_none(tmp_path, capsys) -> None:
    """Without --params the body's defaults (the pilot's scaled by dynamic similarity); a partial
    --params file keeps the body's defaults for the keys it leaves out; --lumped-scaling none
    gives the pilot's numbers to every body."""
    from app.model.parameters import DEFAULT_LUMPED_PARAMETERS, default_lumped_parameters

    f = tmp_path / "init.json"
    f.write_text(json.dumps(INIT))
    p = tmp_path / "params.json"
    p.write_text('{"k_122": 25}')
    body = ["simulate", "--stature", "1.55", "--mass", "48", "--sex", "female",
            "--initial", str(f), "--json"]
    scaled = default_lumped_parameters(anthropometry_from_stature(1.55, 48.0, "female"))

    assert main(body) == 0
    assert json.loads(capsys.readouterr().out)["lumped_parameters"] == scaled.to_dict()
    assert main([*body, "--params", str(p)]) == 0
    used = json.loads(capsys.readouterr().out)["lumped_parameters"]
    assert used == {**scaled.to_dict(), "k_122": 25.0}
    assert main([*body, "--lumped-scaling", "none"]) == 0
    assert json.loads(capsys.readouterr().out)["lumped_parameters"] == (
        DEFAULT_LUMPED_PARAMETERS.to_dict())
    assert scaled.k_112 < DEFAULT_LUMPED_PARAMETERS.k_112
