"""What-if over AFO stiffness: validation, recommendation rule, determinism."""

import re

import pytest

from app.analysis.whatif import by_objective, recommend, validate_request, whatif_point
from app.cli import main
from app.errors import InputError
from app.model.parameters import DEFAULT_LUMPED_PARAMETERS
from app.model.search import FAST_COARSE_STATES, REDUCED_NAMES


@pytest.mark.parametrize(
    ("values", "objective", "side", "field", "message"),
    [([-1.0], "si_step_length", "left", "k_afo_values",
      "negative stiffness -1 Nm/deg; allowed [0, 20]"),
     ([], "si_step_length", "left", "k_afo_values", "needs at least one stiffness value"),
     ([0.1 * i for i in range(101)], "si_step_length", "left", "k_afo_values",
      "101 values; at most 100 allowed"),
     ([1.0], "beauty", "left", "objective",
      "unknown objective 'beauty'; allowed: si_step_length, si_swing_time, walking_speed, "
      "blend"),
     ([1.0], "si_step_length", "none", "afo_side",
      "'none' is not one of 'left', 'right' (the what-if needs an AFO side)"),
     ([50.0], "si_step_length", "left", "k_afo_values",
      "stiffness 50 Nm/deg is above 20; allowed [0, 20]"),
     ([1.0, "soft"], "si_step_length", "left", "k_afo_values", "'soft' is not a number"),
     ([1.0, None], "si_step_length", "left", "k_afo_values", "None is not a number"),
     ([1.0, float("nan")], "si_step_length", "left", "k_afo_values",
      "nan is not a finite number"),
     ([float("inf")], "si_step_length", "left", "k_afo_values", "inf is not a finite number")],
)
def test_invalid_requests_are_rejected_with_clear_messages(values, objective, side, field,
                                                           message) -> None:
    with pytest.raises(InputError) as exc:
        validate_request(values, objective, side)
    assert exc.value.problems[0].field == field
    assert exc.value.problems[0].message == message


@pytest.mark.parametrize(
    ("weights", "message"),
    [({"beauty": 1.0, "elegance": 2.0}, "unknown weight(s) beauty, elegance; allowed: "
      "si_step_length, si_swing_time, walking_speed"),
     ({"walking_speed": -0.5}, "weight walking_speed must be a number in [0, 1000]"),
     ({"si_swing_time": "high"}, "weight si_swing_time must be a number in [0, 1000]"),
     ({"si_step_length": True}, "weight si_step_length must be a number in [0, 1000]"),
     ({"si_step_length": float("nan")}, "weight si_step_length must be a number in [0, 1000]"),
     ({"si_step_length": 1e308, "walking_speed": 1e308},  # the blend overflowed to inf
      "weight si_step_length must be a number in [0, 1000]"),
     ({"si_step_length": 0, "si_swing_time": 0, "walking_speed": 0.0},
      "at least one weight must be > 0")],
)
def test_invalid_blend_weights_are_rejected_with_clear_messages(weights, message) -> None:
    with pytest.raises(InputError) as exc:
        validate_request([0.0, 3.4], "blend", "left", weights)
    assert exc.value.problems[0].field == "weights"
    assert exc.value.problems[0].message == message


def test_given_weights_replace_the_defaults_key_by_key() -> None:
    _, w = validate_request([0.0], "blend", "left", {"walking_speed": 0, "si_swing_time": 2})
    assert w == {"si_step_length": 1.0, "si_swing_time": 2.0, "walking_speed": 0.0}


def test_an_infinite_blend_weight_is_rejected() -> None:
    with pytest.raises(InputError) as exc:
        validate_request([0.0, 3.4], "blend", "left", {"walking_speed": float("inf")})
    assert exc.value.problems[0].field == "weights"
    assert "weight walking_speed must be a number in [0, 1000]" in str(exc.value)


def test_values_are_sorted_and_deduplicated() -> None:
    values, _ = validate_request([3.4, 0, 3.4, 6.9], "walking_speed", "left")
    assert values == [0.0, 3.4, 6.9]


def _doc(k, si, speed, periodic=True, e=1.0, swing=None, status="complete"):
    return {"k_afo": k, "status": status, "periodic": periodic, "global_error": e,
            "search": {"global_error": None if e is None else e - 0.5},
            "gait": {"si_step_length_pct": si,
                     "si_swing_time_pct": si / 2 if swing is None else swing,
                     "walking_speed_m_s": speed}}


def _blend(g, w_step=1.0, w_swing=1.0, w_speed=1.0) -> float:
    """The documented blend (lower is better): each SI over the seed's normal limit (10 % step,
    9 % swing) and the speed over a typical 1.3 m/s, weighted; speed counts against."""
    return (w_step * g["si_step_length_pct"] / 10.0 + w_swing * g["si_swing_time_pct"] / 9.0
            - w_speed * g["walking_speed_m_s"] / 1.3)


def test_recommendation_follows_the_objective_among_periodic_gaits() -> None:
    soft, stiff = _doc(0, 8.0, 1.0), _doc(3.4, 2.0, 0.9)
    # better in every metric than both, but not periodic (E > 3) or not complete: never chosen
    results = [soft, stiff, _doc(6.9, 1.0, 1.2, periodic=False, e=4.0),
               _doc(8.2, 0.5, 1.5, periodic=True, e=None, status="incomplete")]
    gs, gt = soft["gait"], stiff["gait"]
    expected = {
        "si_step_length": 0 if gs["si_step_length_pct"] < gt["si_step_length_pct"] else 3.4,
        "si_swing_time": 0 if gs["si_swing_time_pct"] < gt["si_swing_time_pct"] else 3.4,
        "walking_speed": 0 if gs["walking_speed_m_s"] > gt["walking_speed_m_s"] else 3.4,
        "blend": 0 if _blend(gs) < _blend(gt) else 3.4,
    }
    assert expected == {"si_step_length": 3.4, "si_swing_time": 3.4, "walking_speed": 0,
                        "blend": 3.4}  # the hand-built numbers do discriminate
    for objective, k in expected.items():
        rec = recommend(results, objective)
        assert rec["k_afo"] == k, objective
        assert rec["objective"] == objective
        assert rec["reason"].startswith(f"{k:g} Nm/deg gives the ")
        assert "among 2 periodic gaits of 4 stiffnesses" in rec["reason"]
        assert rec["reason"].endswith("; no periodic gait of its own, so not chosen from: 6.9 "
                                      "Nm/deg (smallest E found 4.00), 8.2 Nm/deg (no complete "
                                      "cycle)")
    assert "blend" in recommend(results, "blend")["reason"]


