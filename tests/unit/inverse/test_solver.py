"""The inverse solver on the real forward model: it recovers constraints the model itself
produced, is deterministic, reports impossible constraints instead of crashing, and maps the
seed's side numbering onto the model's."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.analysis.session import analyze_cycle, summarize_cycles
from app.model.anthropometry import anthropometry_from_stature
from app.model.cycle import simulate
from app.model.inverse import (
    LUMPED_NAMES,
    MODEL_BOX,
    CycleTargets,
    InverseOptions,
    ModelEvaluator,
    lumped_slots,
    seed_side_to_model,
    simulate_solution,
    solve_cycle,
)
from app.model.parameters import PRIOR_LUMPED_PARAMETERS, LumpedParameters, ModelOptions
from app.model.params_vector import parameter_vector
from tests.unit.inverse.ideal_imu import ideal_measurement

DATA = Path(__file__).parent / "data"
SUBJECT = {"stature_m": 1.78, "mass_kg": 68.4, "sex": "male"}
K_AFO = 3.4
TRUTH_PARAMS = PRIOR_LUMPED_PARAMETERS.to_dict()  # the inverse prior, what synth draws around


@pytest.fixture(scope="module")
def anthropometry():
    return anthropometry_from_stature(SUBJECT["stature_m"], SUBJECT["mass_kg"], SUBJECT["sex"])


@pytest.fixture(scope="module")
def truth(anthropometry):
    """A cycle the forward model walks (AFO left), and what an ideal IMU would measure."""
    init = json.loads((DATA / "walking_initial_state.json").read_text())
    result = simulate(
        anthropometry,
        LumpedParameters.from_dict(TRUTH_PARAMS),
        k_afo_nm_per_deg=K_AFO,
        afo_side="left",
        start_side="left",
        initial_state=init,
    )
    assert result.complete
    d = result.to_dict()
    m = ideal_measurement(anthropometry, d, TRUTH_PARAMS, k_afo_nm_per_deg=K_AFO, index=3)
    return {**m, "gait": d["gait"]}


def _warm(truth: dict, factor: float = 1.04) -> list[list[float]]:
    return [(truth["x"] * factor).tolist()]


def test_the_evaluator_reproduces_the_forward_pass_it_stands_for(anthropometry, truth) -> None:
    ev = ModelEvaluator(anthropometry, truth["targets"], k_afo_nm_per_deg=K_AFO, afo_side="left")
    out = ev(truth["x"][None, :])
    assert out.complete[0]
    measured = truth["targets"].measured()
    # swing/stance exactly; pitch at t1 and t2 as the 5 ms trajectory sampled them
    assert out.features[0, :2] == pytest.approx(measured[:2], abs=1e-9)
    assert out.features[0, 2] == pytest.approx(measured[2], abs=1.0)
    assert out.features[0, 4] == pytest.approx(measured[4], abs=0.5)
    assert out.energy_j[0] == pytest.approx(truth["gait"]["energy_j"], rel=1e-9)


def test_the_heel_strike_rate_is_the_mean_of_both_sides_of_the_impact_as_a_sampled_rate_reads_it(
    anthropometry, truth
) -> None:
    """The impact changes the shank rate at t1 instantly; a rate taken from samples (the
    central difference of a 1 ms pitch signal, as ``afogait synth`` records it and a gyro's
    filter smears it) reads the mean of the two sides there, not the post-impact value."""
    t = truth["targets"]
    ev = ModelEvaluator(anthropometry, t, k_afo_nm_per_deg=K_AFO, afo_side="left")
    assert ev.hs_rate_mode == "mean"
    _, hs, _ = ev.raw(truth["x"][None, :])
    pre, post = np.degrees(hs[0, 1]), np.degrees(hs[0, 3])
    out = ev(truth["x"][None, :])
    assert out.features[0, 3] == pytest.approx(0.5 * (pre + post), abs=1e-9)
    assert post == pytest.approx(truth["post_rate_t1"], abs=0.5)  # the trajectory's after side
    res = simulate(anthropometry, LumpedParameters.from_dict(TRUTH_PARAMS), k_afo_nm_per_deg=K_AFO,
                   afo_side="left", start_side="left",
                   initial_state=json.loads((DATA / "walking_initial_state.json").read_text()),
                   output_dt_s=0.001).to_dict()
    t1 = res["events_s"][1]
    tt = np.asarray(res["trajectory"]["t_s"])
    th = np.asarray(res["trajectory"]["theta_deg"])
    sampled = np.interp(t1, tt, np.gradient(th[:, 1] - th[:, 0], tt))
    assert abs(post - pre) > 5.0  # the impact does change the rate on this cycle
    assert abs(sampled - 0.5 * (pre + post)) < 0.25 * abs(post - pre)


def test_lumped_slots_equal_the_models_parameter_vector(anthropometry) -> None:
    rng = np.random.default_rng(4)
    for side in ("left", "right"):
        base, slots, scale = lumped_slots(
            anthropometry, k_afo_nm_per_deg=K_AFO, afo_side=side, model_options=ModelOptions()
        )
        values = rng.uniform(1.0, 30.0, len(LUMPED_NAMES))
        fast = base.copy()
        fast[slots] = values * scale
        seed = dict(zip(LUMPED_NAMES, values.tolist(), strict=True))
        reference = parameter_vector(
            anthropometry,
            LumpedParameters.from_dict(seed_side_to_model(seed, side)),
            k_afo_nm_per_deg=K_AFO,
            afo_side=side,
            options=ModelOptions(),
        )
        assert np.array_equal(fast, reference)


def test_the_default_box_holds_the_walking_state_and_the_models_defaults(truth) -> None:
    from app.model.parameters import LUMPED_RANGE

    assert MODEL_BOX.contains(truth["x"])
    lumped_lo, lumped_hi = MODEL_BOX.lower_array[4:], MODEL_BOX.upper_array[4:]
    assert lumped_lo.min() >= LUMPED_RANGE[0] and lumped_hi.max() <= LUMPED_RANGE[1]


def test_seed_side_1_is_the_afo_side() -> None:
    seed = {"k_113": 26.0, "k_213": 14.0, "r_132": 1.7, "r_232": 1.8}
    assert seed_side_to_model(seed, "left") == seed
    assert seed_side_to_model(seed, "right") == {
        "k_213": 26.0,
        "k_113": 14.0,
        "r_232": 1.7,
        "r_132": 1.8,
    }


def test_a_cycle_the_model_walked_is_solved_within_every_tolerance(anthropometry, truth) -> None:
    sol = solve_cycle(
        truth["targets"],
        anthropometry,
        k_afo_nm_per_deg=K_AFO,
        afo_side="left",
        warm_start=_warm(truth),
    )
    assert sol.feasible, sol.message
    assert np.all(np.abs(sol.residuals) <= sol.tolerances)
    # the forward pass of the solution is the cycle the residuals describe
    sim = simulate_solution(sol, anthropometry, k_afo_nm_per_deg=K_AFO, afo_side="left")
    assert sim is not None and sim.complete
    swing = sim.gait["swing_time_left_s"]
    assert swing == pytest.approx(truth["targets"].swing_time_s, abs=0.005)
    assert sim.initial_state.theta_deg[1] - sim.initial_state.theta_deg[0] == pytest.approx(
        truth["targets"].shank_pitch_deg[0]
    )  # Eq. 3-7 at t0 holds by construction


def test_the_same_seed_gives_the_same_answer(anthropometry, truth) -> None:
    options = InverseOptions(n_global=16, n_neighbourhood=8)
    runs = [
        solve_cycle(
            truth["targets"],
            anthropometry,
            k_afo_nm_per_deg=K_AFO,
            afo_side="left",
            seed=7,
            warm_start=_warm(truth, 1.1),
            options=options,
        )
        for _ in range(2)
    ]
    assert np.array_equal(runs[0].variables, runs[1].variables)
    assert np.array_equal(runs[0].residuals, runs[1].residuals, equal_nan=True)
    assert runs[0].n_evaluations == runs[1].n_evaluations


def test_impossible_constraints_are_reported_not_raised(anthropometry, truth) -> None:
    t = truth["targets"]
    impossible = CycleTargets(
        swing_time_s=2.5,  # a 2.5 s swing with the same pitch: nothing in the box walks it
        stance_time_s=t.stance_time_s,
        shank_pitch_deg=t.shank_pitch_deg,
        shank_pitch_rate_deg_s=t.shank_pitch_rate_deg_s,
        index=9,
    )
    options = InverseOptions(n_global=16, n_neighbourhood=8, max_evaluations=120)
    sol = solve_cycle(
        impossible,
        anthropometry,
        k_afo_nm_per_deg=K_AFO,
        afo_side="left",
        warm_start=_warm(truth),
        options=options,
    )
    assert not sol.feasible
    assert "swing_time_s" in sol.message or "no candidate" in sol.message
    entry = analyze_cycle(
        impossible.to_dict(),
        subject=SUBJECT,
        k_afo_nm_per_deg=K_AFO,
        afo_side="left",
        warm_start=_warm(truth),
        options=options,
        include_trajectory=False,
    )
    assert entry["feasible"] is False and entry["status"] == "infeasible"
    assert entry["index"] == 9
    json.dumps(entry, allow_nan=False)  # reportable as it is
    summary = summarize_cycles([entry])
    assert summary["n_excluded"] == 1 and summary["excluded_indices"] == [9]


def test_an_analyze_entry_has_the_documented_shape(truth) -> None:
    entry = analyze_cycle(
        truth["targets"].to_dict(),
        subject=SUBJECT,
        k_afo_nm_per_deg=K_AFO,
        afo_side="left",
        warm_start=_warm(truth),
    )
    assert entry["feasible"] is True
    assert set(entry) >= {
        "index",
        "initial_conditions",
        "lumped_parameters",
        "gait",
        "constraint_residuals",
        "feasible",
        "trajectory",
    }
    assert set(entry["lumped_parameters"]) == set(LUMPED_NAMES)
    assert len(entry["initial_conditions"]["theta_deg"]) == 6
    assert entry["gait"]["swing_time_left_s"] == pytest.approx(
        truth["targets"].swing_time_s, abs=0.005
    )
    assert len(entry["trajectory"]["t_s"]) == len(entry["trajectory"]["theta_deg"])
    json.dumps(entry, allow_nan=False)
