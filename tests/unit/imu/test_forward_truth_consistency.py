"""A synthetic session's truth is what its cycles walked: at each event the recorded shank pitch
(what a perfect IMU reads) is the cycle's own model value, so a round trip can be exact.

The joins between cycles (``app.imu.forward``): each cycle starts with the AFO shank's pitch and
rate where the previous one ended (``SynthConfig.chain_pitch``), and what little mismatch is
left is spread over the last double stance only, after the other leg's heel strike."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from app.imu.forward import SynthConfig, synthesize_session
from app.model.anthropometry import Anthropometry
from app.model.cycle import simulate
from app.model.parameters import LumpedParameters

K_AFO = 3.4


def _own_values(truth: dict) -> list[dict]:
    """Each truth cycle re-walked alone: its pitch at the other leg's heel strike and its pitch
    and rate at its own end (the next toe-off)."""
    anth = Anthropometry.from_dict(truth["anthropometry"])
    out = []
    for c in truth["cycles"]:
        d = simulate(anth, LumpedParameters.from_dict(c["lumped_parameters"] or {}),
                     k_afo_nm_per_deg=truth["k_afo_nm_per_deg"], afo_side="left",
                     start_side="left", initial_state=c["initial_state"],
                     output_dt_s=0.001).to_dict()
        t = np.asarray(d["trajectory"]["t_s"])
        th = np.asarray(d["trajectory"]["theta_deg"])
        end = d["end_state"]
        out.append({
            "pitch_t3": float(np.interp(d["events_s"][3], t, th[:, 1] - th[:, 0])),
            "pitch_t2": end["theta_deg"][1] - end["theta_deg"][0],
            "rate_t2": end["thetadot_deg_s"][1] - end["thetadot_deg_s"][0],
        })
    return out


@pytest.fixture(scope="module")
def sessions():
    """The same session (seed) with chained and with independently drawn cycle starts."""
    out = {}
    for chained in (True, False):
        cfg = SynthConfig(stature_m=1.78, mass_kg=68.4, sex="male", k_afo_nm_per_deg=K_AFO,
                          cycles=8, seed=11, chain_pitch=chained)
        truth = synthesize_session(cfg).truth
        out[chained] = (truth, _own_values(truth))
    return out


@pytest.mark.parametrize("chained", [True, False], ids=["chained", "independent"])
def test_the_recorded_pitch_at_the_other_legs_heel_strike_is_the_cycles_own(
    sessions, chained
) -> None:
    truth, own = sessions[chained]
    err = [c["shank_pitch_contralateral_hs_deg"] - o["pitch_t3"]
           for c, o in zip(truth["cycles"], own, strict=True)]
    assert np.median(np.abs(err)) < 0.1 and np.max(np.abs(err)) < 0.5


def test_chained_cycles_record_their_own_pitch_and_rate_at_the_next_toe_off(sessions) -> None:
    def offsets(chained: bool) -> tuple[float, float]:
        truth, own = sessions[chained]
        pitch = [c["shank_pitch_deg"][2] - o["pitch_t2"]
                 for c, o in zip(truth["cycles"], own, strict=True)]
        rate = [c["shank_pitch_rate_deg_s"][2] - o["rate_t2"]
                for c, o in zip(truth["cycles"], own, strict=True)]
        return float(np.median(np.abs(pitch))), float(np.median(np.abs(rate)))

    pitch, rate = offsets(True)
    assert pitch < 0.5 and rate < 5.0  # within half the inverse mode's bands (1 deg, 10 deg/s)
    # each cycle's start drawn on its own: the next start's pitch is what is recorded
    pitch_independent, rate_independent = offsets(False)
    assert pitch_independent > 2 * pitch and rate_independent > 2 * rate


def test_a_cycle_no_walkable_cycle_follows_is_drawn_again_so_every_join_stays_chained() -> None:
    """At 6.9 N m/deg many perturbed starts stall in double stance; where none of a cycle's
    draws continues from the previous cycle's end, that previous cycle is drawn again instead
    of falling back to the unchained periodic cycle (which blended 3-10 deg of pitch into the
    previous stance, so that cycle's recorded constraints were not its own)."""
    cfg = SynthConfig(stature_m=1.78, mass_kg=68.4, sex="male", k_afo_nm_per_deg=6.9,
                      cycles=6, seed=2)  # a seed with redraws (12 had them until 2026-12-24)
    truth = synthesize_session(cfg).truth
    assert truth["joins"]["redrawn_cycles"] >= 1
    assert truth["joins"]["unchained"] == 0
    assert max(abs(c["join_mismatch_deg"]) for c in truth["cycles"]) < 0.5
    own = _own_values(truth)
    for c, o in zip(truth["cycles"], own, strict=True):
        assert abs(c["shank_pitch_deg"][2] - o["pitch_t2"]) < 0.5
        assert abs(c["shank_pitch_contralateral_hs_deg"] - o["pitch_t3"]) < 0.5


def test_a_chained_cycle_starts_where_and_when_the_previous_one_ended(sessions) -> None:
    """The model's trajectory ends at the toe-off event itself and the session's shank rate is
    the model's joint rates (a gyroscope measures the rate, it does not difference the angle):
    the recorded toe-off is the previous cycle's end to the microsecond, and the rate there is
    the kernel's toe-off state, at the cycle's start and at its end."""
    truth, _ = sessions[True]
    cycles = truth["cycles"]
    for a, b in itertools.pairwise(cycles):
        assert b["t_toe_off_s"] == pytest.approx(a["t_next_toe_off_s"], abs=1e-6)
    rate_t0 = [c["shank_pitch_rate_deg_s"][0] - (c["initial_state"]["thetadot_deg_s"][1]
                                                 - c["initial_state"]["thetadot_deg_s"][0])
               for c in cycles]
    assert np.max(np.abs(rate_t0)) < 0.5, rate_t0


def test_the_gyroscope_is_the_rate_of_the_recorded_pitch_across_blended_joins() -> None:
    """Where a join's mismatch is spread over the last double stance (independent starts: a
    few degrees and 2-34 deg/s), and over the standing-to-walking transition, the synthetic
    gyroscope is the time derivative of the recorded pitch: the blend carries the rate with the
    angle (noise-free, 1 kHz; away from the events, whose kinks a derivative smears)."""
    from app.imu.synthetic import ImuNoise

    r = synthesize_session(SynthConfig(stature_m=1.78, mass_kg=68.4, sex="male",
                                       k_afo_nm_per_deg=K_AFO, cycles=6, seed=11,
                                       chain_pitch=False, noise=ImuNoise.none(),
                                       sample_rate_hz=1000.0))
    t = np.asarray(r.session.t_s)
    gyro = np.asarray(r.session.gyr_deg_s)[:, 1]
    err = np.abs(np.gradient(np.asarray(r.session.euler_deg)[:, 1], t) - gyro)
    cycles = r.truth["cycles"]
    assert max(abs(c["join_mismatch_deg_s"]) for c in cycles[:-1]) > 10  # joins to blend
    for c in cycles[:-1]:
        blended = (t > c["t_contralateral_heel_strike_s"] + 0.01) & (
            t < c["t_next_toe_off_s"] - 0.005)
        assert err[blended].max() < 8.0  # 33 deg/s if the rate were not blended
    lead = r.truth["standing_lead_in_s"]
    transition = (t > lead - 0.99) & (t < lead - 0.01)
    assert np.abs(gyro[transition]).max() > 100 and err[transition].max() < 1.5