def test_the_swing_symmetry_and_the_blend_weights_can_disagree_with_the_step_symmetry() -> None:
    """Hand-built candidates whose swing SI and step SI rank them oppositely: si_swing_time
    follows the swing SI; a blend weighted on speed alone picks the fastest, one on the step SI
    alone the most step-symmetric."""
    a = _doc(0, 2.0, 1.0, swing=6.0)
    b = _doc(3.4, 4.0, 1.3, swing=1.0)
    c = _doc(6.9, 3.0, 0.8, swing=3.0)
    results = [a, b, c]
    ga, gb, gc = a["gait"], b["gait"], c["gait"]
    swing = {0: ga["si_swing_time_pct"], 3.4: gb["si_swing_time_pct"],
             6.9: gc["si_swing_time_pct"]}
    step = {0: ga["si_step_length_pct"], 3.4: gb["si_step_length_pct"],
            6.9: gc["si_step_length_pct"]}
    assert min(swing, key=swing.get) == 3.4 and min(step, key=step.get) == 0
    assert recommend(results, "si_swing_time")["k_afo"] == min(swing, key=swing.get)
    assert "swing-time symmetry index (1.0 %)" in recommend(results, "si_swing_time")["reason"]
    assert recommend(results, "si_step_length")["k_afo"] == min(step, key=step.get)
    speed_only = {"si_step_length": 0.0, "si_swing_time": 0.0, "walking_speed": 1.0}
    step_only = {"si_step_length": 1.0, "si_swing_time": 0.0, "walking_speed": 0.0}
    blend_speed = {r["k_afo"]: _blend(r["gait"], 0.0, 0.0, 1.0) for r in results}
    blend_step = {r["k_afo"]: _blend(r["gait"], 1.0, 0.0, 0.0) for r in results}
    assert recommend(results, "blend", speed_only)["k_afo"] == min(blend_speed,
                                                                   key=blend_speed.get) == 3.4
    assert recommend(results, "blend", step_only)["k_afo"] == min(blend_step,
                                                                  key=blend_step.get) == 0


@pytest.mark.parametrize("objective", ["si_step_length", "si_swing_time", "walking_speed",
                                       "blend"])
def test_a_tie_goes_to_the_softer_afo(objective) -> None:
    """Equal gait numbers at 6.9 and 3.4 N m/deg (listed stiffer first), a worse one at 1.7:
    the softer of the tied two is recommended."""
    results = [_doc(6.9, 3.0, 1.1, swing=2.0), _doc(3.4, 3.0, 1.1, swing=2.0),
               _doc(1.7, 9.0, 0.7, swing=8.0)]
    assert recommend(results, objective)["k_afo"] == 3.4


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


def test_a_whatif_sweep_is_deterministic(pilot, monkeypatch) -> None:
    """``run_whatif`` (what ``afogait whatif`` runs) over [0, 3.4] N m/deg with a reduced
    budget: two runs give the same documents (results with trajectories, trade-off,
    recommendation), the per-point provenance aside."""
    import app.model.search as search
    from app.analysis import whatif

    monkeypatch.setattr(search, "FAST_EVALUATIONS", 800)  # the what-if's cold budget

    def run() -> dict:
        doc = whatif.run_whatif(pilot, DEFAULT_LUMPED_PARAMETERS, afo_side="left",
                                k_afo_values=[3.4, 0.0], objective="blend")
        for r in doc["results"]:
            r.pop("provenance")
        return doc

    a, b = run(), run()
    assert [r["k_afo"] for r in a["results"]] == [0.0, 3.4]
    assert all(r["status"] == "complete" for r in a["results"])
    # the reduced budget is what ran (coarse batch + at most 800 refinement evaluations + the
    # re-ranking at the model's step of the coarse best and the start's best)
    assert len(FAST_COARSE_STATES) < a["results"][0]["search"]["evaluations"] <= (
        800 + len(FAST_COARSE_STATES) + 2)
    assert a["results"] == b["results"]
    assert a["trade_off"] == b["trade_off"]
    assert a["recommendation"] == b["recommendation"]
    assert a == b


def test_cli_rejects_a_negative_stiffness(capsys) -> None:
    code = main(["whatif", "--stature", "1.78", "--mass", "68.4", "--sex", "male",
                 "--afo-side", "left", "--k-afo-values", "0,-2", "--json"])
    assert code == 2
    assert "negative stiffness" in capsys.readouterr().err


def test_a_point_does_not_depend_on_the_other_stiffnesses_asked_for_nor_on_the_workers(
    pilot, monkeypatch
) -> None:
    """Each stiffness is searched on its own, as the worker's points are: 3.4 N m/deg alone,
    after 0, in one process or in two, and through the worker's ``whatif_point`` give the
    same gait (before, the CLI continued from the previous stiffness and could report
    another periodic gait, and recommend another stiffness, than the service)."""
    import app.model.search as search
    from app.analysis import whatif

    monkeypatch.setattr(search, "FAST_EVALUATIONS", 800)  # the what-if's cold budget

    def point(values: list[float], workers: int) -> dict:
        doc = whatif.run_whatif(pilot, DEFAULT_LUMPED_PARAMETERS, afo_side="left",
                                k_afo_values=values, include_trajectory=False,
                                workers=workers)
        (r,) = [r for r in doc["results"] if r["k_afo"] == 3.4]
        r.pop("provenance")
        return r

    alone = point([3.4], 1)
    assert point([0.0, 3.4], 1) == alone
    assert point([0.0, 3.4], 2) == alone
    worker = whatif.whatif_point(pilot, DEFAULT_LUMPED_PARAMETERS, 3.4, afo_side="left")
    worker.pop("provenance")
    worker.pop("trajectory")
    assert worker == alone


