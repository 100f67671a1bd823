"""The next toe-off's pitch and rate read a little before the detected toe-off, on the IMU's
trace and on the model's at the same time after the heel strike (a departure from the seed's
Eq. 3-20, 3-21, which read them at the toe-off itself).

The shank turns fast at toe-off (about 140 deg/s, and its rate changes by thousands of deg/s^2
there), so a detector that times the toe-off a few milliseconds off hands the seed's t2
constraints a pitch and a rate of another instant than the model's toe-off: an inconsistency
the solver resolved with the other leg's swing 20-40 ms long (docs/inverse.md, "The next
toe-off's readings"). Read at the same instant on both sides, the timing error is left to the
stance time's band alone."""

from __future__ import annotations

import numpy as np
import pytest

from app.analysis.session import prepare_session
from app.errors import InputError
from app.imu.synthetic import session_to_csv
from app.model.anthropometry import anthropometry_from_stature
from app.model.inverse import (
    PRE_TOE_OFF_S,
    CycleTargets,
    InverseOptions,
    ModelEvaluator,
    median_targets,
)
from tests.unit.inverse.ideal_imu import ideal_measurement, left_shank_pitch_at, truth_walk

K_AFO = 3.4
BASE = {
    "index": 2, "swing_time_s": 0.45, "stance_time_s": 0.9, "t_heel_strike_s": 4.1,
    "t_next_toe_off_s": 5.0, "shank_pitch_deg": [45.0, -20.0, 50.0],
    "shank_pitch_rate_deg_s": [200.0, 10.0, 150.0],
}
PRE = {"dt_s": 0.04, "shank_pitch_deg": 44.0, "shank_pitch_rate_deg_s": 120.0}


def _left_shank_rate_at(doc: dict, at_s: float) -> float:
    t = np.asarray(doc["trajectory"]["t_s"])
    thd = np.asarray(doc["trajectory"]["thetadot_deg_s"])
    return float(np.interp(at_s, t, thd[:, 1] - thd[:, 0]))


@pytest.fixture(scope="module")
def walked(walked_cycle):
    anth, d, params = walked_cycle
    m = ideal_measurement(anth, d, params, k_afo_nm_per_deg=K_AFO, contralateral=True)
    return {"anth": anth, "doc": d, "x": m["x"], "targets": m["targets"]}


def _read_before(walked: dict, stance_s: float, dt_s: float) -> np.ndarray:
    """The evaluator's six features at the truth's vector, with the cycle's measured stance
    ``stance_s`` and readings ``dt_s`` before that toe-off (their measured values: zeros)."""
    targets = CycleTargets(
        walked["targets"].swing_time_s, stance_s, walked["targets"].shank_pitch_deg,
        walked["targets"].shank_pitch_rate_deg_s, pre_toe_off_s=dt_s,
        shank_pitch_pre_toe_off_deg=0.0, shank_pitch_rate_pre_toe_off_deg_s=0.0)
    ev = ModelEvaluator(walked["anth"], targets, k_afo_nm_per_deg=K_AFO, afo_side="left")(
        walked["x"][None, :])
    assert ev.complete[0]
    return ev.features[0]


def test_the_model_reads_the_shank_where_the_imu_did_after_its_own_heel_strike(walked) -> None:
    d = walked["doc"]
    _, t1, _, _, t4 = d["events_s"]
    stance = t4 - t1
    for shift_s in (-0.008, 0.0, 0.006):  # the detector's toe-off early, exact, late
        f = _read_before(walked, stance + shift_s, PRE_TOE_OFF_S)
        at = t1 + stance + shift_s - PRE_TOE_OFF_S
        assert f[4] == pytest.approx(left_shank_pitch_at(d, at), abs=0.02)
        assert f[5] == pytest.approx(_left_shank_rate_at(d, at), abs=1.0)
        assert f[1] == pytest.approx(stance, abs=1e-9)  # the model's own stance, unchanged


