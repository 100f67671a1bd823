"""Periodic-state search: the fast method is never worse than the grid reference."""

import numpy as np
import pytest

from app.model.parameters import DEFAULT_LUMPED_PARAMETERS
from app.model.params_vector import parameter_vector
from app.model.search import (
    FAST_COARSE_STATES,
    SENSITIVITY_GRID,
    SIMULATION_GRID,
    batch_errors,
    fast_search,
    grid_search,
    grid_states,
    grid_values,
)


def test_table_2_5_grids_have_the_seed_sizes() -> None:
    assert len(grid_states(SENSITIVITY_GRID)) == 6480
    n = np.prod([len(v) for v in grid_values(SIMULATION_GRID)])
    assert n == 527_280


@pytest.mark.parametrize(("k_afo", "afo_side"), [(0.0, "none"), (3.4, "left")])
def test_fast_search_is_never_worse_than_the_grid_on_the_same_problem(pilot, k_afo,
                                                                       afo_side) -> None:
    """The pilot, default lumped parameters, against the seed's Table 2-5 sensitivity grid
    (6,480 states) at 0 and 3.4 N m/deg: the fast search with a small refinement budget finds
    an E no larger than the grid's minimum, and its refinement is what gets it there (its coarse
    batch alone does not reach the grid's minimum on these problems, so the comparison is not
    won by the coarse batch; the refined E is below the coarse E). Deterministic."""
    kw = dict(k_afo_nm_per_deg=k_afo, afo_side=afo_side)
    grid = grid_search(pilot, DEFAULT_LUMPED_PARAMETERS, grid=SENSITIVITY_GRID, **kw)
    coarse = fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, max_evaluations=0, **kw)
    fast = fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, max_evaluations=300, **kw)
    assert grid.evaluations == len(grid_states(SENSITIVITY_GRID))
    assert np.isfinite(grid.global_error) and grid.details["complete_cycles"] > 0
    # the problem is a real competition: the coarse stage alone is worse than the grid
    assert coarse.evaluations == len(FAST_COARSE_STATES)
    assert coarse.global_error > grid.global_error, (
        "the coarse batch alone already beats the grid: this problem no longer tests the "
        "refinement")
    assert fast.evaluations > coarse.evaluations
    assert fast.global_error <= grid.global_error
    assert fast.global_error < coarse.global_error
    again = fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, max_evaluations=300, **kw)
    assert again.global_error == fast.global_error  # deterministic
    assert np.array_equal(again.reduced, fast.reduced)


def test_the_kernel_dispatch_paths_give_bit_identical_results(pilot) -> None:
    """A batch on the calling thread, shared out by threads and in the parallel region: the
    same results bit for bit (run_batch picks the path by batch size only)."""
    from app.model import kernel as K  # noqa: N812
    from app.model.parameters import ModelOptions
    from app.model.params_vector import parameter_vector
    from app.model.state import chapter2_arrays

    P = parameter_vector(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=0.0, afo_side="none",
                         options=ModelOptions())
    states = grid_states(SENSITIVITY_GRID)[::97]
    TH, THD, ok = chapter2_arrays(pilot, *states.T, start_side="right")
    TH, THD = np.ascontiguousarray(TH[ok]), np.ascontiguousarray(THD[ok])
    out = {}
    for name, run in (("serial", K._run_serial), ("parallel", K._run_parallel),
                      ("shared", lambda *a: K._run_shared(*a, 2))):
        out[name] = np.zeros((len(TH), K.NRES))
        run(P, TH, THD, 1, out[name])
    assert np.sum(out["serial"][:, K.R_STATUS] == 1.0) > 0
    for name in ("parallel", "shared"):
        assert np.array_equal(out[name], out["serial"], equal_nan=True), name
    # a helper that took the first two states and was never scheduled: the calling thread
    # runs them itself after a short wait
    res = np.zeros((len(TH), K.NRES))
    batch = K._SharedBatch(P, TH, THD, 1, res)
    next(batch.taken), next(batch.taken)
    batch.finish()
    assert batch.is_done.all()
    assert np.array_equal(res, out["serial"], equal_nan=True)


def test_fast_search_ignores_and_keeps_numpy_global_generator(pilot) -> None:
    """The CMA-ES starts sample from generators of their own: the result does not depend on
    numpy's global generator, and the search leaves it where it was."""
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    a = fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, max_evaluations=96)
    assert np.array_equal(np.random.get_state()[1], before)
    np.random.seed(7)
    b = fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, max_evaluations=96)
    assert a.global_error == b.global_error and np.array_equal(a.reduced, b.reduced)