@pytest.mark.parametrize("k", [-1.0, float("nan"), 1e9, "soft"])
def test_a_calibration_at_an_invalid_current_stiffness_is_refused(pilot, k) -> None:
    """``afogait whatif --current-k-afo``: -1 ran the model with a negative stiffness, nan was
    a traceback, 1e9 an unconverged calibration the sweep then started from."""
    from app.analysis.whatif import calibrate_to_session

    with pytest.raises(InputError) as exc:
        calibrate_to_session(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=k,
                             afo_side="left", targets={})
    (problem,) = exc.value.problems
    assert problem.field == "current_k_afo" and "[0, 20] Nm/deg" in problem.message


def _failed_calibration(error):
    """A calibration that found no periodic gait walking like the session (E over 3, or no
    cycle at all), with the parameters and state its search ended at."""
    return {"k_afo": 3.4, "periodic": False, "global_error": error, "max_abs_change_pct": 0.0,
            "lumped_parameters": {**DEFAULT_LUMPED_PARAMETERS.to_dict(), "k_112": 10.0},
            "reduced_state": dict(zip(REDUCED_NAMES, [9.0, -15.0, 30.0, -120.0, 120.0, 150.0],
                                      strict=True))}


@pytest.mark.parametrize("error", [180.63, None])
def test_a_failed_calibration_is_said_and_not_started_from(pilot, monkeypatch, error) -> None:
    """A session whose gait no periodic gait walks like (docs/model.md 5.7): the what-if's
    points start from the session's fitted parameters, adapted minimally, not from the failed
    calibration's parameters and state, and the reason says the calibration failed instead of
    "was first calibrated" (a review found the reason claiming a calibration of E 180)."""
    from app.analysis import whatif

    seen = []

    def fake_point(anthropometry, params, k, *, seed_state, adaptation, **kw):
        seen.append((params, seed_state, adaptation))
        return _spread_doc(k, 2.0 + k, 0.8, (1.0 + k, 3.0 + k), (0.79, 0.81))

    monkeypatch.setattr(whatif, "whatif_point", fake_point)
    cal = _failed_calibration(error)
    doc = whatif.run_whatif(pilot, DEFAULT_LUMPED_PARAMETERS, afo_side="left",
                            k_afo_values=[0.0, 3.4], calibration=cal, workers=1)
    assert [s for s in seen] == [(DEFAULT_LUMPED_PARAMETERS, None, "minimal")] * 2
    reason = doc["recommendation"]["reason"]
    assert "was first calibrated" not in reason
    found = ("the smallest global error found was 180.63" if error is not None
             else "no cycle completed")
    assert reason.endswith(f"; the calibration to the session at 3.4 Nm/deg found no periodic "
                           f"gait ({found}), so it was not used: the points start from the "
                           "session's fitted parameters")
    assert doc["calibration"] == cal  # disclosed all the same
    # a periodic calibration is started from, and said
    seen.clear()
    used = {**cal, "periodic": True, "global_error": 1.2, "max_abs_change_pct": 12.0}
    doc = whatif.run_whatif(pilot, DEFAULT_LUMPED_PARAMETERS, afo_side="left",
                            k_afo_values=[0.0, 3.4], calibration=used, workers=1)
    assert seen[0][0].k_112 == 10.0 and seen[0][1] == list(cal["reduced_state"].values())
    assert ("the patient's gait was first calibrated to the session at 3.4 Nm/deg (lumped "
            "parameters changed by up to 12 %") in doc["recommendation"]["reason"]


def test_the_trade_off_curves_say_which_points_are_periodic() -> None:
    from app.analysis.whatif import trade_off

    results = [_doc(0, 8.0, 1.0), _doc(6.9, 1.0, 1.2, periodic=False, e=4.0),
               _doc(8.2, 0.5, 1.5, periodic=True, e=None, status="incomplete")]
    curves = trade_off(results)
    assert curves["k_afo"] == [0, 6.9, 8.2]
    assert curves["periodic"] == [True, False, False]


def _periodic_point(k: float, si: float, state: list[float], mode: str = "none") -> dict:
    doc = _doc(k, si, 1.0)
    doc["search"]["reduced_state"] = dict(zip(REDUCED_NAMES, state, strict=True))
    doc["adaptation"] = {"mode": mode}
    return doc


def test_two_gaits_are_distinct_beyond_half_the_normal_symmetry_limits() -> None:
    from app.analysis.whatif import distinct_gaits

    g = {"si_step_length_pct": 10.0, "si_swing_time_pct": 10.0, "walking_speed_m_s": 1.0,
         "swing_time_left_s": 0.4, "swing_time_right_s": 0.4}
    assert not distinct_gaits(g, dict(g, si_step_length_pct=14.9, walking_speed_m_s=1.04))
    assert distinct_gaits(g, dict(g, si_step_length_pct=15.1))
    assert distinct_gaits(g, dict(g, si_swing_time_pct=4.9))
    assert distinct_gaits(g, dict(g, walking_speed_m_s=1.06))
    assert distinct_gaits(g, dict(g, swing_time_right_s=0.44))
    assert not distinct_gaits(g, dict(g, si_step_length_pct=None))  # unknown: not evidence


