"""What-if over AFO stiffness: validation, recommendation rule, determinism."""

import pytest

from app.analysis.whatif import recommend, validate_request, whatif_point
from app.cli import main
from app.errors import InputError
from app.model.parameters import DEFAULT_LUMPED_PARAMETERS


@pytest.mark.parametrize(
    ("values", "objective", "side", "field", "text"),
    [([-1.0], "si_step_length", "left", "k_afo_values", "negative stiffness"),
     ([], "si_step_length", "left", "k_afo_values", "at least one"),
     ([0.1 * i for i in range(101)], "si_step_length", "left", "k_afo_values", "at most 100"),
     ([1.0], "beauty", "left", "objective", "unknown objective"),
     ([1.0], "si_step_length", "none", "afo_side", "AFO side"),
     ([50.0], "si_step_length", "left", "k_afo_values", "above 20")],
)
def test_invalid_requests_are_rejected_with_clear_messages(values, objective, side, field,
                                                           text) -> None:
    with pytest.raises(InputError) as exc:
        validate_request(values, objective, side)
    assert exc.value.problems[0].field == field
    assert text in str(exc.value)


def test_values_are_sorted_and_deduplicated() -> None:
    values, _ = validate_request([3.4, 0, 3.4, 6.9], "walking_speed", "left")
    assert values == [0.0, 3.4, 6.9]


def _doc(k, si, speed, periodic=True, e=1.0):
    return {"k_afo": k, "status": "complete", "periodic": periodic, "global_error": e,
            "search": {"global_error": e - 0.5},
            "gait": {"si_step_length_pct": si, "si_swing_time_pct": si / 2,
                     "walking_speed_m_s": speed}}


def test_recommendation_follows_the_objective_among_periodic_gaits() -> None:
    results = [_doc(0, 8.0, 1.0), _doc(3.4, 2.0, 0.9), _doc(6.9, 1.0, 1.2, periodic=False)]
    assert recommend(results, "si_step_length")["k_afo"] == 3.4
    assert recommend(results, "walking_speed")["k_afo"] == 0
    rec = recommend(results, "blend")
    assert rec["k_afo"] in (0, 3.4) and "blend" in rec["reason"]


def test_a_single_periodic_gait_is_not_a_recommendation() -> None:
    results = [_doc(0, 8.0, 1.0, periodic=False, e=7.5), _doc(3.4, 2.0, 0.9),
               _doc(6.9, 1.0, 1.2, periodic=False, e=4.0)]
    rec = recommend(results, "si_step_length")
    assert rec["k_afo"] is None
    assert "only 1 of 3 stiffnesses gave a periodic gait" in rec["reason"]
    assert "3.4 Nm/deg" in rec["reason"]


def test_no_periodic_gait_means_no_recommendation_with_the_smallest_error() -> None:
    results = [_doc(0, 8.0, 1.0, periodic=False, e=12.5), _doc(3.4, 2.0, 0.9, periodic=False,
                                                               e=7.25)]
    rec = recommend(results, "si_step_length")
    assert rec["k_afo"] is None and "7.25" in rec["reason"]


def test_whatif_point_is_deterministic(pilot) -> None:
    seed = [20.45, -24.32, 22.93, -122.3, 171.9, 158.6]
    a = whatif_point(pilot, DEFAULT_LUMPED_PARAMETERS, 3.4, afo_side="left", seed_state=seed,
                     search_evaluations=60)
    b = whatif_point(pilot, DEFAULT_LUMPED_PARAMETERS, 3.4, afo_side="left", seed_state=seed,
                     search_evaluations=60)
    assert a["k_afo"] == 3.4
    assert a["search"] == b["search"]
    assert a["gait"] == b["gait"]


def test_cli_rejects_a_negative_stiffness(capsys) -> None:
    code = main(["whatif", "--stature", "1.78", "--mass", "68.4", "--sex", "male",
                 "--afo-side", "left", "--k-afo-values", "0,-2", "--json"])
    assert code == 2
    assert "negative stiffness" in capsys.readouterr().err