def test_the_seed_continuity_model_walks_periodically_without_an_afo(pilot) -> None:
    """Pilot, default lumped parameters, no AFO, ModelOptions.seed_continuity(): the fast
    search finds a periodic gait (E <= 3) with a plausible step and swing, and the forward pass
    from the state it reports gives the same E."""
    from app.model.cycle import simulate
    from app.model.parameters import ModelOptions

    options = ModelOptions.seed_continuity()
    found = fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, options=options)
    assert found.periodic and found.global_error <= 3.0
    r = simulate(pilot, DEFAULT_LUMPED_PARAMETERS, initial_state=found.initial_state,
                 options=options)
    assert r.complete and r.global_error <= 3.0
    for side in ("left", "right"):
        assert 0.20 <= r.gait[f"step_length_{side}_m"] / pilot.stature_m <= 0.45
        assert 0.25 <= r.gait[f"swing_time_{side}_s"] <= 0.55


def test_a_periodic_gait_with_an_afo_is_found_for_a_smaller_body() -> None:
    """The fast search (foot-pitch coordinates) finds a periodic gait with a 3.4 N m/deg AFO
    on the left for a 1.62 m, 56 kg female (Table 2-1-style ratios), and the forward pass from
    its state reproduces it. Plausible swings and AFO-side step; the unimpaired step is 0.54 of
    stature (0.88 m), the strong AFO asymmetry of the defaults (docs/model.md 4)."""
    from app.model.anthropometry import anthropometry_from_stature
    from app.model.cycle import simulate

    a = anthropometry_from_stature(1.62, 56.0, "female")
    found = fast_search(a, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=3.4, afo_side="left")
    assert found.periodic and found.global_error <= 3.0
    r = simulate(a, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=3.4, afo_side="left",
                 initial_state=found.initial_state)
    assert r.complete and r.global_error <= 3.0
    assert 0.20 <= r.gait["step_length_left_m"] / a.stature_m <= 0.45
    assert 0.45 < r.gait["step_length_right_m"] / a.stature_m < 0.60
    for side in ("left", "right"):
        assert 0.25 <= r.gait[f"swing_time_{side}_s"] <= 0.55


@pytest.mark.parametrize("k_afo", [0.0, 3.4, 6.9])
def test_the_defaults_walk_the_pilot_at_every_table_2_7_condition(pilot, k_afo) -> None:
    """Pilot, the default lumped parameters (Table 2-2 except k_i12 = 200, k_i13 = 24), AFO
    on the left, cycle from the right toe-off (Table 2-7): the default fast search finds a
    periodic gait (E <= 3; the seed: 1.2, 2.6, 2.6) that the forward pass from its state
    reproduces, with steps of 0.20-0.45 of stature and swings of 0.25-0.55 s on both sides."""
    from app.model.cycle import simulate
    P = DEFAULT_LUMPED_PARAMETERS

    side = "left" if k_afo else "none"
    found = fast_search(pilot, P, k_afo_nm_per_deg=k_afo, afo_side=side)
    assert found.periodic and found.global_error <= 3.0
    r = simulate(pilot, P, k_afo_nm_per_deg=k_afo, afo_side=side,
                 initial_state=found.initial_state)
    # the same E to float round-off of the state's degrees (the forward pass recomputes the
    # dependent angles from the geometry; near an event E moves ~1e-8 with them)
    assert r.complete and r.global_error == pytest.approx(found.global_error, rel=1e-6)
    for leg in ("left", "right"):
        assert 0.20 <= r.gait[f"step_length_{leg}_m"] / pilot.stature_m <= 0.45
        assert 0.25 <= r.gait[f"swing_time_{leg}_s"] <= 0.55


def test_the_defaults_have_the_seeds_afo_trend(pilot) -> None:
    """Table 2-7's trend: at 6.9 N m/deg the AFO-side (left) step is longer and its swing
    shorter than at 3.4 N m/deg (default lumped parameters, default search)."""
    from app.model.cycle import simulate
    P = DEFAULT_LUMPED_PARAMETERS

    gait = {}
    for k in (3.4, 6.9):
        found = fast_search(pilot, P, k_afo_nm_per_deg=k, afo_side="left")
        gait[k] = simulate(pilot, P, k_afo_nm_per_deg=k, afo_side="left",
                           initial_state=found.initial_state).gait
    assert gait[6.9]["step_length_left_m"] > gait[3.4]["step_length_left_m"]
    assert gait[6.9]["swing_time_left_s"] < gait[3.4]["swing_time_left_s"]


@pytest.mark.parametrize("body", [(1.70, 65.0, "female"), (1.78, 68.4, "male"),
                                  (1.763, 86.4, "male")])