def test_which_points_are_cross_checked_from_which_neighbours(pilot, monkeypatch) -> None:
    """A periodic point is searched from an adjacent periodic point only where their states lie
    more than CROSS_CHECK_STEPS search steps apart (1 deg, 10 deg/s), both ways; a point
    without a periodic gait from the nearest periodic point on each side, whatever the
    distance; adapted points are neither searched nor seeds, however far their states; the
    same other gait found from both sides is reported once."""
    from app.analysis import whatif

    # the search's coordinates amplify the back knee's rate into the foot pitch's (~14x)
    def state(knee_rate: float) -> list[float]:
        return [6.9, -11.6, 32.0, -41.6, 358.9, knee_rate]

    results = [
        _periodic_point(0.0, 1.0, state(497.8)),
        _periodic_point(1.0, 1.0, state(498.8)),  # 1.4 steps from 0.0: not checked
        _periodic_point(2.0, 1.0, state(502.8)),  # far from 1.0 and from 3.0
        _periodic_point(3.0, 1.0, state(497.8)),
        _periodic_point(4.0, 1.0, state(510.0), mode="minimal"),  # far, but adapted
        _doc(5.0, 1.0, 1.0, periodic=False, e=5.0),  # no periodic gait: from 3.0 and 7.0
        _doc(6.0, 1.0, 1.0, periodic=False, e=None, status="incomplete"),  # from 3.0 and 7.0
        _periodic_point(7.0, 1.0, state(515.0)),  # its neighbours: adapted / not periodic
    ]
    results[6]["gait"] = {}
    asked: list[tuple[float, float]] = []
    by_state = {tuple(r["search"]["reduced_state"].values()): r["k_afo"]
                for r in results if "reduced_state" in r["search"]}
    other_gait = {"si_step_length_pct": 30.0, "si_swing_time_pct": 1.0,
                  "walking_speed_m_s": 1.0}

    def fake_search(anthropometry, params, check, **kw):
        asked.append((check[0], by_state[tuple(check[1])]))
        return {"global_error": 0.5, "gait": other_gait, "initial_state": {},
                "search": {"reduced_state": dict(zip(REDUCED_NAMES, check[1], strict=True))}}

    probed: list[tuple[float, float]] = []

    def fake_probe(anthropometry, params, reduced, *, k_afo_nm_per_deg, **kw):
        probed.append((k_afo_nm_per_deg, by_state[tuple(reduced)]))
        return {"n_states": 12, "si_step_length_pct": [29.0, 31.0]}

    monkeypatch.setattr(whatif, "_search_from_neighbour", fake_search)
    monkeypatch.setattr(whatif, "spread_probe", fake_probe)
    found = whatif.alternative_gaits(pilot, DEFAULT_LUMPED_PARAMETERS, results,
                                     afo_side="left")
    assert asked == [(1.0, 2.0), (2.0, 1.0), (2.0, 3.0), (3.0, 2.0),
                     (5.0, 3.0), (5.0, 7.0), (6.0, 3.0), (6.0, 7.0)]
    assert [(o["k_afo"], o["seeded_from_k_afo"], o["point_periodic"]) for o in found] == [
        (1.0, 2.0, True), (2.0, 1.0, True), (3.0, 2.0, True), (5.0, 3.0, False),
        (6.0, 3.0, False)]  # 2.0 and 5.0, 6.0 found it from both sides: once
    # each gait kept gets its spread, probed around its own state at its stiffness, once
    assert probed == [(o["k_afo"], o["seeded_from_k_afo"]) for o in found]
    assert all(o["search"]["periodic_spread"]["n_states"] == 12 for o in found)
    assert whatif.trade_off(results, found)["alternative_gaits"] == [0, 1, 1, 1, 0, 1, 1, 0]
    asked.clear()
    same = {**results[2]["gait"]}  # the neighbours' searches land on the point's own gait
    monkeypatch.setattr(whatif, "_search_from_neighbour", lambda a, p, check, **k: {
        "global_error": 0.5, "gait": same, "initial_state": {},
        "search": {"reduced_state": dict(zip(REDUCED_NAMES, check[1], strict=True))}})
    found = whatif.alternative_gaits(pilot, DEFAULT_LUMPED_PARAMETERS, results,
                                     afo_side="left")
    assert [o["k_afo"] for o in found] == [5.0, 6.0]  # not distinct: only where none was


def test_another_periodic_gait_is_named_in_the_recommendation() -> None:
    results = [_doc(0.0, 8.0, 1.0), _doc(3.4, 2.0, 1.0), _doc(6.9, 5.0, 1.0)]
    other = {"k_afo": 3.4, "seeded_from_k_afo": 6.9, "global_error": 0.4,
             "gait": {"si_step_length_pct": 19.6, "si_swing_time_pct": 47.5,
                      "walking_speed_m_s": 0.72}}
    rec = recommend(results, "si_step_length", alternatives=[other])
    assert rec["k_afo"] == 3.4
    assert ("the model also has another periodic gait at the recommended stiffness: 3.4 Nm/deg "
            "(global error 0.40, SI step 19.6 %, SI swing 47.5 %, 0.72 m/s)") in rec["reason"]
    rec = recommend(results, "walking_speed", alternatives=[other])
    assert "other periodic gaits than those shown exist at 3.4 Nm/deg" in rec["reason"]
    rec = recommend(results, "si_step_length",
                    alternatives=[{**other, "k_afo": 6.9, "point_periodic": False}])
    assert ("a periodic gait was found where the point's own search found none, at 6.9 "
            "Nm/deg") in rec["reason"]
    assert "alternative_gaits" not in recommend(results, "si_step_length")["reason"]