def test_a_late_toe_off_moves_only_the_stance_residual(walked) -> None:
    """The seed's readings at the toe-off carry the detector's timing error into the t2 pitch
    and rate; read before it, at the same instant on the model and the trace, they do not."""
    d = walked["doc"]
    _, t1, _, _, t4 = d["events_s"]
    late_s = 0.004
    t = walked["targets"].without_contralateral()
    # the IMU at a toe-off detected 4 ms late: the shank has swung on (at its toe-off rate)
    pitch_late = t.shank_pitch_deg[2] + t.shank_pitch_rate_deg_s[2] * late_s
    seed_reading = CycleTargets(t.swing_time_s, t.stance_time_s + late_s,
                                (t.shank_pitch_deg[0], t.shank_pitch_deg[1], pitch_late),
                                t.shank_pitch_rate_deg_s)
    ev = ModelEvaluator(walked["anth"], seed_reading, k_afo_nm_per_deg=K_AFO,
                        afo_side="left")(walked["x"][None, :])
    seed_residual = ev.features[0] - seed_reading.measured()
    assert abs(seed_residual[4]) > 0.3  # a third of the 1 deg band and more
    at = t4 + late_s - PRE_TOE_OFF_S
    measured = CycleTargets(
        t.swing_time_s, t4 - t1 + late_s, t.shank_pitch_deg, t.shank_pitch_rate_deg_s,
        pre_toe_off_s=PRE_TOE_OFF_S, shank_pitch_pre_toe_off_deg=left_shank_pitch_at(d, at),
        shank_pitch_rate_pre_toe_off_deg_s=_left_shank_rate_at(d, at))
    ev = ModelEvaluator(walked["anth"], measured, k_afo_nm_per_deg=K_AFO, afo_side="left")(
        walked["x"][None, :])
    residual = ev.features[0] - measured.measured()
    assert residual[1] == pytest.approx(-late_s, abs=1e-9)
    assert residual[[0, 2, 3]] == pytest.approx([0.0, 0.0, 0.0], abs=1e-6)
    assert abs(residual[4]) < 0.02 and abs(residual[5]) < 1.0
    assert abs(residual[1]) <= InverseOptions().time_tolerance_s


def test_past_the_models_toe_off_the_reading_continues_at_the_end_rate(walked) -> None:
    _, t1, _, _, t4 = walked["doc"]["events_s"]
    at_toe_off = _read_before(walked, t4 - t1, 0.0)
    later = _read_before(walked, t4 - t1 + 0.01, 0.0)
    assert later[5] == pytest.approx(at_toe_off[5], abs=1e-9)
    assert later[4] == pytest.approx(at_toe_off[4] + 0.01 * at_toe_off[5], abs=1e-9)
    # and at the toe-off itself it is the seed's reading there
    seed = ModelEvaluator(walked["anth"], walked["targets"].without_contralateral(),
                          k_afo_nm_per_deg=K_AFO, afo_side="left")(walked["x"][None, :])
    assert at_toe_off[4:6] == pytest.approx(seed.features[0, 4:6], abs=1e-9)


BEFORE = "before_toe_off"