def test_the_all_conditions_calibration_walks_other_bodies_without_an_afo(body) -> None:
    """Not the pilot's alone: the calibrated numbers as they are, with the model's constants
    as given (``constants_scaling="none"``, the default until 2026-12-24), walk three bodies
    built from the Table 2-1-style ratios (a 1.70 m 65 kg female, the pilot's stature and mass,
    the 50th-percentile male) periodically without an AFO with plausible steps and swings
    (docs/model.md 4 lists where they do not)."""
    from app.model.anthropometry import anthropometry_from_stature
    from app.model.cycle import simulate
    from app.model.parameters import ModelOptions

    P = DEFAULT_LUMPED_PARAMETERS
    unscaled = ModelOptions(constants_scaling="none")
    a = anthropometry_from_stature(*body)
    found = fast_search(a, P, options=unscaled)
    assert found.periodic and found.global_error <= 3.0
    r = simulate(a, P, initial_state=found.initial_state, options=unscaled)
    assert r.complete
    for side in ("left", "right"):
        assert 0.20 <= r.gait[f"step_length_{side}_m"] / a.stature_m <= 0.45
        assert 0.25 <= r.gait[f"swing_time_{side}_s"] <= 0.55


BODIES_CHILD_TO_HEAVY = [(1.10, 20.0, "male"), (1.25, 25.0, "female"), (1.40, 33.0, "male"),
                         (1.55, 48.0, "female"), (1.62, 56.0, "female"), (1.70, 65.0, "female"),
                         (1.78, 68.4, "male"), (1.763, 86.4, "male"), (1.70, 100.0, "male"),
                         (1.90, 95.0, "male")]
"""Ten bodies from the Table 2-1-style ratios, a 20 kg child to a 100 kg man."""


def test_the_shipped_defaults_walk_most_bodies_from_a_child_to_a_heavy_man() -> None:
    """With what ``simulate`` uses for a body when given nothing else (the lumped parameters and
    the model's constants scaled to it by dynamic similarity, the default fast search), at
    least 7 of the 10 bodies walk periodically (E <= 3) and plausibly without an AFO, the two
    smallest children among them; with the constants as given neither child finds a complete
    periodic gait (docs/model.md 4, "The model's own constants scaled too": measured 7 of 10
    either way, the children walking only with the constants scaled)."""
    from app.model.anthropometry import anthropometry_from_stature
    from app.model.cycle import simulate
    from app.model.parameters import ModelOptions, default_lumped_parameters

    def walks(body: tuple, options: ModelOptions) -> bool:
        a = anthropometry_from_stature(*body)
        P = default_lumped_parameters(a)
        found = fast_search(a, P, options=options)
        if not found.global_error <= 3.0:
            return False
        r = simulate(a, P, initial_state=found.initial_state, options=options)
        return r.complete and all(
            0.20 <= r.gait[f"step_length_{s}_m"] / a.stature_m <= 0.45
            and 0.25 <= r.gait[f"swing_time_{s}_s"] <= 0.55 for s in ("left", "right"))

    walking = [body for body in BODIES_CHILD_TO_HEAVY if walks(body, ModelOptions())]
    assert len(walking) >= 7, walking
    assert set(BODIES_CHILD_TO_HEAVY[:2]) <= set(walking)
    unscaled = ModelOptions(constants_scaling="none")
    assert not any(walks(body, unscaled) for body in BODIES_CHILD_TO_HEAVY[:2])


def test_a_plausibility_weighted_search_prefers_a_plausible_gait_to_a_shuffle() -> None:
    """Pilot x1.10 (measured links scaled) with its shipped defaults (the lumped parameters
    and the model's constants scaled to it; x1.06 with the pilot's numbers and constants until
    2026-12-24, x0.92 before the continuity map measured the hip in leg lengths), 3.4 N m/deg
    on the left, cycle from the left toe-off: ranked by E alone the search's best state is an
    AFO-side shuffle (step under 0.20 of stature, swing under 0.25 s); ranked by E + penalty it
    is a gait inside both plausibility bands (to 1e-5 s), and the result reports its E, not the
    ranking value (docs/model.md 4)."""
    from app.model.anthropometry import Anthropometry
    from app.model.cycle import run_forward
    from app.model.parameters import ModelOptions, default_lumped_parameters
    from app.model.search import plausibility_penalty
    from tests.pilot_bodies import scaled_pilot

    a = Anthropometry.from_dict(scaled_pilot(1.10))
    P = default_lumped_parameters(a)
    kw = dict(k_afo_nm_per_deg=3.4, afo_side="left", start_side="left")
    plain = fast_search(a, P, **kw)
    weighted = fast_search(a, P, plausibility_weight=1.0, **kw)
    gaits = [run_forward(a, P, r.initial_state, k_afo_nm_per_deg=3.4, afo_side="left",
                         options=ModelOptions()) for r in (plain, weighted)]
    assert gaits[0].gait["swing_time_left_s"] < 0.25  # the shuffle
    assert gaits[0].gait["step_length_left_m"] / a.stature_m < 0.20
    for side in ("left", "right"):
        assert 0.20 <= gaits[1].gait[f"step_length_{side}_m"] / a.stature_m <= 0.45
        # the weighted search stops at the band's edge (the AFO swing 0.5500005 s here,
        # penalty 5e-5): inside it to 1e-5 s
        assert 0.25 - 1e-5 <= gaits[1].gait[f"swing_time_{side}_s"] <= 0.55 + 1e-5
    assert weighted.global_error == pytest.approx(gaits[1].global_error, abs=1e-9)
    assert weighted.details["plausibility_penalty"] < 1e-3
    assert "plausibility_penalty" not in plain.details
    _, res, _, _ = batch_errors(
        parameter_vector(a, P, k_afo_nm_per_deg=3.4, afo_side="left", options=ModelOptions()),
        a, plain.reduced[None, :], "left")
    assert plausibility_penalty(res, a.stature_m)[0] > 0.0