def test_the_pilot_walks_two_periodic_gaits_at_2_05_nm_per_deg_and_the_sweep_says_so(
    pilot
) -> None:
    """The pilot, AFO left, at 2.05 and 3.075 Nm/deg (docs/model.md 5.9): each point's own
    search finds one periodic gait; searched from the other point's gait, each stiffness has a
    second, distinct one. Both are periodic forward passes; the cross-check is
    deterministic."""
    from app.analysis import whatif
    from app.model.cycle import run_forward
    from app.model.parameters import ModelOptions
    from app.model.state import InitialState

    doc = whatif.run_whatif(pilot, DEFAULT_LUMPED_PARAMETERS, afo_side="left",
                            k_afo_values=[2.05, 3.075], include_trajectory=False)
    own = {r["k_afo"]: r for r in doc["results"]}
    assert all(r["periodic"] for r in own.values())
    found = doc["alternative_gaits"]
    assert [(o["k_afo"], o["seeded_from_k_afo"]) for o in found] == [(2.05, 3.075),
                                                                     (3.075, 2.05)]
    for o in found:
        assert o["global_error"] <= 3.0
        assert whatif.distinct_gaits(o["gait"], own[o["k_afo"]]["gait"])
        again = run_forward(pilot, DEFAULT_LUMPED_PARAMETERS,
                            InitialState(tuple(o["initial_state"]["theta_deg"]),
                                         tuple(o["initial_state"]["thetadot_deg_s"]), "right"),
                            k_afo_nm_per_deg=o["k_afo"], afo_side="left",
                            options=ModelOptions())
        assert again.closes_periodically and again.to_dict()["gait"] == o["gait"]
    assert doc["trade_off"]["alternative_gaits"] == [1, 1]
    assert doc["cross_check"]["checked"] is True
    reason = doc["recommendation"]["reason"]
    assert doc["recommendation"]["k_afo"] == 2.05  # the lower step-length SI (4.8 %)
    # ... but the other gait there walks 18-26 %: the choice is not set apart from 3.075
    assert doc["recommendation"]["decisive"] is False
    assert doc["recommendation"]["comparable_k_afo"] == [3.075]
    assert re.search(r"2\.05 Nm/deg \d+\.\d-\d+\.\d % and \d+\.\d-\d+\.\d % \(2 gaits\)",
                     reason), reason
    assert "another periodic gait at the recommended stiffness: 2.05 Nm/deg" in reason
    assert "other periodic gaits than those shown exist at 3.075 Nm/deg" in reason
    assert whatif.alternative_gaits(pilot, DEFAULT_LUMPED_PARAMETERS, doc["results"],
                                    afo_side="left") == found


def test_the_cli_text_output_lists_the_other_periodic_gaits(capsys) -> None:
    """``afogait whatif`` without --json: one line per stiffness, one per other periodic gait,
    then the recommendation (numbers rounded as read, not as floats print)."""
    from pathlib import Path

    pilot_file = Path(__file__).resolve().parents[2] / "data/pilot_anthropometry.json"
    code = main(["whatif", "--stature", "1.78", "--mass", "68.4", "--sex", "male",
                 "--anthropometry", str(pilot_file), "--afo-side", "left",
                 "--k-afo-values", "2.05,3.075", "--no-trajectory"])
    assert code == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("k_afo 2.05 Nm/deg: periodic, E=1.74 SI step=4.8 % ")
    # in brackets the spread over the periodic states around the gait (middle 90 %), the
    # cross-check's other gaits' too
    assert re.fullmatch(r".* SI swing=13\.1 % \(\d+\.\d-\d+\.\d\) speed=0\.73 m/s "
                        r"\(0\.7\d-0\.7\d\)", lines[0]), lines[0]
    assert re.fullmatch(re.escape("another periodic gait at 2.05 Nm/deg (searched from 3.075 "
                                  "Nm/deg's gait): E=0.37 SI step=19.6 % (")
                        + r"\d+\.\d-\d+\.\d\) SI swing=47\.5 % \(\d+\.\d-\d+\.\d\) "
                        r"speed=0\.72 m/s \(0\.7\d-0\.7\d\)", lines[2]), lines[2]
    assert lines[3].startswith("another periodic gait at 3.075 Nm/deg")
    assert lines[4].startswith("recommendation: 2.05 (si_step_length): ")
    assert lines[5].startswith("by objective: si_step_length 2.05 (")


def _spread_doc(k, si, speed, si_range, speed_range, n=50):
    """A periodic point whose search visited ``n`` periodic states, SI step and speed within
    the given ranges (SI swing: half the SI step's)."""
    doc = _doc(k, si, speed)
    doc["search"]["periodic_spread"] = {
        "n_states": n, "quantiles": [0.05, 0.95], "si_step_length_pct": list(si_range),
        "si_swing_time_pct": [si_range[0] / 2, si_range[1] / 2],
        "walking_speed_m_s": list(speed_range)}
    return doc


def test_a_recommendation_whose_gaits_overlap_within_the_tolerance_is_not_decisive() -> None:
    """0 Nm/deg has the lower SI step (2 % against 5 %), but periodic states of both
    stiffnesses reach 3-9 %: the model cannot tell them apart on that objective. 6.9 Nm/deg
    (12-14 %) is set apart."""
    results = [_spread_doc(0.0, 2.0, 0.70, (1.0, 9.0), (0.69, 0.71)),
               _spread_doc(3.4, 5.0, 0.80, (3.0, 6.0), (0.79, 0.81)),
               _spread_doc(6.9, 13.0, 0.90, (12.0, 14.0), (0.89, 0.91))]
    rec = recommend(results, "si_step_length")
    assert rec["k_afo"] == 0.0
    assert rec["decisive"] is False and rec["comparable_k_afo"] == [3.4]
    assert ("not decisive: within the periodicity tolerance (E <= 3) the model's gaits at these "
            "stiffnesses overlap on this objective (the middle 90 % of the periodic states "
            "around each gait: 0 Nm/deg 1.0-9.0 %, 3.4 Nm/deg 3.0-6.0 %)") in rec["reason"]
    # by speed the three are apart: higher is better, the fastest decisive
    rec = recommend(results, "walking_speed")
    assert rec["k_afo"] == 6.9 and rec["decisive"] is True and rec["comparable_k_afo"] == []
    assert "decisive: on this objective the periodic states around its gait" in rec["reason"]