def test_targets_take_the_readings_only_when_asked_and_use_them_for_t2() -> None:
    assert CycleTargets.from_mapping({**BASE, "pre_toe_off": PRE}).pre_toe_off_s is None
    targets = CycleTargets.from_mapping({**BASE, "pre_toe_off": PRE}, toe_off_reading=BEFORE)
    assert targets.pre_toe_off_s == 0.04
    assert targets.measured()[4:6] == pytest.approx([44.0, 120.0])
    assert CycleTargets.from_mapping(targets.to_dict(), toe_off_reading=BEFORE) == targets
    flat = {**BASE, "pre_toe_off_s": 0.04, "shank_pitch_pre_toe_off_deg": 44.0,
            "shank_pitch_rate_pre_toe_off_deg_s": 120.0}
    assert CycleTargets.from_mapping(flat, toe_off_reading=BEFORE) == targets
    seed = targets.without_pre_toe_off()
    assert seed.pre_toe_off_s is None and seed.measured()[4:6] == pytest.approx([50.0, 150.0])
    # the contralateral relaxations keep the readings
    contra = {"t_heel_strike_s": 4.7, "shank_pitch_deg": 22.5}
    eight = CycleTargets.from_mapping({**BASE, "contralateral": contra, "pre_toe_off": PRE},
                                      toe_off_reading=BEFORE)
    assert eight.relaxed() and all(r.pre_toe_off_s == 0.04 for r in eight.relaxed())
    other = CycleTargets.from_mapping({**BASE, "pre_toe_off": {**PRE, "shank_pitch_deg": 46.0}},
                                      toe_off_reading=BEFORE)
    median = median_targets([targets, other])
    assert median.pre_toe_off_s == 0.04
    assert median.shank_pitch_pre_toe_off_deg == pytest.approx(45.0)
    # a session with a cycle read at the toe-off, or read at two offsets, has an anchor read at
    # the toe-off
    assert median_targets([targets, seed]).pre_toe_off_s is None
    shifted = CycleTargets.from_mapping({**BASE, "pre_toe_off": {**PRE, "dt_s": 0.02}},
                                        toe_off_reading=BEFORE)
    assert median_targets([targets, shifted]).pre_toe_off_s is None


@pytest.mark.parametrize(("pre", "field"), [
    ({"dt_s": 0.04, "shank_pitch_deg": 44.0}, "shank_pitch_rate_pre_toe_off_deg_s"),
    ({"shank_pitch_deg": 44.0, "shank_pitch_rate_deg_s": 120.0}, "pre_toe_off_s"),
    ({**PRE, "dt_s": 0.9}, "pre_toe_off_s"),  # the whole stance
    ({**PRE, "dt_s": -0.01}, "pre_toe_off_s"),
    ({**PRE, "shank_pitch_deg": 300.0}, "shank_pitch_pre_toe_off_deg"),
    ({**PRE, "shank_pitch_rate_deg_s": float("nan")}, "shank_pitch_rate_pre_toe_off_deg_s"),
    ({**PRE, "shank_pitch_rate_deg_s": 2500.0}, "shank_pitch_rate_pre_toe_off_deg_s"),
    ([0.04, 44.0, 120.0], "pre_toe_off"),
])
def test_bad_readings_are_rejected_by_name(pre: object, field: str) -> None:
    with pytest.raises(InputError) as err:
        CycleTargets.from_mapping({**BASE, "pre_toe_off": pre}, toe_off_reading=BEFORE)
    assert err.value.problems[0].field == field
    # by default they are not read at all, so they cannot fail a cycle
    assert CycleTargets.from_mapping({**BASE, "pre_toe_off": pre}).pre_toe_off_s is None


def test_an_unknown_reading_is_rejected_by_name() -> None:
    for make in (lambda: InverseOptions(toe_off_reading="at_heel_strike"),
                 lambda: CycleTargets.from_mapping(BASE, toe_off_reading="at_heel_strike")):
        with pytest.raises(InputError) as err:
            make()
        assert err.value.problems[0].field == "toe_off_reading"


