"""The periodic gait nearest given lumped parameters (``adapted_search``, docs/model.md 5.7),
and the kernel's batches with one parameter vector per state that it runs on."""

from dataclasses import replace

import numpy as np
import pytest

from app.analysis.whatif import run_whatif, validate_request
from app.errors import InputError
from app.model import kernel as K  # noqa: N812
from app.model.anthropometry import anthropometry_from_stature
from app.model.cycle import run_forward
from app.model.parameters import DEFAULT_LUMPED_PARAMETERS, LumpedParameters, ModelOptions
from app.model.params_vector import parameter_vector
from app.model.search import ADAPT_MAX_UNITS, ADAPT_SCALE, adapted_search, fast_search
from app.model.state import chapter2_arrays

FITTED = LumpedParameters(k_112=132.1, k_122=20.2, r_132=1.49, k_113=26.3, k_123=3.85,
                          k_212=140.5, k_222=19.9, r_232=1.43, k_213=20.5, k_223=7.73)
"""The mean of the 21 feasible cycles' parameters that ``afogait analyze`` fitted to an
``afogait synth`` session (1.78 m 68.4 kg male, 3.4 N m/deg AFO on the left, seed 3): every
cycle reproduced, but no periodic gait with these parameters (E 7.6 from the fast search,
against 2.98 for the synthesiser's own defaults)."""


@pytest.fixture(scope="module")
def male() -> object:
    return anthropometry_from_stature(1.78, 68.4, "male")


def test_a_batch_with_one_parameter_vector_per_state_equals_the_states_run_one_by_one(
        pilot) -> None:
    options = ModelOptions()
    states = np.array([[5.0, -16.4, 24.7, -40.6, 288.2, 450.0],
                       [5.3, -16.5, 24.8, -40.1, 289.9, 450.9],
                       [2.1, -17.8, 22.2, -38.1, 275.0, 450.3]])
    TH, THD, ok = chapter2_arrays(pilot, *states.T, start_side="right")
    assert ok.all()
    params = [DEFAULT_LUMPED_PARAMETERS, replace(DEFAULT_LUMPED_PARAMETERS, k_113=24.0),
              replace(DEFAULT_LUMPED_PARAMETERS, k_212=160.0, r_232=1.7)]
    Ps = np.stack([parameter_vector(pilot, p, k_afo_nm_per_deg=3.4, afo_side="left",
                                    options=options) for p in params])
    together = np.zeros((3, K.NRES))
    K.run_batch(Ps, TH, THD, 1, together)
    for i in range(3):
        alone = np.zeros((1, K.NRES))
        K.run_batch(Ps[i], TH[i:i + 1], THD[i:i + 1], 1, alone)
        np.testing.assert_array_equal(together[i], alone[0])
    assert together[0, K.R_T + 4] != together[1, K.R_T + 4]  # the vectors were used
    with pytest.raises(ValueError, match="2 parameter vectors for 3 states"):
        K.run_batch(Ps[:2], TH, THD, 1, together)


def test_periodic_reference_parameters_are_returned_unchanged(pilot) -> None:
    """The smallest change that makes a periodic gait periodic is none: the parameters come
    back unchanged with the state of the state-only search, which the adapted search runs at
    the model's step alone (``coarse_share=0``, docs/model.md 5.8)."""
    result = adapted_search(pilot, DEFAULT_LUMPED_PARAMETERS, afo_side="none")
    alone = fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, afo_side="none", coarse_share=0.0)
    assert result.search.periodic
    assert result.params == DEFAULT_LUMPED_PARAMETERS
    assert set(result.change_pct().values()) == {0.0}
    np.testing.assert_array_equal(result.search.reduced, alone.reduced)


def test_fitted_parameters_get_a_periodic_gait_from_a_change_of_a_few_percent(male) -> None:
    fixed = fast_search(male, FITTED, k_afo_nm_per_deg=3.4, afo_side="left")
    assert fixed.global_error > 3.0  # the premise: as fitted, no periodic gait

    adapted = adapted_search(male, FITTED, k_afo_nm_per_deg=3.4, afo_side="left")
    assert adapted.search.periodic and adapted.search.method == "adapted"
    # the forward pass from the state found, with the adapted parameters, is that gait
    forward = run_forward(male, adapted.params, adapted.search.initial_state,
                          k_afo_nm_per_deg=3.4, afo_side="left", options=ModelOptions())
    assert forward.complete and forward.global_error <= 3.0
    assert forward.global_error == pytest.approx(adapted.search.global_error, abs=0.05)
    change = adapted.change_pct()
    bound = 100.0 * (np.exp(ADAPT_MAX_UNITS * ADAPT_SCALE) - 1.0)
    assert max(abs(v) for v in change.values()) < 30.0 < bound  # well inside the box
    doc = adapted.to_dict()
    assert doc["mode"] == "minimal" and doc["periodic"]
    assert doc["reference_lumped_parameters"] == FITTED.to_dict()
    assert doc["max_abs_change_pct"] == max(abs(v) for v in change.values())