def test_a_speed_recommendation_is_not_decisive_when_the_speeds_overlap() -> None:
    results = [_spread_doc(0.0, 2.0, 0.80, (1.0, 3.0), (0.70, 0.83)),
               _spread_doc(3.4, 9.0, 0.82, (8.0, 10.0), (0.81, 0.84))]
    rec = recommend(results, "walking_speed")
    assert rec["k_afo"] == 3.4 and rec["decisive"] is False and rec["comparable_k_afo"] == [0.0]
    assert "each gait: 3.4 Nm/deg 0.81-0.84 m/s, 0 Nm/deg 0.70-0.83 m/s)" in rec["reason"]


def test_the_blend_is_judged_on_the_range_of_its_score() -> None:
    """The blend's range by interval arithmetic over its terms (SI / 10 + SI swing / 9 -
    speed / 1.3): the ranges of the example overlap by SI alone, not once the speed adds in."""
    apart = [_spread_doc(0.0, 2.0, 1.20, (1.0, 3.0), (1.19, 1.21)),
             _spread_doc(3.4, 3.0, 0.60, (2.5, 3.5), (0.59, 0.61))]
    assert recommend(apart, "si_step_length")["decisive"] is False
    rec = recommend(apart, "blend")
    assert rec["k_afo"] == 0.0 and rec["decisive"] is True


def test_without_a_spread_whether_a_recommendation_is_decisive_is_not_known() -> None:
    """A point from before the spread was recorded, or one whose probe found fewer than 10
    periodic states: ``decisive`` None and the reason says nothing of it (unless a measured
    spread overlaps: then it is not decisive whatever the missing one would say)."""
    old = [_doc(0, 8.0, 1.0), _spread_doc(3.4, 2.0, 0.9, (1.0, 3.0), (0.89, 0.91))]
    few = [_spread_doc(0, 8.0, 1.0, (7.0, 9.0), (0.99, 1.01), n=9),
           _spread_doc(3.4, 2.0, 0.9, (1.0, 3.0), (0.89, 0.91))]
    for results in (old, few):
        rec = recommend(results, "si_step_length")
        assert rec["k_afo"] == 3.4 and rec["decisive"] is None and rec["comparable_k_afo"] == []
        assert "decisive" not in rec["reason"]
    overlap = [_spread_doc(0, 8.0, 1.0, (7.0, 9.0), (0.99, 1.01), n=9),
               _spread_doc(3.4, 2.0, 0.9, (1.0, 3.0), (0.89, 0.91)),
               _spread_doc(6.9, 2.5, 0.8, (2.0, 4.0), (0.79, 0.81))]
    rec = recommend(overlap, "si_step_length")
    assert rec["k_afo"] == 3.4 and rec["decisive"] is False and rec["comparable_k_afo"] == [6.9]
    # nothing recommended: the keys are there all the same
    for results in ([], [_spread_doc(0, 8.0, 1.0, (7.0, 9.0), (0.99, 1.01))]):
        rec = recommend(results, "si_step_length")
        assert rec["k_afo"] is None and rec["decisive"] is None and rec["comparable_k_afo"] == []


def _other_gait(k, si, speed, si_range=None, speed_range=None, point_periodic=True):
    """An other periodic gait of the cross-check (:func:`alternative_gaits`' shape), with a
    spread when ranges are given."""
    doc = {"k_afo": k, "seeded_from_k_afo": k + 1.0, "point_periodic": point_periodic,
           "global_error": 0.4, "gait": {"si_step_length_pct": si, "si_swing_time_pct": si / 2,
                                         "walking_speed_m_s": speed},
           "search": {"periodic_spread": None}}
    if si_range is not None:
        doc["search"]["periodic_spread"] = {
            "n_states": 40, "quantiles": [0.05, 0.95], "si_step_length_pct": list(si_range),
            "si_swing_time_pct": [si_range[0] / 2, si_range[1] / 2],
            "walking_speed_m_s": list(speed_range)}
    return doc


def test_the_other_periodic_gaits_weigh_in_whether_a_recommendation_is_decisive() -> None:
    """``decisive`` counts every periodic gait at a stiffness, the cross-check's as well as the
    point's own (docs/model.md 5.10): the pilot's SI-step choice of 0 Nm/deg (0.5-6.6 %) is not
    set apart from 3.4 Nm/deg when another periodic gait there walks 6.0 %."""
    results = [_spread_doc(0.0, 0.5, 0.70, (0.5, 6.6), (0.69, 0.71)),
               _spread_doc(3.4, 12.0, 0.80, (10.0, 14.0), (0.79, 0.81)),
               _spread_doc(6.9, 20.0, 0.90, (18.0, 22.0), (0.89, 0.91))]
    alone = recommend(results, "si_step_length")
    assert alone["k_afo"] == 0.0 and alone["decisive"] is True
    assert "other periodic gaits found included" not in alone["reason"]
    # another gait at a rival stiffness overlapping the choice
    rival = _other_gait(3.4, 6.0, 0.75, (5.0, 7.0), (0.74, 0.76))
    rec = recommend(results, "si_step_length", alternatives=[rival])
    assert rec["k_afo"] == 0.0 and rec["decisive"] is False and rec["comparable_k_afo"] == [3.4]
    assert ("gaits at these stiffnesses overlap on this objective (the middle 90 % of the "
            "periodic states around each gait (the other periodic gaits found included): "
            "0 Nm/deg 0.5-6.6 %, 3.4 Nm/deg 5.0-7.0 % and 10.0-14.0 % (2 gaits))") in rec["reason"]
    # another gait at the chosen stiffness that walks like a rival: the choice's range widens
    at_choice = _other_gait(0.0, 19.0, 0.72, (18.5, 19.5), (0.71, 0.73))
    rec = recommend(results, "si_step_length", alternatives=[at_choice])
    assert rec["k_afo"] == 0.0 and rec["decisive"] is False
    assert rec["comparable_k_afo"] == [3.4, 6.9]
    assert "0 Nm/deg 0.5-6.6 % and 18.5-19.5 % (2 gaits)" in rec["reason"]
    # a periodic gait where the point's own search found none is a rival too
    elsewhere = _other_gait(8.2, 3.0, 0.60, (2.0, 4.0), (0.59, 0.61), point_periodic=False)
    rec = recommend(results, "si_step_length", alternatives=[elsewhere])
    assert rec["decisive"] is False and rec["comparable_k_afo"] == [8.2]
    # apart from the choice, with its spread measured: still decisive, and said so
    apart = _other_gait(6.9, 30.0, 0.95, (29.0, 31.0), (0.94, 0.96))
    rec = recommend(results, "si_step_length", alternatives=[apart])
    assert rec["decisive"] is True
    assert "do not overlap any other stiffness's (the other periodic gaits found included)" in (
        rec["reason"])
    # apart by its own score but its spread not measured: not known
    unmeasured = _other_gait(6.9, 30.0, 0.95)
    assert recommend(results, "si_step_length", alternatives=[unmeasured])["decisive"] is None
    # ... and overlapping by its own score alone: not decisive whatever its spread
    close = _other_gait(3.4, 4.0, 0.95)
    rec = recommend(results, "si_step_length", alternatives=[close])
    assert rec["decisive"] is False and rec["comparable_k_afo"] == [3.4]
    # by speed the other gait at 3.4 (0.74-0.76 m/s) stays apart from 6.9's 0.89-0.91
    rec = recommend(results, "walking_speed", alternatives=[rival])
    assert rec["k_afo"] == 6.9 and rec["decisive"] is True
    # by_objective weighs them the same way
    summary = by_objective(results, None, [rival])
    assert summary["si_step_length"] == {"k_afo": 0.0, "decisive": False,
                                         "comparable_k_afo": [3.4], "better_k_afo": []}
    assert by_objective(results)["si_step_length"]["decisive"] is True


