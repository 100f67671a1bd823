"""Synthetic sessions strung from forward cycles (the model's simulate replaced by a double)."""

from __future__ import annotations

import itertools
import json
from types import SimpleNamespace

import numpy as np
import pytest

from app.errors import InputError
from app.imu.forward import SynthConfig, synthesize_session
from app.imu.io import load_session
from app.imu.pipeline import extract_cycles
from app.imu.synthetic import analytic_walk, session_to_csv

START = {
    "theta_deg": [-15.0, 35.0, 0.0, 20.0, 0.0, -20.0],
    "thetadot_deg_s": [150.0, 200.0, 0.0, -150.0, 0.0, 150.0],
}


def closed_form_simulate(
    anth, params, *, k_afo_nm_per_deg, afo_side, start_side, initial_state=None
):
    """Stands in for app.model.cycle.simulate: one closed-form cycle from the given state.

    Swing time follows the swing hip parameter, the TO pitch follows the initial state; the
    thigh stays vertical so that knee angle = shank pitch, and the hip moves at 1.2 m/s.
    """
    th = START["theta_deg"] if initial_state is None else list(initial_state.theta_deg)
    pitch_to = th[1] - th[0]
    swing = 0.40 * (20.0 / params.k_113) ** 0.5
    w = analytic_walk(
        1,
        swing_s=swing,
        pitch_to_deg=pitch_to,
        jitter=0.0,
        dt_s=0.005,
        rng=np.random.default_rng(0),
    )
    t = w.kinematics.t_s
    pitch = -w.kinematics.shank_angle_deg
    theta = np.zeros((t.size, 6))
    side = 0 if start_side == "left" else 1
    theta[:, 3 * side + 1] = pitch
    hip = np.column_stack([1.2 * t, np.full(t.size, 0.9)])
    events = [
        0.0,
        float(w.hs_t_s[0]),
        float(w.hs_t_s[0]) + 0.1,
        float(w.to_t_s[1]) - 0.25,  # double stances as the model walks them (0.15-0.45 s)
        float(w.to_t_s[1]),
    ]
    doc = {
        "status": "complete",
        "phase": None,
        "reason": None,
        "events_s": events,
        "initial_state": START if initial_state is None else initial_state.to_dict(),
        "gait": {
            "swing_time_left_s": events[1],
            "cycle_time_s": events[4],
            "walking_speed_m_s": 1.2,
        },
        "trajectory": {
            "t_s": t.tolist(),
            "theta_deg": theta.tolist(),
            "thetadot_deg_s": np.gradient(theta, t, axis=0).tolist(),
            "hip_xy_m": hip.tolist(),
            "phase": ["x"] * t.size,
        },
    }
    return SimpleNamespace(to_dict=lambda: doc)


@pytest.fixture(scope="module")
def synth():
    cfg = SynthConfig(
        stature_m=1.78,
        mass_kg=68.4,
        sex="male",
        k_afo_nm_per_deg=3.4,
        afo_side="left",
        cycles=12,
        seed=4,
    )
    return synthesize_session(cfg, simulate=closed_form_simulate)


def test_truth_lists_every_cycle_with_events_in_session_time(synth):
    cycles = synth.truth["cycles"]
    assert len(cycles) == 12
    for a, b in itertools.pairwise(cycles):
        assert a["t_next_toe_off_s"] == pytest.approx(b["t_toe_off_s"], abs=0.006)
    assert cycles[0]["t_toe_off_s"] > synth.truth["standing_lead_in_s"] + 0.5  # after walk-in
    swings = [c["swing_time_s"] for c in cycles]
    assert np.std(swings) > 0.002  # the lumped parameters vary from cycle to cycle
    assert all(c["shank_pitch_deg"][0] > 30 > -5 > c["shank_pitch_deg"][1] for c in cycles)


def test_truth_summary_has_the_shape_of_analyze(synth):
    gait = synth.truth["summary"]["gait"]
    assert gait["swing_time_left_s"]["mean"] == pytest.approx(
        np.mean([c["gait"]["swing_time_left_s"] for c in synth.truth["cycles"]])
    )
    assert gait["swing_time_left_s"]["sd"] > 0
    json.dumps(synth.truth, allow_nan=False)


