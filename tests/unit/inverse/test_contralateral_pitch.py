"""The AFO shank's pitch at the other leg's heel strike: the optional eighth constraint of the
inverse problem (a departure from the seed), which pins the unimpaired side's step.

At the other leg's heel strike the AFO leg is the straight stance leg, so its shank pitch is
the leg's angle, and with both feet on the ground the closed chain fixes where the other foot
lands: the unimpaired step moves about 0.03 m per degree of that pitch. The seven other
constraints do not see it (docs/inverse.md, "Contralateral heel strike")."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from app.analysis.session import analyze_cycle
from app.errors import InputError
from app.imu.contralateral import session_contralateral_events
from app.imu.pipeline import extract_cycles
from app.model import kernel as K  # noqa: N812
from app.model.anthropometry import anthropometry_from_stature
from app.model.inverse import (
    ALL_RESIDUAL_NAMES,
    CycleTargets,
    InverseOptions,
    ModelEvaluator,
    median_targets,
    simulate_solution,
    solve_cycle,
)
from tests.unit.inverse.ideal_imu import (
    ideal_measurement,
    left_shank_pitch_at,
    truth_walk,
)

SUBJECT = {"stature_m": 1.78, "mass_kg": 68.4, "sex": "male"}
K_AFO = 3.4


@pytest.fixture(scope="module")
def walked(walked_cycle):
    """A cycle the model walks from the AFO (left) toe-off, its Eq. 3-15 vector and the eight
    constraints an ideal IMU measures on it."""
    anth, d, params = walked_cycle
    m = ideal_measurement(anth, d, params, k_afo_nm_per_deg=K_AFO, index=1, contralateral=True)
    x, targets = m["x"], m["targets"]
    t = np.asarray(d["trajectory"]["t_s"])
    th = np.asarray(d["trajectory"]["theta_deg"])
    return {"anth": anth, "x": x, "targets": targets, "doc": d, "t": t, "th": th}


def test_the_kernel_reads_the_stance_shanks_pitch_at_each_heel_strike(walked) -> None:
    d, t, th = walked["doc"], walked["t"], walked["th"]
    _, t1, _, t3, _ = d["events_s"]
    # at the other (right) leg's heel strike t3 the left leg stands; at t1 the right leg does
    left_at_t3 = np.interp(t3, t, th[:, 1] - th[:, 0])
    right_at_t1 = np.interp(t1, t, th[:, 4] - th[:, 3])
    assert walked["targets"].shank_pitch_contralateral_hs_deg == pytest.approx(left_at_t3,
                                                                             abs=0.1)
    ev = ModelEvaluator(walked["anth"], walked["targets"], k_afo_nm_per_deg=K_AFO,
                        afo_side="left")
    res, _, _ = ev.raw(walked["x"][None, :])
    assert np.degrees(res[0, K.R_HS_STANCE_PITCH + 1]) == pytest.approx(left_at_t3, abs=0.1)
    assert np.degrees(res[0, K.R_HS_STANCE_PITCH]) == pytest.approx(right_at_t1, abs=0.1)
    # the stance leg is straight then (its knee at the stop, within a degree of 0), so the
    # pitch is the leg's angle from the vertical
    i3 = int(np.searchsorted(t, t3))
    assert abs(th[i3 - 1, 1]) < 1.0


def test_targets_take_the_pitch_at_the_other_heel_strike_as_an_eighth_constraint() -> None:
    base = {
        "index": 2, "swing_time_s": 0.45, "stance_time_s": 0.9, "t_next_toe_off_s": 5.0,
        "shank_pitch_deg": [45.0, -20.0, 50.0], "shank_pitch_rate_deg_s": [200.0, 10.0, 150.0],
    }
    eight = CycleTargets.from_mapping(
        {**base, "contralateral": {"t_heel_strike_s": 4.7, "shank_pitch_deg": 22.5}})
    assert eight.residual_names == ALL_RESIDUAL_NAMES[:8]
    assert eight.measured()[-2:] == pytest.approx([0.3, 22.5])
    assert CycleTargets.from_mapping(eight.to_dict()) == eight
    assert InverseOptions().tolerances(8)[-1] == InverseOptions().angle_tolerance_deg
    seven = CycleTargets.from_mapping(
        {**base, "contralateral": {"t_heel_strike_s": 4.7, "shank_pitch_deg": None}})
    assert seven.residual_names == ALL_RESIDUAL_NAMES[:7]
    assert median_targets([eight, eight]).shank_pitch_contralateral_hs_deg == 22.5
    assert median_targets([seven, eight]).shank_pitch_contralateral_hs_deg == 22.5
    with pytest.raises(InputError) as err:  # a pitch without its heel strike
        CycleTargets.from_mapping({**base, "shank_pitch_contralateral_hs_deg": 20.0})
    assert err.value.problems[0].field == "shank_pitch_contralateral_hs_deg"
    assert "double_stance_2_s" in err.value.problems[0].message
    with pytest.raises(InputError) as err:
        CycleTargets.from_mapping({**base, "double_stance_2_s": 0.3,
                                   "shank_pitch_contralateral_hs_deg": float("nan")})
    assert err.value.problems[0].field == "shank_pitch_contralateral_hs_deg"


def test_the_eighth_constraint_pins_the_unimpaired_step(walked) -> None:
    """From warm starts whose unimpaired side's parameters are off by -30..+25 %, with the pitch
    at that leg's heel strike the other leg's step is within 0.03 m of the truth from every
    start that meets the eight, and no farther than the seven constraints leave it.

    Measured: with the pilot's prior and box on this body (leg 1.068 x the pilot's; until
    2026-12-24) the seven left the step up to 0.14-0.17 m off, and the eight 0.03; with both
    scaled to the body, as the default now has them, the seven leave it up to 0.018 m off and
    the eight 0.005 (docs/inverse.md, "The whole chain scaled with the body")."""
    anth, x, eight = walked["anth"], walked["x"], walked["targets"]
    seven = replace(eight, shank_pitch_contralateral_hs_deg=None)
    truth = walked["doc"]["gait"]["step_length_right_m"]
    errors: dict[int, list[float]] = {7: [], 8: []}
    for scale in (0.7, 0.8, 1.25):
        warm = x.copy()
        warm[len(x) - 5:] *= scale  # k_212 .. k_223: the unimpaired side (seed side 2)
        for targets in (seven, eight):
            sol = solve_cycle(targets, anth, k_afo_nm_per_deg=K_AFO, afo_side="left",
                              warm_start=[warm.tolist()])
            if not (sol.feasible and sol.extra["contralateral"] == "met"):
                continue  # (a solve may relax: measured under the earlier defaults)
            assert len(sol.residuals) == len(targets.measured())
            assert ("shank_pitch_contralateral_hs_deg" in sol.residuals_dict()) == (
                targets is eight)
            doc = simulate_solution(sol, anth, k_afo_nm_per_deg=K_AFO, afo_side="left").to_dict()
            errors[len(sol.residuals)].append(doc["gait"]["step_length_right_m"] - truth)
    assert len(errors[7]) >= 3 and len(errors[8]) >= 3
    assert np.max(np.abs(errors[8])) < 0.03
    assert np.max(np.abs(errors[8])) <= np.max(np.abs(errors[7]))


def test_an_unmeetable_pitch_is_relaxed_with_the_double_stance_and_both_are_reported(
    walked,
) -> None:
    t = walked["targets"]
    off = replace(t, shank_pitch_contralateral_hs_deg=t.shank_pitch_contralateral_hs_deg + 40.0)
    sol = solve_cycle(off, walked["anth"], k_afo_nm_per_deg=K_AFO, afo_side="left",
                      warm_start=[walked["x"].tolist()],
                      options=InverseOptions(max_evaluations=150))
    assert sol.extra["contralateral"] == "relaxed"
    assert sol.feasible and len(sol.residuals) == 6
    assert sol.extra["contralateral_pitch_residual_deg"] < -20.0
    assert abs(sol.extra["contralateral_residual_s"]) < 0.05
    entry = analyze_cycle(off.to_dict(), subject=SUBJECT, k_afo_nm_per_deg=K_AFO,
                          afo_side="left", warm_start=[walked["x"].tolist()],
                          options=InverseOptions(max_evaluations=150), include_trajectory=False)
    assert entry["solver"]["contralateral"] == "relaxed"
    assert entry["solver"]["contralateral_pitch_residual_deg"] == pytest.approx(
        sol.extra["contralateral_pitch_residual_deg"])
    assert entry["measured"]["shank_pitch_contralateral_hs_deg"] == pytest.approx(
        off.shank_pitch_contralateral_hs_deg)


def test_the_pipeline_reads_the_pitch_at_the_other_heel_strike_within_a_degree(
    short_session,
) -> None:
    extraction = extract_cycles(short_session.session, afo_side="left")
    cycles = [c.to_dict() for c in extraction.cycles]
    events = session_contralateral_events(short_session.session, cycles,
                                          pitch_deg=extraction.pitch.pitch_deg)
    anth = anthropometry_from_stature(1.78, 68.4, "male")
    errors = []
    for c, ev in zip(cycles, events, strict=True):
        walk = truth_walk(short_session.truth, c["t_toe_off_s"], anth, k_afo_nm_per_deg=K_AFO)
        if walk is None:
            continue
        res = walk[1]
        true_pitch = left_shank_pitch_at(res, res["events_s"][3])
        assert ev.shank_pitch_deg is not None
        errors.append(ev.shank_pitch_deg - true_pitch)
        assert ev.to_dict()["shank_pitch_deg"] == ev.shank_pitch_deg
    assert len(errors) >= 3
    assert np.max(np.abs(errors)) < 1.0
    with pytest.raises(ValueError, match="samples"):
        session_contralateral_events(short_session.session, cycles, pitch_deg=np.zeros(3))