def test_an_other_gait_wholly_better_than_the_choice_is_named_as_better_not_as_overlapping(
) -> None:
    """The choice is the best point; another gait of the cross-check can beat it outright
    (at a stiffness whose own search found none, or at a periodic one). Not decisive, and the
    reason says "better", not "overlap"; a tie with the choice's worst is an overlap."""
    results = [_spread_doc(0.0, 4.0, 0.70, (3.0, 6.0), (0.69, 0.71)),
               _spread_doc(3.4, 12.0, 0.80, (10.0, 14.0), (0.79, 0.81)),
               _doc(8.2, 20.0, 0.5, periodic=False, e=5.0)]
    better = _other_gait(8.2, 1.0, 0.60, (0.5, 1.5), (0.59, 0.61), point_periodic=False)
    rec = recommend(results, "si_step_length", alternatives=[better])
    assert rec["k_afo"] == 0.0 and rec["decisive"] is False
    assert rec["better_k_afo"] == [8.2] and rec["comparable_k_afo"] == []
    assert ("; not decisive: another periodic gait the cross-check found is better on this "
            "objective than the recommended stiffness's (not chosen from: which gait the "
            "patient would walk, the model cannot say): 8.2 Nm/deg 0.5-1.5 % against 0 Nm/deg "
            "3.0-6.0 %") in rec["reason"]
    assert "overlap" not in rec["reason"].split("(alternative_gaits)")[0].split("not decisive")[1]
    assert "no periodic gait of its own, so not chosen from: 8.2 Nm/deg" in rec["reason"]
    # better at one stiffness, overlapping at another: both said
    rival = _other_gait(3.4, 6.5, 0.75, (6.0, 7.0), (0.74, 0.76))
    rec = recommend(results, "si_step_length", alternatives=[better, rival])
    assert rec["better_k_afo"] == [8.2] and rec["comparable_k_afo"] == [3.4]
    assert "; within the periodicity tolerance (E <= 3) the model's gaits" in rec["reason"]
    # a tie (the rival's best equals the choice's worst) is not beaten: an overlap
    tie = _other_gait(3.4, 6.0, 0.75, (6.0, 6.5), (0.74, 0.76))
    rec = recommend(results, "si_step_length", alternatives=[tie])
    assert rec["decisive"] is False and rec["comparable_k_afo"] == [3.4]
    # by speed (higher is better): a faster other gait is better, and the speeds read low to high
    fast = _other_gait(3.4, 6.0, 0.60, (6.0, 6.5), (0.58, 0.62))
    faster = _other_gait(8.2, 6.0, 0.95, (6.0, 6.5), (0.94, 0.96), point_periodic=False)
    rec = recommend(results, "walking_speed", alternatives=[fast, faster])
    assert rec["k_afo"] == 3.4 and rec["better_k_afo"] == [8.2]
    assert ("8.2 Nm/deg 0.94-0.96 m/s against 3.4 Nm/deg 0.58-0.62 m/s and 0.79-0.81 m/s "
            "(2 gaits)") in rec["reason"]


def test_an_unmeasured_other_gait_at_the_chosen_stiffness_leaves_the_verdict_unknown() -> None:
    """Another gait at the chosen stiffness without a spread (its probe found too few states),
    apart from the rivals by its own score: whether the choice is decisive is not known; the
    same for an other gait stored before spreads were probed (no ``search`` at all)."""
    results = [_spread_doc(0.0, 1.0, 0.70, (0.5, 2.0), (0.69, 0.71)),
               _spread_doc(3.4, 12.0, 0.80, (10.0, 14.0), (0.79, 0.81))]
    assert recommend(results, "si_step_length")["decisive"] is True
    unmeasured = _other_gait(0.0, 3.0, 0.72)
    rec = recommend(results, "si_step_length", alternatives=[unmeasured])
    assert rec["decisive"] is None and rec["comparable_k_afo"] == []
    stored = {k: v for k, v in unmeasured.items() if k != "search"}
    assert recommend(results, "si_step_length", alternatives=[stored])["decisive"] is None
    assert by_objective(results, None, [stored])["si_step_length"]["decisive"] is None


