"""simulate() and `afogait simulate --json` follow the issue 2 contract."""

import json
import math

import pytest

from app.cli import main
from app.errors import InputError
from app.model.anthropometry import anthropometry_from_stature, pilot_subject
from app.model.cycle import default_initial_state, simulate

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
    """A state without velocity cannot walk: the hip sinks during the first phase (the swing
    of the leg whose toe-off starts the cycle), and the document says so instead of inventing
    a gait."""
    doc = simulate(pilot_subject(), initial_state={
        "theta_deg": [5, 0, -5, -5, 20, 0], "thetadot_deg_s": [0, 0, 0, 0, 0, 0]}).to_dict()
    assert doc["status"] == "incomplete"
    assert doc["phase"] == doc["phase_names"][0] == "swing_right"
    assert doc["reason"] == "collapse: the hip dropped below half the leg length"
    assert doc["global_error"] is None
    assert doc["end_state"] is None and doc["error_vectors"] is None
    assert doc["events_s"][0] == 0.0 and doc["events_s"][1:] == [None] * 4
    assert all(v is None for v in doc["gait"].values())
    assert set(doc["trajectory"]["phase"]) == {"swing_right"}


def _problem(**kwargs):
    with pytest.raises(InputError) as exc:
        simulate(anthropometry_from_stature(1.78, 68.4, "male"),
                 **{"initial_state": INIT, **kwargs})
    assert len(exc.value.problems) == 1
    return exc.value.problems[0]


@pytest.mark.parametrize(
    ("kwargs", "field", "message"),
    [({"k_afo_nm_per_deg": -1, "afo_side": "left"}, "k_afo",
      "-1 is outside the allowed range [0, 20] Nm/deg"),
     ({"k_afo_nm_per_deg": 20.5, "afo_side": "left"}, "k_afo",
      "20.5 is outside the allowed range [0, 20] Nm/deg"),
     ({"k_afo_nm_per_deg": float("nan"), "afo_side": "left"}, "k_afo",
      "nan is outside the allowed range [0, 20] Nm/deg"),
     ({"k_afo_nm_per_deg": "stiff", "afo_side": "left"}, "k_afo",
      "must be a number in [0, 20] Nm/deg"),
     ({"k_afo_nm_per_deg": None, "afo_side": "left"}, "k_afo",
      "must be a number in [0, 20] Nm/deg"),
     ({"k_afo_nm_per_deg": 3.4, "afo_side": "middle"}, "afo_side",
      "'middle' is not one of 'left', 'right', 'none'"),
     ({"start_side": "up"}, "start_side", "'up' is not one of 'left', 'right'"),
     ({"k_afo_nm_per_deg": 3.4, "afo_side": "none"}, "k_afo",
      "k_afo must be 0 when afo_side is 'none'"),
     ({"output_dt_s": 5.0}, "output_dt_s", "5.0 is outside [0.001, 0.1] s"),
     ({"output_dt_s": 0.0005}, "output_dt_s", "0.0005 is outside [0.001, 0.1] s"),
     ({"output_dt_s": "fine"}, "output_dt_s", "must be a number"),
     ({"output_dt_s": None}, "output_dt_s", "must be a number"),
     ({"initial_state": [INIT["theta_deg"], INIT["thetadot_deg_s"]]}, "initial",
      "must be an object {theta_deg: [6], thetadot_deg_s: [6]}"),
     ({"initial_state": {**INIT, "omega": 1, "alpha": 2}}, "alpha",
      "unknown key(s) alpha, omega; allowed: theta_deg, thetadot_deg_s"),
     ({"initial_state": {"theta_deg": INIT["theta_deg"]}}, "thetadot_deg_s", "missing"),
     ({"initial_state": {"thetadot_deg_s": INIT["thetadot_deg_s"]}}, "theta_deg", "missing")],
)
def test_bad_simulate_inputs_raise_input_error(kwargs, field, message) -> None:
    problem = _problem(**kwargs)
    assert problem.field == field
    assert problem.message == message


def test_an_initial_state_for_the_other_side_is_rejected() -> None:
    """A complete InitialState built for the left toe-off cannot start a cycle from the right
    one: the error names both sides."""
    a = anthropometry_from_stature(1.78, 68.4, "male")
    left = default_initial_state(a, "left")
    assert left.start_side == "left"
    problem = _problem(initial_state=left, start_side="right")
    assert problem.field == "start_side"
    assert problem.message == "initial state is for start_side 'left', not 'right'"
    # the same state with its own side is accepted
    assert simulate(a, initial_state=left, start_side="left").start_side == "left"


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