def test_the_pipeline_reads_the_trace_before_each_detected_toe_off(short_session) -> None:
    raw = session_to_csv(short_session.session).encode()
    prepared = prepare_session(raw, source_name="s.csv", content_type="text/csv",
                               afo_side="left")
    anth = anthropometry_from_stature(1.78, 68.4, "male")
    errors = []
    for c in prepared.cycles:
        pre = c["pre_toe_off"]
        assert pre["dt_s"] == PRE_TOE_OFF_S
        assert CycleTargets.from_mapping(c, toe_off_reading=BEFORE).measured()[4] == (
            pre["shank_pitch_deg"])
        walk = truth_walk(short_session.truth, c["t_toe_off_s"], anth, k_afo_nm_per_deg=K_AFO)
        if walk is None:
            continue
        true, res = walk
        # the same absolute instant on the truth's own cycle (its clock starts at its toe-off)
        at = c["t_next_toe_off_s"] - PRE_TOE_OFF_S - true["t_toe_off_s"] + res["events_s"][0]
        if at > res["events_s"][4]:
            continue  # a chained session's next cycle
        errors.append((pre["shank_pitch_deg"] - left_shank_pitch_at(res, at),
                       pre["shank_pitch_rate_deg_s"] - _left_shank_rate_at(res, at)))
    assert len(errors) >= 3
    pitch_err, rate_err = np.abs(np.array(errors)).max(axis=0)
    assert pitch_err < 0.5 and rate_err < 10.0


def _pre_targets(walked: dict, stance_s: float | None = None) -> CycleTargets:
    """The walked cycle's six constraints with its t2 readings PRE_TOE_OFF_S before the
    toe-off (measured stance ``stance_s``, default the truth's)."""
    t = walked["targets"].without_contralateral()
    _, t1, _, _, t4 = walked["doc"]["events_s"]
    stance = t4 - t1 if stance_s is None else stance_s
    at = t1 + stance - PRE_TOE_OFF_S
    return CycleTargets(t.swing_time_s, stance, t.shank_pitch_deg, t.shank_pitch_rate_deg_s,
                        pre_toe_off_s=PRE_TOE_OFF_S,
                        shank_pitch_pre_toe_off_deg=left_shank_pitch_at(walked["doc"], at),
                        shank_pitch_rate_pre_toe_off_deg_s=_left_shank_rate_at(walked["doc"], at))


def test_by_default_the_solver_reads_t2_at_the_toe_off_as_the_seed_does(walked) -> None:
    """Targets built with the readings are solved with the seed's t2 unless
    ``toe_off_reading="before_toe_off"``; with it, the answer's t2 features are the model's
    shank at t1 + stance - dt."""
    from app.model.inverse import solve_cycle

    pre = _pre_targets(walked)
    kwargs = {"k_afo_nm_per_deg": K_AFO, "afo_side": "left", "warm_start": [walked["x"]]}
    default = solve_cycle(pre, walked["anth"], **kwargs)
    seed = solve_cycle(pre.without_pre_toe_off(), walked["anth"], **kwargs)
    assert default.feasible and np.array_equal(default.residuals, seed.residuals)
    assert default.extra["toe_off_reading"] == "at_toe_off"
    before = solve_cycle(pre, walked["anth"], options=InverseOptions(toe_off_reading=BEFORE),
                         **kwargs)
    assert before.feasible and before.extra["toe_off_reading"] == BEFORE
    t4 = walked["doc"]["events_s"][4]
    model = ModelEvaluator(walked["anth"], pre, k_afo_nm_per_deg=K_AFO, afo_side="left")(
        np.asarray(before.variables)[None, :])
    assert before.extra["features"][4:6] == pytest.approx(model.features[0, 4:6], abs=1e-9)
    model_t1 = model.features[0, 0]  # the answer's own swing: its heel strike time
    at = model_t1 + pre.stance_time_s - PRE_TOE_OFF_S
    assert abs(at - (t4 - PRE_TOE_OFF_S)) < 0.01  # near the truth's reading instant