def test_the_adapted_search_is_deterministic(male) -> None:
    a = adapted_search(male, FITTED, k_afo_nm_per_deg=3.4, afo_side="left", max_evaluations=240)
    b = adapted_search(male, FITTED, k_afo_nm_per_deg=3.4, afo_side="left", max_evaluations=240)
    assert a.params == b.params and a.search.global_error == b.search.global_error
    np.testing.assert_array_equal(a.search.reduced, b.search.reduced)


def test_a_whatif_with_minimal_adaptation_reports_the_change_per_stiffness(male) -> None:
    doc = run_whatif(male, FITTED, afo_side="left", k_afo_values=[3.4], adaptation="minimal",
                     include_trajectory=False)
    (point,) = doc["results"]
    assert point["periodic"] and point["adaptation"]["mode"] == "minimal"
    assert point["lumped_parameters"] == point["adaptation"]["lumped_parameters"]
    assert point["lumped_parameters"] != FITTED.to_dict()
    assert 0 < point["adaptation"]["max_abs_change_pct"] < 30
    # one stiffness: nothing to choose between, so no recommendation, and the reason says why
    assert doc["recommendation"]["k_afo"] is None
    assert "only 1 of 1 stiffnesses gave a periodic gait" in doc["recommendation"]["reason"]
    # the cross-check for other periodic gaits does not apply to adapted parameters, and the
    # document says it did not run (an empty list alone would read as "none found")
    assert doc["alternative_gaits"] == []
    assert doc["cross_check"] == {"checked": False, "reason": "not checked: the lumped "
                                  "parameters are adapted per stiffness, so neighbouring "
                                  "points are gaits of other parameters"}


def test_an_unknown_adaptation_is_rejected() -> None:
    with pytest.raises(InputError) as exc:
        validate_request([1.0], "si_step_length", "left", adaptation="maximal")
    assert exc.value.problems[0].field == "adaptation"
    assert "unknown adaptation 'maximal'" in str(exc.value)


