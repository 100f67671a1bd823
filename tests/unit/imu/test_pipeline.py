"""Cycles TO -> HS -> TO of the AFO side: timing, pitch at events, rejections, the record."""

from __future__ import annotations

import numpy as np
import pytest

from app.errors import InputError
from app.imu.io import load_session
from app.imu.pipeline import CycleConstraints, extract_cycles
from app.imu.session import ImuSession, SessionMetadata
from app.imu.synthetic import ImuNoise, analytic_walk, imu_from_kinematics, prepend_standing


def matched_errors(extraction, w, offset_s):
    """Per detected cycle: errors (TO, HS, swing, pitch TO, pitch HS) against the truth."""
    to_true, hs_true = w.to_t_s - offset_s, w.hs_t_s - offset_s
    rows = []
    for c in extraction.cycles:
        k = int(np.argmin(np.abs(to_true - c.t_toe_off_s)))
        rows.append(
            (
                c.t_toe_off_s - to_true[k],
                c.t_heel_strike_s - hs_true[k],
                c.swing_time_s - (hs_true[k] - to_true[k]),
                c.shank_pitch_deg[0] - w.pitch_to_deg[k],
                c.shank_pitch_deg[1] - w.pitch_hs_deg[k],
            )
        )
    return np.abs(np.array(rows))


@pytest.mark.parametrize("orientation", ["euler", None])
def test_round_trip_on_an_analytic_walk_meets_the_accuracy_targets(walk, orientation):
    w, kin = walk
    s = imu_from_kinematics(kin, orientation=orientation, rng=np.random.default_rng(9))
    ex = extract_cycles(s, afo_side="left")
    err = matched_errors(ex, w, kin.t_s[0])
    assert len(ex.cycles) == 16 - 2  # the turning cycle and the edge cycle are not kept
    assert np.median(err[:, 0]) <= 0.020 and np.median(err[:, 1]) <= 0.020
    assert np.median(err[:, 2]) <= 0.02 and np.max(err[:, 2]) <= 0.03
    assert np.max(err[:, 3:]) <= 3.0


def test_cycles_follow_eq_3_2_and_3_3_and_the_seed_sign(walk_csv):
    ex = extract_cycles(load_session(walk_csv, source_name="w.csv"), afo_side="left")
    for c in ex.cycles:
        assert c.swing_time_s == pytest.approx(c.t_heel_strike_s - c.t_toe_off_s, abs=1e-3)
        assert c.stance_time_s == pytest.approx(c.t_next_toe_off_s - c.t_heel_strike_s, abs=1e-3)
        assert c.shank_pitch_deg[0] > 0 > c.shank_pitch_deg[1]  # Table 3-5: +50 at TO, -10 at HS
        assert c.quality["pitch_source"] == "orientation" and c.quality["ok"]
    joined = [
        a.t_next_toe_off_s == b.t_toe_off_s for a, b in zip(ex.cycles, ex.cycles[1:], strict=False)
    ]
    assert sum(joined) >= len(ex.cycles) - 3


def test_standing_turns_and_the_transition_are_rejected_as_stretches(walk, walk_csv):
    w, kin = walk
    ex = extract_cycles(load_session(walk_csv, source_name="w.csv"), afo_side="left")
    reasons = [r.reason for r in ex.rejected]
    assert reasons[0] == "standing" and ex.rejected[0].t_end_s > 2.5
    turn = [r for r in ex.rejected if r.reason == "turn"]
    assert len(turn) == 1
    true_turn_start = w.to_t_s[8] - kin.t_s[0]
    assert turn[0].t_start_s == pytest.approx(true_turn_start, abs=0.03)
    for c in ex.cycles:
        assert not (turn[0].t_start_s < c.t_heel_strike_s < turn[0].t_end_s)
    assert [c.quality["bout_edge"] for c in ex.cycles].count(True) >= 2


def test_a_session_without_walking_is_an_input_error():
    t = np.arange(0, 20, 0.01)
    s = ImuSession(
        t_s=t, acc_m_s2=np.tile([0, 0, 9.81], (t.size, 1)), gyr_deg_s=np.zeros((t.size, 3))
    )
    with pytest.raises(InputError, match="found 0 walking cycle") as info:
        extract_cycles(s, afo_side="right")
    assert info.value.problems[0].field == "cycles" and "standing" in str(info.value)


def test_the_side_must_match_the_recording(walk):
    _, kin = walk
    s = imu_from_kinematics(kin, metadata=SessionMetadata(side="left", sample_rate_hz=100))
    with pytest.raises(InputError, match="recorded on the left side") as info:
        extract_cycles(s, afo_side="right")
    assert info.value.problems[0].field == "afo_side"
    with pytest.raises(InputError, match="left or right"):
        extract_cycles(s, afo_side="none")


