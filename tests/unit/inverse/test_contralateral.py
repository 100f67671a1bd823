"""The other leg's heel strike from the AFO shank's gyroscope (app.imu.contralateral) and the
optional seventh constraint it gives the inverse problem (the last double stance)."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from app.analysis.session import analyze_cycle
from app.errors import InputError
from app.imu.contralateral import contralateral_events, session_contralateral_events
from app.imu.pipeline import extract_cycles
from app.model.inverse import (
    ALL_RESIDUAL_NAMES,
    CycleTargets,
    InverseOptions,
    ModelEvaluator,
    WarmStart,
    solve_cycle,
)
from tests.unit.inverse.ideal_imu import ideal_measurement, walking_cycle

SUBJECT = {"stature_m": 1.78, "mass_kg": 68.4, "sex": "male"}
K_AFO = 3.4


def test_the_other_legs_heel_strike_is_found_within_5_ms_on_a_synthetic_session(
    short_session,
) -> None:
    extraction = extract_cycles(short_session.session, afo_side="left")
    cycles = [c.to_dict() for c in extraction.cycles]
    events = session_contralateral_events(short_session.session, cycles)
    truth_to = np.array([c["t_toe_off_s"] for c in short_session.truth["cycles"]])
    errors = []
    for c, ev in zip(cycles, events, strict=True):
        k = int(np.argmin(np.abs(truth_to - c["t_toe_off_s"])))
        if abs(truth_to[k] - c["t_toe_off_s"]) > 0.1:
            continue
        true = short_session.truth["cycles"][k]
        t3 = true["t_next_toe_off_s"] - true["gait"]["double_stance_2_s"]
        assert ev.t_heel_strike_s is not None
        assert ev.quality["impact_drop_deg_s"] > 30.0
        errors.append(ev.t_heel_strike_s - t3)
    assert len(errors) >= 3
    assert np.max(np.abs(errors)) < 0.005


def test_rule_6_locates_the_other_legs_heel_strike_provisionally_and_the_cycles_again(
    short_session, monkeypatch,
) -> None:
    """Rule 6 (app.imu.events) bounds its toe-off by contralateral_events between the previous
    heel strike and rule 2's toe-off sample, on the filter's bias-corrected rate; the cycles'
    contralateral events search again up to the final toe-off on the raw gyroscope: two
    windows and signals, so the two are not one result to carry, but they agree (docs/imu.md)."""
    import app.imu.events as events_module

    calls: list[tuple[float, float, float | None]] = []

    def spy(t, rate, heel_strike_s, next_toe_off_s, rules=None):
        ev = contralateral_events(t, rate, heel_strike_s, next_toe_off_s, rules)
        calls.append((float(heel_strike_s), float(next_toe_off_s), ev.t_heel_strike_s))
        return ev

    monkeypatch.setattr(events_module, "contralateral_events", spy)
    session = short_session.session
    extraction = extract_cycles(session, afo_side="left")
    cycles = [c.to_dict() for c in extraction.cycles]
    final = session_contralateral_events(session, cycles)
    t = np.asarray(session.t_s)
    assert len(cycles) >= 3
    for c, ev in zip(cycles, final, strict=True):
        (_hs, to, provisional), = [x for x in calls if abs(x[0] - c["t_heel_strike_s"]) < 1e-4]
        assert to in t  # rule 2's toe-off sample, not the cycle's (final, sub-sample) toe-off
        assert to != c["t_next_toe_off_s"]
        assert provisional is not None and ev.t_heel_strike_s is not None
        assert abs(provisional - ev.t_heel_strike_s) < 1e-6


def test_no_impact_no_heel_strike() -> None:
    t = np.arange(0.0, 1.0, 0.01)
    rate = 50.0 * np.sin(2 * np.pi * t)  # smooth: the largest one-sample drop is ~3 deg/s
    ev = contralateral_events(t, rate, 0.1, 0.9)
    assert ev.t_heel_strike_s is None
    stepped = rate - 100.0 * (t > 0.505)  # a 100 deg/s cut between 0.50 and 0.51 s
    ev = contralateral_events(t, stepped, 0.1, 0.9)
    assert ev.t_heel_strike_s == pytest.approx(0.505, abs=0.002)


def test_targets_take_the_contralateral_heel_strike_as_a_seventh_constraint() -> None:
    base = {
        "index": 2, "swing_time_s": 0.45, "stance_time_s": 0.9, "t_next_toe_off_s": 5.0,
        "shank_pitch_deg": [45.0, -20.0, 50.0], "shank_pitch_rate_deg_s": [200.0, 10.0, 150.0],
    }
    six = CycleTargets.from_mapping(base)
    assert six.double_stance_2_s is None and len(six.measured()) == 6
    seven = CycleTargets.from_mapping({**base, "contralateral": {"t_heel_strike_s": 4.7}})
    assert seven.double_stance_2_s == pytest.approx(0.3)
    assert seven.residual_names == ALL_RESIDUAL_NAMES[:7]
    assert seven.measured()[-1] == pytest.approx(0.3)
    assert CycleTargets.from_mapping(seven.to_dict()) == seven
    missing = CycleTargets.from_mapping({**base, "contralateral": {"t_heel_strike_s": None}})
    assert missing.double_stance_2_s is None
    with pytest.raises(InputError) as err:
        CycleTargets.from_mapping({**base, "double_stance_2_s": 1.5})  # longer than the stance
    assert err.value.problems[0].field == "double_stance_2_s"
    assert InverseOptions().tolerances(7)[-1] == 0.01


def test_a_seven_feature_anchor_warm_starts_a_six_constraint_cycle() -> None:
    w = WarmStart(tuple(range(14)), (40.0, 200.0), tuple(range(7)),
                  tuple(tuple(float(i) for i in range(14)) for _ in range(7)),
                  tuple((1.0, 2.0) for _ in range(7)))
    from app.model.inverse import _fit_to

    six = _fit_to(w, 6)
    assert len(six.features) == 6 and len(six.jacobian) == 6 and len(six.start_jacobian) == 6
    assert _fit_to(six, 7).features is None  # fewer rows than needed: only the variables
    with pytest.raises(InputError):
        WarmStart(tuple(range(14)), (40.0, 200.0), tuple(range(5)))


@pytest.fixture(scope="module")
def model_cycle():
    anth, d, params = walking_cycle(k_afo_nm_per_deg=K_AFO)
    m = ideal_measurement(anth, d, params, k_afo_nm_per_deg=K_AFO, index=1, contralateral=True)
    t3, t4 = d["events_s"][3:]
    seven = replace(m["targets"], shank_pitch_contralateral_hs_deg=None)
    f = ModelEvaluator(anth, seven, k_afo_nm_per_deg=K_AFO, afo_side="left")(m["x"][None, :])
    assert f.complete[0] and f.features.shape == (1, 7)
    assert f.features[0, 6] == pytest.approx(t4 - t3, abs=1e-9)
    return {"anth": anth, "x": m["x"], "targets": seven}


def test_a_model_cycle_meets_all_seven_constraints(model_cycle) -> None:
    sol = solve_cycle(model_cycle["targets"], model_cycle["anth"], k_afo_nm_per_deg=K_AFO,
                      afo_side="left", warm_start=[(model_cycle["x"] * 1.04).tolist()])
    assert sol.feasible, sol.message
    assert sol.extra["contralateral"] == "met"
    assert len(sol.residuals) == 7 and abs(sol.residuals[6]) <= 0.01
    assert "double_stance_2_s" in sol.residuals_dict()


def test_an_unmeetable_seventh_constraint_is_relaxed_to_the_seeds_six_and_reported(
    model_cycle,
) -> None:
    t = model_cycle["targets"]
    off = replace(t, double_stance_2_s=t.double_stance_2_s + 0.25)  # 250 ms off
    opts = InverseOptions(max_evaluations=150)
    warm = [model_cycle["x"].tolist()]
    sol = solve_cycle(off, model_cycle["anth"], k_afo_nm_per_deg=K_AFO, afo_side="left",
                      warm_start=warm, options=opts)
    assert sol.extra["contralateral"] == "relaxed"
    assert sol.feasible and len(sol.residuals) == 6  # the seed's problem is met
    assert sol.extra["contralateral_residual_s"] < -0.1  # and the seventh is reported off
    required = solve_cycle(off, model_cycle["anth"], k_afo_nm_per_deg=K_AFO, afo_side="left",
                           warm_start=warm, options=replace(opts, contralateral="require"))
    assert not required.feasible and required.extra["contralateral"] == "not met"
    ignored = solve_cycle(off, model_cycle["anth"], k_afo_nm_per_deg=K_AFO, afo_side="left",
                          warm_start=warm, options=replace(opts, contralateral="ignore"))
    assert ignored.extra["contralateral"] == "ignored" and len(ignored.residuals) == 6
    entry = analyze_cycle({**off.to_dict()}, subject=SUBJECT, k_afo_nm_per_deg=K_AFO,
                          afo_side="left", warm_start=warm, options=opts,
                          include_trajectory=False)
    assert entry["solver"]["contralateral"] == "relaxed"
    assert entry["measured"]["double_stance_2_s"] == pytest.approx(off.double_stance_2_s)
    json.dumps(entry, allow_nan=False)
