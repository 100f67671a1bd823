"""The AFO shank's pitch halfway between the AFO heel strike and the other leg's heel strike:
the optional ninth constraint of the inverse problem (a departure from the seed).

Between those two heel strikes the AFO leg takes the weight and stands while the other leg
pushes off and swings. On a 6.9 N m/deg synthetic session the IMU's pitch there was within
0.1 deg (SD) of the truth, while the pipeline's solutions, which met the other eight with the
other leg's swing a mean 48 ms long, were a mean 2.5 deg off. By default the ninth constrains
the session's anchors only (docs/inverse.md, "The ninth constraint")."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from app.analysis.session import analyze_cycle, solve_anchor
from app.errors import InputError
from app.imu.contralateral import session_contralateral_events
from app.imu.pipeline import extract_cycles
from app.model.anthropometry import anthropometry_from_stature
from app.model.inverse import (
    ALL_RESIDUAL_NAMES,
    MID_SUPPORT_FRACTION,
    CycleTargets,
    InverseOptions,
    ModelEvaluator,
    median_targets,
    solve_cycle,
)
from tests.unit.inverse.ideal_imu import (
    ideal_measurement,
    left_shank_pitch_at,
    truth_walk,
)

SUBJECT = {"stature_m": 1.78, "mass_kg": 68.4, "sex": "male"}
K_AFO = 3.4
BASE = {
    "index": 2, "swing_time_s": 0.45, "stance_time_s": 0.9, "t_heel_strike_s": 4.1,
    "t_next_toe_off_s": 5.0, "shank_pitch_deg": [45.0, -20.0, 50.0],
    "shank_pitch_rate_deg_s": [200.0, 10.0, 150.0],
}


@pytest.fixture(scope="module")
def walked(walked_cycle):
    """A cycle the model walks from the AFO (left) toe-off and the nine constraints an ideal
    IMU measures on it."""
    anth, d, params = walked_cycle
    m = ideal_measurement(anth, d, params, k_afo_nm_per_deg=K_AFO, index=1, contralateral=True,
                          mid_support=True)
    return {"anth": anth, "x": m["x"], "targets": m["targets"], "doc": d}


def test_the_model_reads_the_afo_shank_halfway_between_the_heel_strikes(walked) -> None:
    d = walked["doc"]
    _, t1, _, t3, _ = d["events_s"]
    assert walked["targets"].shank_pitch_mid_support_deg == pytest.approx(
        left_shank_pitch_at(d, t1 + MID_SUPPORT_FRACTION * (t3 - t1)), abs=0.05)
    # without the ninth the evaluator does not compute it (and records only the swing)
    eight = walked["targets"].without_mid_support()
    _, hs, _ = ModelEvaluator(walked["anth"], eight, k_afo_nm_per_deg=K_AFO,
                              afo_side="left").raw(walked["x"][None, :])
    assert np.isnan(hs[0, 4])
    ev = ModelEvaluator(walked["anth"], walked["targets"], k_afo_nm_per_deg=K_AFO,
                        afo_side="left")(walked["x"][None, :])
    assert ev.features.shape == (1, 9)
    assert ev.features[0, :8] == pytest.approx(walked["targets"].measured()[:8], abs=1e-9)


def test_targets_take_the_pitch_between_the_heel_strikes_as_a_ninth_constraint() -> None:
    contra = {"t_heel_strike_s": 4.7, "shank_pitch_deg": 22.5, "shank_pitch_mid_support_deg": 8.0}
    nine = CycleTargets.from_mapping({**BASE, "contralateral": contra})
    assert nine.residual_names == ALL_RESIDUAL_NAMES and len(ALL_RESIDUAL_NAMES) == 9
    assert nine.measured()[-3:] == pytest.approx([0.3, 22.5, 8.0])
    assert CycleTargets.from_mapping(nine.to_dict()) == nine
    assert InverseOptions().tolerances(9)[-1] == InverseOptions().angle_tolerance_deg
    eight = nine.without_mid_support()
    assert eight.residual_names == ALL_RESIDUAL_NAMES[:8]
    assert nine.without_contralateral().residual_names == ALL_RESIDUAL_NAMES[:6]
    # what a cycle falls back on, in order: the eight, then the seed's six
    assert nine.relaxed() == (eight, nine.without_contralateral())
    assert eight.relaxed() == (nine.without_contralateral(),)
    assert nine.without_contralateral().relaxed() == ()
    assert median_targets([nine, eight, nine]).shank_pitch_mid_support_deg == 8.0
    assert median_targets([eight, eight]).shank_pitch_mid_support_deg is None
    with pytest.raises(InputError) as err:  # the ninth needs the eighth
        CycleTargets.from_mapping({**BASE, "contralateral": {**contra, "shank_pitch_deg": None}})
    assert err.value.problems[0].field == "shank_pitch_mid_support_deg"
    with pytest.raises(InputError) as err:
        CycleTargets.from_mapping({**BASE, "contralateral": {
            **contra, "shank_pitch_mid_support_deg": float("inf")}})
    assert err.value.problems[0].field == "shank_pitch_mid_support_deg"


def test_by_default_a_cycle_reports_the_ninth_and_is_solved_with_the_other_eight(walked) -> None:
    t = walked["targets"]
    off = replace(t, shank_pitch_mid_support_deg=t.shank_pitch_mid_support_deg + 30.0)
    opts = InverseOptions(max_evaluations=150)
    sol = solve_cycle(off, walked["anth"], k_afo_nm_per_deg=K_AFO, afo_side="left",
                      warm_start=[walked["x"].tolist()], options=opts)
    assert opts.mid_support == "anchor"
    assert sol.feasible and len(sol.residuals) == 8 and sol.extra["contralateral"] == "met"
    assert sol.extra["mid_support_pitch"] == "reported"
    assert sol.extra["mid_support_pitch_residual_deg"] == pytest.approx(-30.0, abs=1.5)
    ignored = solve_cycle(off, walked["anth"], k_afo_nm_per_deg=K_AFO, afo_side="left",
                          warm_start=[walked["x"].tolist()],
                          options=InverseOptions(max_evaluations=150, mid_support="ignore"))
    assert np.array_equal(ignored.variables, sol.variables)
    with pytest.raises(InputError) as err:
        InverseOptions(mid_support="always")
    assert err.value.problems[0].field == "mid_support"


def test_in_cycle_mode_an_unmeetable_ninth_is_relaxed_alone_and_its_residual_reported(
    walked,
) -> None:
    t = walked["targets"]
    off = replace(t, shank_pitch_mid_support_deg=t.shank_pitch_mid_support_deg + 30.0)
    opts = InverseOptions(max_evaluations=150, mid_support="cycle")
    sol = solve_cycle(off, walked["anth"], k_afo_nm_per_deg=K_AFO, afo_side="left",
                      warm_start=[walked["x"].tolist()], options=opts)
    # the eight others are still met; only the ninth is dropped
    assert sol.feasible and len(sol.residuals) == 8
    assert sol.extra["contralateral"] == "met"
    assert sol.extra["mid_support_pitch"] == "relaxed"
    assert sol.extra["mid_support_pitch_residual_deg"] < -20.0
    entry = analyze_cycle(off.to_dict(), subject=SUBJECT, k_afo_nm_per_deg=K_AFO,
                          afo_side="left", warm_start=[walked["x"].tolist()], options=opts,
                          include_trajectory=False)
    assert entry["solver"]["mid_support_pitch"] == "relaxed"
    assert entry["measured"]["shank_pitch_mid_support_deg"] == pytest.approx(
        off.shank_pitch_mid_support_deg)
    exact = solve_cycle(t, walked["anth"], k_afo_nm_per_deg=K_AFO, afo_side="left",
                        warm_start=[walked["x"].tolist()], options=opts)
    assert exact.feasible and exact.extra["mid_support_pitch"] == "met"
    assert len(exact.residuals) == 9
    assert abs(exact.residuals_dict()["shank_pitch_mid_support_deg"]) <= 1.0


def test_the_session_anchor_is_solved_with_the_ninth(walked) -> None:
    """The anchors carry all nine features (the median cycle is solved with the ninth); with
    ``mid_support="ignore"`` eight."""
    cycle = walked["targets"].to_dict()
    anchors = solve_anchor([cycle, cycle], subject=SUBJECT, k_afo_nm_per_deg=K_AFO,
                           afo_side="left", n_extra_anchors=0)
    assert len(anchors) == 1 and len(anchors[0]["features"]) == 9
    assert abs(anchors[0]["features"][8] - cycle["shank_pitch_mid_support_deg"]) <= 1.0
    eight = solve_anchor([cycle], subject=SUBJECT, k_afo_nm_per_deg=K_AFO, afo_side="left",
                         n_extra_anchors=0, options=InverseOptions(mid_support="ignore"))
    assert len(eight[0]["features"]) == 8


def test_the_pipeline_reads_the_pitch_between_the_heel_strikes_within_half_a_degree(
    short_session,
) -> None:
    extraction = extract_cycles(short_session.session, afo_side="left")
    cycles = [c.to_dict() for c in extraction.cycles]
    events = session_contralateral_events(short_session.session, cycles,
                                          pitch_deg=extraction.pitch.pitch_deg,
                                          mid_support_fraction=MID_SUPPORT_FRACTION)
    without = session_contralateral_events(short_session.session, cycles,
                                           pitch_deg=extraction.pitch.pitch_deg)
    assert all(e.shank_pitch_mid_support_deg is None for e in without)
    assert all("shank_pitch_mid_support_deg" not in e.to_dict() for e in without)
    anth = anthropometry_from_stature(1.78, 68.4, "male")
    errors = []
    for c, ev in zip(cycles, events, strict=True):
        walk = truth_walk(short_session.truth, c["t_toe_off_s"], anth, k_afo_nm_per_deg=K_AFO)
        if walk is None or ev.t_heel_strike_s is None:
            continue
        true, res = walk
        _, t1, _, t3, _ = res["events_s"]
        true_pitch = left_shank_pitch_at(res, t1 + MID_SUPPORT_FRACTION * (t3 - t1))
        assert ev.to_dict()["shank_pitch_mid_support_deg"] == ev.shank_pitch_mid_support_deg
        errors.append(ev.shank_pitch_mid_support_deg - true_pitch)
        # the synthesiser's truth reads the same instant of its own session
        assert true["shank_pitch_mid_support_deg"] == pytest.approx(true_pitch, abs=0.3)
    assert len(errors) >= 3
    assert np.max(np.abs(errors)) < 0.5