def test_the_two_step_search_reports_e_at_the_models_step(pilot) -> None:
    """The fast search explores at twice the model's step, but the E it reports is the forward
    pass's at the model's own step (2 ms), not the coarse one (which differs)."""
    from dataclasses import replace

    from app.model.parameters import ModelOptions
    from app.model.search import FAST_COARSE_DT_FACTOR

    found = fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, max_evaluations=160)
    options = ModelOptions()
    coarse_options = replace(options, dt_s=options.dt_s * FAST_COARSE_DT_FACTOR)
    at = {}
    for name, o in (("model", options), ("coarse", coarse_options)):
        P = parameter_vector(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=0.0,
                             afo_side="none", options=o)
        at[name] = float(batch_errors(P, pilot, found.reduced[None, :], "right")[0][0])
    assert np.isfinite(found.global_error)
    assert found.global_error == at["model"]
    assert at["coarse"] != at["model"]


def test_a_two_step_search_without_a_periodic_gait_is_never_worse_than_the_one_step() -> None:
    """Where the two-step search finds no periodic gait, the search at the model's step alone
    runs too and the better of the two is the answer: never worse than the one-step search
    (a 1.25 m girl without an AFO, where the two-step search alone gives E 9.9 and the
    one-step 3.9), with the evaluations of both counted."""
    from app.model.anthropometry import anthropometry_from_stature

    girl = anthropometry_from_stature(1.25, 25.0, "female")
    both = fast_search(girl, DEFAULT_LUMPED_PARAMETERS)
    one_step = fast_search(girl, DEFAULT_LUMPED_PARAMETERS, coarse_share=0.0)
    assert not one_step.periodic  # the problem needs the fallback
    assert both.global_error <= one_step.global_error
    assert both.details["searched_at_model_step_only"] is (
        both.global_error == one_step.global_error)
    assert both.evaluations > one_step.evaluations


@pytest.mark.parametrize("share", [-0.1, 1.5, float("nan")])
def test_the_coarse_share_is_checked(pilot, share) -> None:
    from app.errors import InputError

    with pytest.raises(InputError) as err:
        fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, coarse_share=share)
    assert err.value.problems[0].field == "coarse_share"
    assert "outside [0, 1]" in str(err.value)


def test_the_search_progress_never_goes_back(pilot) -> None:
    """One progress callback for the CLI bar and the worker's job: its fractions rise from the
    coarse batch to 1, through the fallback to the one-step search too (the 1.25 m girl)."""
    from app.model.anthropometry import anthropometry_from_stature

    for body, kw in ((pilot, {"max_evaluations": 160}),
                     (anthropometry_from_stature(1.25, 25.0, "female"), {})):
        seen: list[tuple[float, str]] = []
        found = fast_search(body, DEFAULT_LUMPED_PARAMETERS,
                            progress=lambda f, stage, seen=seen: seen.append((f, stage)), **kw)
        fractions = [f for f, _ in seen]
        assert fractions == sorted(fractions) and fractions[-1] == 1.0
        assert all(0.0 <= f <= 1.0 for f in fractions)
        fell_back = found.details.get("searched_at_model_step_only") is not None
        assert any(stage.endswith("one-step") for _, stage in seen) is fell_back


def test_a_budget_too_small_for_a_generation_per_start_searches_at_the_models_step(
        pilot) -> None:
    """Two starts sharing 20 evaluations get no CMA-ES generation each: the search is the
    coarse batch at the model's step, the same as the one-step search, with no fallback."""
    small = fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, n_starts=2, max_evaluations=20)
    one_step = fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, n_starts=2, max_evaluations=20,
                           coarse_share=0.0)
    assert small.global_error == one_step.global_error
    assert np.array_equal(small.reduced, one_step.reduced)
    assert small.evaluations == one_step.evaluations == len(FAST_COARSE_STATES)
    assert "searched_at_model_step_only" not in small.details