def test_implausible_cycles_are_rejected_not_kept():
    w = analytic_walk(8, swing_s=0.15, stance_s=0.6, jitter=0.0, rng=np.random.default_rng(1))
    s = imu_from_kinematics(w.kinematics, noise=ImuNoise.none())
    with pytest.raises(InputError, match="found 0 walking cycle"):
        extract_cycles(s, afo_side="left")
    ex = extract_cycles(s, afo_side="left", min_cycles=0)
    assert {r.reason for r in ex.rejected} == {"implausible_cycle", "non_walking"}
    assert any("swing 0.1" in r.detail for r in ex.rejected)


def test_cycle_constraints_round_trip_and_reject_bad_records(walk_csv):
    ex = extract_cycles(load_session(walk_csv, source_name="w.csv"), afo_side="left")
    d = ex.cycles[2].to_dict()
    assert CycleConstraints.from_dict(d) == ex.cycles[2]
    assert set(ex.to_dict()) >= {"cycles", "rejected", "afo_side", "pitch_source"}
    bad = [
        ({**d, "extra": 1}, "unknown field"),
        ({k: v for k, v in d.items() if k != "swing_time_s"}, "missing field"),
        ({**d, "shank_pitch_deg": [1.0, 2.0]}, "3 numbers"),
        ({**d, "t_toe_off_s": float("nan")}, "finite"),
        ({**d, "t_heel_strike_s": d["t_next_toe_off_s"] + 1}, "ordered"),
        ({**d, "index": -1}, "non-negative"),
    ]
    for record, message in bad:
        with pytest.raises(InputError, match=message):
            CycleConstraints.from_dict(record)


def test_right_side_and_prepend_standing_keep_event_times(walk):
    w = analytic_walk(6, rng=np.random.default_rng(3))
    kin = prepend_standing(w.kinematics, standing_s=2.0)
    s = imu_from_kinematics(kin, rng=np.random.default_rng(2))
    ex = extract_cycles(s, afo_side="right")
    err = matched_errors(ex, w, kin.t_s[0])
    assert len(ex.cycles) >= 4 and np.max(err[:, :2]) < 0.03


def test_a_sharp_impact_peak_times_the_heel_strike_but_a_broad_bump_does_not():
    from app.imu.events import detect_strides
    from app.imu.orientation import estimate_pitch

    w = analytic_walk(6, jitter=0.0, rng=np.random.default_rng(0))
    s = imu_from_kinematics(w.kinematics, noise=ImuNoise.none())
    rate = estimate_pitch(s).pitch_rate_deg_s
    acc = np.linalg.norm(s.acc_m_s2, axis=1)
    hs = w.hs_t_s[2]
    sharp = acc + 60.0 * np.exp(-0.5 * ((s.t_s - (hs - 0.03)) / 0.004) ** 2)
    broad = acc + 60.0 * np.exp(-0.5 * ((s.t_s - (hs - 0.03)) / 0.06) ** 2)
    at = lambda ev: ev.hs_t_s[np.argmin(np.abs(ev.hs_t_s - hs))]  # noqa: E731
    assert at(detect_strides(s.t_s, rate, acc_norm_m_s2=sharp)) == pytest.approx(
        hs - 0.03, abs=0.003
    )
    assert at(detect_strides(s.t_s, rate, acc_norm_m_s2=broad)) == pytest.approx(hs, abs=0.01)


def test_more_cycle_record_rejections():
    d = {
        "index": 0,
        "t_toe_off_s": 1.0,
        "t_heel_strike_s": 1.4,
        "t_next_toe_off_s": 2.0,
        "swing_time_s": 0.4,
        "stance_time_s": 0.6,
        "shank_pitch_deg": [50.0, -10.0, 50.0],
        "shank_pitch_rate_deg_s": [150.0, 120.0, 150.0],
    }
    assert CycleConstraints.from_dict(d).quality == {}
    for record, message in [
        ([1, 2], "must be an object"),
        ({**d, "shank_pitch_rate_deg_s": [1.0, None, 2.0]}, "finite numbers"),
        ({**d, "swing_time_s": -0.4}, "positive"),
        ({**d, "index": True}, "non-negative integer"),
    ]:
        with pytest.raises(InputError, match=message):
            CycleConstraints.from_dict(record)


def test_generator_input_rejections():
    from app.imu.forward import SynthConfig, synthesize_session

    with pytest.raises(InputError, match="n_cycles"):
        analytic_walk(0)
    w = analytic_walk(1)
    with pytest.raises(InputError, match="sample_rate_hz"):
        imu_from_kinematics(w.kinematics, sample_rate_hz=0)
    with pytest.raises(InputError, match="afo_side"):
        synthesize_session(
            SynthConfig(stature_m=1.78, mass_kg=68.4, sex="male", afo_side="both"),
            simulate=lambda *a, **k: None,
        )