def test_pipeline_recovers_the_truth_from_the_written_session(synth):
    session = load_session(session_to_csv(synth.session).encode(), source_name="s.csv")
    assert session.metadata.side == "left"
    ex = extract_cycles(session, afo_side="left")
    truth = synth.truth["cycles"]
    to = np.array([c["t_toe_off_s"] for c in truth])
    errs = []
    for c in ex.cycles:
        k = int(np.argmin(np.abs(to - c.t_toe_off_s)))
        errs.append(
            [
                c.t_toe_off_s - to[k],
                c.t_heel_strike_s - truth[k]["t_heel_strike_s"],
                c.swing_time_s - truth[k]["swing_time_s"],
                c.shank_pitch_deg[0] - truth[k]["shank_pitch_deg"][0],
                c.shank_pitch_deg[1] - truth[k]["shank_pitch_deg"][1],
            ]
        )
    errs = np.abs(np.array(errs))
    assert len(ex.cycles) >= 10
    assert np.median(errs[:, 0]) <= 0.02 and np.median(errs[:, 1]) <= 0.02
    assert np.median(errs[:, 2]) <= 0.02
    # the double's toe-off is smooth (150 deg/s through it): since the joins' angle mismatch is
    # spread over the last double stance only, one cycle's toe-off is found 33 ms off, 4.95 deg
    # of pitch (26 ms, 3.9 deg before the prior these cycles are drawn around was scaled to the
    # body, 2026-12-24: this body's leg is 1.068 x the pilot's, so its swings are shorter and
    # the draws differ); on the model's own sessions the toe-off pitch errors stay within
    # 0.8-4.0 deg (docs/imu.md)
    assert np.median(errs[:, 3:]) <= 1.5 and np.max(errs[:, 3:]) <= 5.5
    assert ex.rejected[0].reason == "standing"


def test_a_model_that_does_not_walk_is_reported():
    def falls(*args, **kwargs):
        doc = {"status": "incomplete", "phase": "swing_left", "reason": "fell"}
        return SimpleNamespace(to_dict=lambda: doc)

    cfg = SynthConfig(stature_m=1.78, mass_kg=68.4, sex="male", cycles=3)
    with pytest.raises(InputError, match=r"does not complete a cycle .*swing_left: fell"):
        synthesize_session(cfg, simulate=falls)
    with pytest.raises(InputError, match="cycles"):
        synthesize_session(
            SynthConfig(stature_m=1.78, mass_kg=68.4, sex="male", cycles=0), simulate=falls
        )


def accelerating_simulate(*args, **kwargs):
    """closed_form_simulate with a hip that speeds up through the cycle (0.8 m/s^2), so each
    cycle ends 0.7-0.9 m/s faster than the next one starts: mismatched cycle ends."""
    res = closed_form_simulate(*args, **kwargs).to_dict()
    t = np.asarray(res["trajectory"]["t_s"])
    hip = np.asarray(res["trajectory"]["hip_xy_m"])
    hip[:, 0] = 1.2 * t + 0.4 * t**2
    res["trajectory"]["hip_xy_m"] = hip.tolist()
    return SimpleNamespace(to_dict=lambda: res)


def test_cycle_joins_carry_no_velocity_step(monkeypatch):
    """A velocity mismatch at a join must not reach the accelerometer as an impact spike."""
    cfg = SynthConfig(stature_m=1.78, mass_kg=68.4, sex="male", cycles=6, seed=5, noise=None)
    out = synthesize_session(cfg, simulate=accelerating_simulate)
    s = out.session
    acc = np.linalg.norm(s.acc_m_s2, axis=1)
    near_to = np.zeros(s.t_s.size, dtype=bool)
    for c in out.truth["cycles"]:
        near_to |= np.abs(s.t_s - c["t_toe_off_s"]) < 0.03
    assert near_to.any()
    assert float(acc[near_to].max()) < 20.0


def test_synth_starts_from_the_priors_one_step_periodic_state(monkeypatch) -> None:
    """Without ``--initial`` the synthetic session starts from the prior's periodic state as
    the one-step search (``coarse_share=0``) finds it, the search the inverse mode's periodic
    start uses and docs/inverse.md's synthetic sessions were made with (docs/model.md 5.8)."""
    import app.model.search as search

    calls: list[dict] = []
    real = search.fast_search

    def spy(*args, **kwargs):
        calls.append(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(search, "fast_search", spy)
    cfg = SynthConfig(stature_m=1.78, mass_kg=68.4, sex="male", k_afo_nm_per_deg=3.4,
                      afo_side="left", cycles=1, seed=1)
    synthesize_session(cfg)
    assert [c.get("coarse_share") for c in calls] == [0.0]
    assert calls[0]["start_side"] == "left" and calls[0]["afo_side"] == "left"