def test_the_cli_adapts_minimally_when_asked(tmp_path, capsys) -> None:
    import json

    from app.cli import main

    params = tmp_path / "fitted.json"
    params.write_text(json.dumps(FITTED.to_dict()))
    code = main(["whatif", "--stature", "1.78", "--mass", "68.4", "--sex", "male",
                 "--params", str(params), "--afo-side", "left", "--k-afo-values", "3.4",
                 "--adaptation", "minimal", "--no-trajectory", "--no-progress", "--json"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    (point,) = doc["results"]
    assert point["periodic"] and point["adaptation"]["mode"] == "minimal"
    assert 0 < point["adaptation"]["max_abs_change_pct"] < 30


def test_a_periodic_seed_is_kept_as_that_gait(pilot) -> None:
    """The calibrated patient's gait at their own stiffness is that gait, not another
    periodic state of lower E."""
    found = fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, afo_side="none")
    # periodic still (E 1.4; +0.05 deg and +0.5 deg/s, periodic under the previous defaults,
    # are not under these: E is that sensitive near the defaults' no-AFO gait)
    seed = found.reduced + np.array([0.01, 0.0, 0.0, 0.0, 0.1, 0.0])
    kept = adapted_search(pilot, DEFAULT_LUMPED_PARAMETERS, afo_side="none", seed_state=seed)
    assert kept.search.method == "seed" and kept.search.periodic
    np.testing.assert_array_equal(kept.search.reduced, seed)


def test_targets_calibrate_the_periodic_gait_to_what_the_imu_measured(male) -> None:
    """Targets taken from one periodic gait (the defaults' at 3.4 N m/deg) are reached from
    the fitted parameters: the calibrated gait shows them within about a tolerance each."""
    from app.model.search import TARGET_SCALES, afo_features, batch_errors

    truth = fast_search(male, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=3.4, afo_side="left")
    assert truth.periodic
    P = parameter_vector(male, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=3.4,
                         afo_side="left", options=ModelOptions())
    _, RES, _, _ = batch_errors(P, male, truth.reduced[None, :], "right")
    targets = dict(zip(TARGET_SCALES, (float(v) for v in afo_features(RES, "left", "right")[0]),
                       strict=True))
    # the fitted set alone, made periodic, does not show them
    plain = adapted_search(male, FITTED, k_afo_nm_per_deg=3.4, afo_side="left")
    _, RES0, _, _ = batch_errors(parameter_vector(
        male, plain.params, k_afo_nm_per_deg=3.4, afo_side="left", options=ModelOptions()),
        male, plain.search.reduced[None, :], "right")
    miss0 = {n: abs(v - targets[n]) / TARGET_SCALES[n] for n, v in zip(
        TARGET_SCALES, afo_features(RES0, "left", "right")[0], strict=True)}
    assert max(miss0.values()) > 3.0

    calibrated = adapted_search(male, FITTED, k_afo_nm_per_deg=3.4, afo_side="left",
                                targets=targets)
    assert calibrated.search.periodic
    assert set(calibrated.target_residuals) == set(TARGET_SCALES)
    miss = {n: abs(r) / TARGET_SCALES[n] for n, r in calibrated.target_residuals.items()}
    assert max(miss.values()) < 2.0, miss
    doc = calibrated.to_dict()
    assert doc["targets"] == targets and set(doc["reduced_state"]) == {
        "front_hip_deg", "back_hip_deg", "back_knee_deg", "front_hip_rate_deg_s",
        "back_hip_rate_deg_s", "back_knee_rate_deg_s"}
    with pytest.raises(ValueError, match="unknown target"):
        adapted_search(male, FITTED, k_afo_nm_per_deg=3.4, afo_side="left",
                       targets={"speed": 1.0})


def test_session_targets_are_the_medians_of_the_feasible_cycles_measurements() -> None:
    from app.analysis.whatif import session_targets

    def cycle(feasible: bool, swing: float, pitch0: float, pitch2: float) -> dict:
        return {"feasible": feasible, "measured": {
            "swing_time_s": swing, "stance_time_s": 1.0, "double_stance_2_s": 0.3,
            "shank_pitch_deg": [pitch0, -25.0, pitch2],
            "shank_pitch_rate_deg_s": [200.0, 60.0, 220.0],
            "shank_pitch_contralateral_hs_deg": 27.0}}

    cycles = [cycle(True, 0.50, 50.0, 52.0), cycle(True, 0.52, 48.0, 46.0),
              cycle(False, 9.0, 0.0, 0.0), cycle(True, 0.54, 51.0, 47.0)]
    t = session_targets(cycles)
    assert t["swing_time_s"] == 0.52  # the infeasible cycle does not count
    assert t["shank_pitch_toe_off_deg"] == 49.0  # both toe-offs pooled: 46 47 48 50 51 52
    assert t["shank_pitch_rate_toe_off_deg_s"] == 210.0
    assert t["shank_pitch_heel_strike_deg"] == -25.0
    assert t["shank_pitch_contralateral_hs_deg"] == 27.0
    assert session_targets([cycle(False, 0.5, 50, 50)]) is None


def test_the_cli_calibrates_to_an_analysed_session(tmp_path, capsys) -> None:
    """--from-analysis with --current-k-afo: the what-if starts from the session's calibrated
    gait, which is its point at the session's own stiffness."""
    import json

    from app.cli import main

    measured = {"swing_time_s": 0.553, "stance_time_s": 1.354, "double_stance_2_s": 0.34,
                "shank_pitch_deg": [46.1, -25.3, 47.0],
                "shank_pitch_rate_deg_s": [233.8, 45.8, 231.3],
                "shank_pitch_contralateral_hs_deg": 26.9}
    cycles = [{"index": i, "feasible": True, "measured": measured,
               "model_lumped_parameters": FITTED.to_dict()} for i in range(2)]
    analysis = tmp_path / "analysis.json"
    analysis.write_text(json.dumps({"cycles": cycles, "summary": {}}))
    code = main(["whatif", "--stature", "1.78", "--mass", "68.4", "--sex", "male",
                 "--afo-side", "left", "--from-analysis", str(analysis), "--current-k-afo",
                 "3.4", "--k-afo-values", "3.4", "--no-trajectory", "--no-progress", "--json"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    cal = doc["calibration"]
    assert cal["k_afo"] == 3.4 and cal["periodic"]
    assert cal["reference_lumped_parameters"] == FITTED.to_dict()
    assert abs(cal["target_residuals"]["swing_time_s"]) < 0.01
    (point,) = doc["results"]
    assert point["lumped_parameters"] == cal["lumped_parameters"]
    assert point["search"]["method"] == "seed"  # the calibrated gait itself
    assert point["adaptation"]["max_abs_change_pct"] == 0  # from the calibrated parameters
    reason = doc["recommendation"]["reason"]
    assert doc["recommendation"]["k_afo"] is None  # a single stiffness: nothing to compare
    assert "first calibrated to the session at 3.4 Nm/deg" in reason