def test_a_warm_start_solved_at_another_stance_starts_the_path_on_a_solved_point(
    walked,
) -> None:
    """A warm start's t2 features read before the toe-off belong to its own cycle's stance;
    a cycle with another stance re-reads them at the warm start (one model run) instead of
    starting its homotopy several bands off."""
    from app.model.inverse import solve_cycle, warm_start_at

    _, t1, _, _, t4 = walked["doc"]["events_s"]
    options = InverseOptions(toe_off_reading=BEFORE)
    kwargs = {"k_afo_nm_per_deg": K_AFO, "afo_side": "left"}
    source_targets = _pre_targets(walked, t4 - t1 - 0.03)  # read 30 ms earlier
    source = solve_cycle(source_targets, walked["anth"], warm_start=[walked["x"]],
                         options=options, **kwargs)
    assert source.complete
    warm = warm_start_at(source, ModelEvaluator(walked["anth"], source_targets, **kwargs),
                         options=options)
    cycle = _pre_targets(walked)
    own = ModelEvaluator(walked["anth"], cycle, **kwargs)(np.asarray(warm.variables)[None, :],
                                                          start=warm.start)
    assert abs(own.features[0, 4] - warm.features[4]) > 1.0  # more than a band apart
    solved = solve_cycle(cycle, walked["anth"], warm_start=[warm], options=options, **kwargs)
    assert solved.feasible


def test_analyze_cycle_uses_the_readings_only_under_the_option(walked) -> None:
    from app.analysis.session import analyze_cycle

    subject = {"stature_m": 1.78, "mass_kg": 68.4, "sex": "male"}
    pre = _pre_targets(walked)
    with_readings = pre.to_dict()
    without = pre.without_pre_toe_off().to_dict()
    kwargs = {"subject": subject, "k_afo_nm_per_deg": K_AFO, "afo_side": "left",
              "warm_start": [walked["x"]], "include_trajectory": False}
    a, b = analyze_cycle(with_readings, **kwargs), analyze_cycle(without, **kwargs)
    assert a["constraint_residuals"] == b["constraint_residuals"] and a["gait"] == b["gait"]
    assert "pre_toe_off" not in a["measured"] and a["solver"]["toe_off_reading"] == "at_toe_off"
    c = analyze_cycle(with_readings, options=InverseOptions(toe_off_reading=BEFORE), **kwargs)
    assert c["measured"]["pre_toe_off"]["dt_s"] == PRE_TOE_OFF_S
    assert c["solver"]["toe_off_reading"] == BEFORE and c["feasible"]


def test_the_session_anchor_reads_t2_as_the_cycles_do(walked) -> None:
    from app.analysis.session import solve_anchor

    subject = {"stature_m": 1.78, "mass_kg": 68.4, "sex": "male"}
    pre = _pre_targets(walked)
    kwargs = {"subject": subject, "k_afo_nm_per_deg": K_AFO, "afo_side": "left",
              "n_extra_anchors": 0}
    default = solve_anchor([pre.to_dict()] * 2, **kwargs)
    seed = solve_anchor([pre.without_pre_toe_off().to_dict()] * 2, **kwargs)
    assert default == seed
    before = solve_anchor([pre.to_dict()] * 2, options=InverseOptions(toe_off_reading=BEFORE),
                          **kwargs)
    assert len(before) == 1
    assert abs(before[0]["features"][4] - pre.shank_pitch_pre_toe_off_deg) <= 1.0
    assert abs(seed[0]["features"][4] - pre.shank_pitch_deg[2]) <= 1.0


def test_a_reading_the_targets_would_refuse_is_left_out_not_raised() -> None:
    from app.analysis.session import pre_toe_off_reading

    t = np.arange(0.0, 1.0, 0.01)
    pitch = 40.0 + 10.0 * t
    rate = np.full_like(t, 150.0)
    ok = pre_toe_off_reading(t, pitch, rate, 0.5, 0.04)
    assert ok == {"dt_s": 0.04, "shank_pitch_deg": pytest.approx(44.6),
                  "shank_pitch_rate_deg_s": 150.0}
    spike = rate.copy()
    spike[40:60] = 2500.0  # a saturated gyroscope around the reading
    assert pre_toe_off_reading(t, pitch, spike, 0.5, 0.04) is None
    gap = pitch.copy()
    gap[40:60] = np.nan
    assert pre_toe_off_reading(t, gap, rate, 0.5, 0.04) is None