def test_the_blend_weighs_the_other_gaits_by_interval_arithmetic() -> None:
    """The blend's range of another gait (its three terms' ranges combined) widens its
    stiffness's range as a single objective's does."""
    results = [_spread_doc(0.0, 1.0, 1.00, (0.5, 2.0), (0.99, 1.01)),
               _spread_doc(3.4, 12.0, 0.80, (10.0, 14.0), (0.79, 0.81))]
    assert recommend(results, "blend")["decisive"] is True
    slow_asymmetric = _other_gait(0.0, 13.0, 0.70, (12.0, 14.0), (0.69, 0.71))
    rec = recommend(results, "blend", alternatives=[slow_asymmetric])
    assert rec["k_afo"] == 0.0 and rec["decisive"] is False and rec["comparable_k_afo"] == [3.4]
    assert "0 Nm/deg blend score" in rec["reason"] and "(2 gaits)" in rec["reason"]


def test_the_trade_off_curves_carry_each_points_spread() -> None:
    from app.analysis.whatif import trade_off

    results = [_spread_doc(0.0, 2.0, 0.70, (1.0, 9.0), (0.69, 0.71)), _doc(6.9, 1.0, 1.2)]
    curves = trade_off(results)
    assert curves["si_step_length_pct_spread"] == [[1.0, 9.0], None]
    assert curves["walking_speed_m_s_spread"] == [[0.69, 0.71], None]
    assert curves["step_length_left_m_spread"] == [None, None]


def test_a_minimally_adapted_point_carries_the_spread_of_its_own_parameters(pilot) -> None:
    """Parameters with no periodic gait at 6.9 Nm/deg (the inverse prior, E 12.7): the
    adaptation changes them, and the spread is the probe's around the adapted gait at the
    adapted parameters."""
    from app.model.parameters import PRIOR_LUMPED_PARAMETERS, LumpedParameters
    from app.model.search import spread_probe

    doc = whatif_point(pilot, PRIOR_LUMPED_PARAMETERS, 6.9, afo_side="left",
                       adaptation="minimal")
    assert doc["periodic"] and doc["search"]["method"] == "adapted"
    spread = doc["search"]["periodic_spread"]
    assert spread is not None and spread["n_states"] >= 10
    for key in ("si_step_length_pct", "walking_speed_m_s"):
        lo, hi = spread[key]
        assert lo - 1e-9 <= doc["gait"][key] <= hi + 1e-9
    state = [doc["search"]["reduced_state"][n] for n in REDUCED_NAMES]
    used = LumpedParameters.from_dict(doc["adaptation"]["lumped_parameters"])
    assert spread == spread_probe(pilot, used, state, k_afo_nm_per_deg=6.9, afo_side="left")
    # the task run_whatif's pool runs for it (from the point's document alone) gives the same
    from app.analysis.whatif import point_spread

    slim = {"periodic": True, "k_afo": doc["k_afo"], "lumped_parameters":
            doc["lumped_parameters"], "search": {"reduced_state": doc["search"]["reduced_state"]}}
    assert point_spread(pilot, slim, afo_side="left") == spread


def test_a_points_spread_is_a_function_of_its_state_not_of_the_search_that_found_it(
        pilot) -> None:
    """The same state found by the cold search and, seeded with it, kept by a minimal
    adaptation (a patient's path): the same spread (the searches' own samples differ: a warm
    search sees a patch on one side of the optimum). Searches that reach the same gait by other
    paths end at other states, and their spreads differ somewhat too (docs/model.md 5.10)."""
    cold = whatif_point(pilot, DEFAULT_LUMPED_PARAMETERS, 1.025, afo_side="left")
    state = [cold["search"]["reduced_state"][n] for n in REDUCED_NAMES]
    kept = whatif_point(pilot, DEFAULT_LUMPED_PARAMETERS, 1.025, afo_side="left",
                        adaptation="minimal", seed_state=state)
    assert kept["search"]["method"] == "seed" and kept["gait"] == cold["gait"]
    assert kept["search"]["periodic_spread"] == cold["search"]["periodic_spread"]
    assert cold["search"]["periodic_spread"]["n_states"] >= 10


def test_a_point_without_a_periodic_gait_has_no_spread(pilot) -> None:
    from app.model.parameters import PRIOR_LUMPED_PARAMETERS

    doc = whatif_point(pilot, PRIOR_LUMPED_PARAMETERS, 6.9, afo_side="left")
    assert not doc["periodic"] and doc["search"]["periodic_spread"] is None


def test_each_objective_says_what_it_would_choose_and_whether_the_model_can_decide_it() -> None:
    """The sweep of the overlap example: by SI step 0 Nm/deg, not decisive against 3.4; by speed
    6.9, decisive; the same verdicts as a recommendation under each objective."""
    from app.analysis.whatif import OBJECTIVES

    results = [_spread_doc(0.0, 2.0, 0.70, (1.0, 9.0), (0.69, 0.71)),
               _spread_doc(3.4, 5.0, 0.80, (3.0, 6.0), (0.79, 0.81)),
               _spread_doc(6.9, 13.0, 0.90, (12.0, 14.0), (0.89, 0.91))]
    summary = by_objective(results)
    assert list(summary) == list(OBJECTIVES)
    assert summary["si_step_length"] == {"k_afo": 0.0, "decisive": False,
                                         "comparable_k_afo": [3.4], "better_k_afo": []}
    assert summary["walking_speed"] == {"k_afo": 6.9, "decisive": True, "comparable_k_afo": [],
                                        "better_k_afo": []}
    for objective in OBJECTIVES:
        rec = recommend(results, objective)
        assert summary[objective] == {k: rec[k] for k in ("k_afo", "decisive",
                                                          "comparable_k_afo", "better_k_afo")}
    assert by_objective([])["blend"] == {"k_afo": None, "decisive": None,
                                         "comparable_k_afo": [], "better_k_afo": []}
