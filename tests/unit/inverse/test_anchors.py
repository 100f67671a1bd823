"""The session's anchors: the median cycle's solution first, then one per stance-time group,
also when the median cycle's own solution is not feasible (the groups are still tried); a
median anchor the default parameters' search cannot make feasible is searched again from the
model's own periodic gait."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import app.model.inverse as inverse
from app.analysis import session
from app.model.parameters import ModelOptions

SUBJECT = {"stature_m": 1.78, "mass_kg": 68.4, "sex": "male"}


def _cycles(n: int) -> list[dict]:
    return [
        {
            "index": i,
            "swing_time_s": 0.45,
            "stance_time_s": 0.8 + 0.02 * i,
            "shank_pitch_deg": [45.0, -20.0, 45.0],
            "shank_pitch_rate_deg_s": [150.0, 40.0, 150.0],
        }
        for i in range(n)
    ]


@pytest.mark.parametrize("median_feasible", [True, False])
def test_group_anchors_are_made_whether_or_not_the_median_anchor_is_feasible(
    monkeypatch: pytest.MonkeyPatch, median_feasible: bool
) -> None:
    calls: list[float] = []

    def fake_solve(evaluator, targets, *, seed, warm_start, options):
        calls.append(targets.stance_time_s)
        on_median = len(calls) == 1  # the median cycle's search (no wide retry by default)
        feasible = median_feasible if on_median else True
        return SimpleNamespace(complete=True, feasible=feasible,
                               violation=0.0 if feasible else 5.0,
                               tag="median" if on_median else f"group{len(calls) - 1}")

    def fake_warm(solution, evaluator, *, options):
        return SimpleNamespace(to_dict=lambda: {"tag": solution.tag})

    monkeypatch.setattr(inverse, "solve_cycle_with", fake_solve)
    monkeypatch.setattr(inverse, "warm_start_at", fake_warm)
    monkeypatch.setattr(inverse, "periodic_prior_vector", lambda *a, **k: None)
    anchors = session.solve_anchor(_cycles(16), subject=SUBJECT, k_afo_nm_per_deg=3.4,
                                   afo_side="left",
                                   options=inverse.InverseOptions(anchor_seed_retries=0))
    assert [a["tag"] for a in anchors] == ["median", "group1", "group2", "group3", "group4"]
    groups = calls[1:]
    assert len(groups) == 4 and groups == sorted(groups)  # shortest stance first


def test_no_anchor_when_the_median_cycle_does_not_complete(monkeypatch) -> None:
    monkeypatch.setattr(inverse, "solve_cycle_with",
                        lambda *a, **k: SimpleNamespace(complete=False, feasible=False,
                                                        violation=np.inf))
    monkeypatch.setattr(inverse, "periodic_prior_vector", lambda *a, **k: None)
    assert session.solve_anchor(_cycles(8), subject=SUBJECT, k_afo_nm_per_deg=3.4,
                                afo_side="left") == []


# The median cycle of a 1.90 m, 95 kg male's synthetic session at 3.4 N m/deg (AFO left; ideal
# constraints of ``scripts/make_inverse_figures.py``, condition 7), synthesised by the model
# with its constants, prior and box as given (``constants_scaling="none"``, the default until
# 2026-12-24), the model the test solves it with. From the default parameters alone the anchor
# search ends 0.18 s off in swing time. (Under the body-scaled default this cycle gets no
# feasible anchor from either start: violation 2.6 from the prior; docs/inverse.md.)
TALL_SUBJECT = {"stature_m": 1.90, "mass_kg": 95.0, "sex": "male"}
TALL_MEDIAN_CYCLE = {
    "index": 0, "swing_time_s": 0.5087, "stance_time_s": 1.8050,
    "shank_pitch_deg": [49.1967, -23.8474, 49.1967],
    "shank_pitch_rate_deg_s": [145.04, 30.47, 145.46],
    "double_stance_2_s": 0.6072, "shank_pitch_contralateral_hs_deg": 23.939,
}
UNSCALED = ModelOptions(constants_scaling="none")


def test_an_anchor_the_prior_misses_is_found_from_the_models_periodic_gait() -> None:
    targets = inverse.CycleTargets.from_mapping(TALL_MEDIAN_CYCLE)
    anthropometry = session.subject_anthropometry(TALL_SUBJECT)
    evaluator = inverse.ModelEvaluator(anthropometry, targets, k_afo_nm_per_deg=3.4,
                                       afo_side="left", model_options=UNSCALED)
    from_prior = inverse.solve_cycle_with(
        evaluator, targets, seed=0, warm_start=[inverse.prior_vector(anthropometry, UNSCALED)],
        options=inverse.anchor_options())
    assert not from_prior.feasible, "the prior alone now succeeds: pick a case it misses"

    anchors = session.solve_anchor([TALL_MEDIAN_CYCLE], subject=TALL_SUBJECT,
                                   k_afo_nm_per_deg=3.4, afo_side="left",
                                   model_options=UNSCALED)
    assert anchors
    features = np.asarray(anchors[0]["features"])
    tolerances = inverse.InverseOptions().tolerances(len(targets.measured()))
    assert np.all(np.abs(features - targets.measured()) <= tolerances), (
        features - targets.measured())


def _solution(bands: list[float], *, complete: bool = True) -> inverse.InverseSolution:
    """A solution whose residuals sit at ``bands`` tolerance bands (NaN: not reached)."""
    tol = np.array([0.01, 0.01, 1.0, 10.0, 1.0, 10.0])
    res = np.array(bands) * tol
    return inverse.InverseSolution(
        targets=inverse.CycleTargets(0.45, 0.8, (45.0, -20.0, 45.0), (150.0, 40.0, 150.0)),
        variables=np.zeros(inverse.N_INITIAL + 10), feasible=bool(np.all(np.abs(bands) <= 1)),
        residuals=res, tolerances=tol, energy_j=None, complete=complete, n_evaluations=1,
        wall_time_s=0.0, stage="warm",
    )


def test_the_second_start_is_kept_by_the_solvers_own_violation_measure() -> None:
    """One measure of 'nearer feasible' everywhere: the sum of squared excess over the bands
    that the solver minimises (inverse.violation), not the worst residual."""
    feasible = _solution([0.5, -1.0, 0.0, 0.2, 0.0, 0.0])
    one_far = _solution([1.8, 0.0, 0.0, 0.0, 0.0, 0.0])  # excess 0.8^2 = 0.64
    two_near = _solution([1.5, -1.5, 0.0, 0.0, 0.0, 0.0])  # 2 x 0.5^2 = 0.5
    incomplete = _solution([np.nan] * 6, complete=False)
    assert feasible.violation == 0.0
    assert one_far.violation == pytest.approx(0.64)
    assert two_near.violation == pytest.approx(0.5)
    assert incomplete.violation == np.inf
    assert session._closer_to_feasible(feasible, two_near)
    assert session._closer_to_feasible(two_near, one_far)  # the worst residual would say no
    assert session._closer_to_feasible(one_far, incomplete)
    assert not session._closer_to_feasible(incomplete, one_far)
    assert not session._closer_to_feasible(feasible, feasible)


@pytest.mark.parametrize("retry", [True, False])
def test_an_anchor_both_starts_miss_is_searched_once_more_with_a_wider_batch(
    monkeypatch, retry: bool
) -> None:
    """With InverseOptions.wide_anchor_retry, prior and periodic gait both infeasible: a third
    search from both, with inverse.wide_anchor_options (four times the candidates), and its
    result is kept when it is nearer feasible. Without it (the default) no third search."""
    seen: list[tuple[int, int]] = []

    def fake_solve(evaluator, targets, *, seed, warm_start, options):
        seen.append((len(warm_start), options.n_neighbourhood))
        wide = options.n_neighbourhood >= 1024
        return SimpleNamespace(complete=True, feasible=wide, violation=0.0 if wide else 9.0,
                               tag="wide" if wide else "narrow")

    monkeypatch.setattr(inverse, "solve_cycle_with", fake_solve)
    monkeypatch.setattr(inverse, "warm_start_at",
                        lambda solution, evaluator, *, options: SimpleNamespace(
                            to_dict=lambda: {"tag": solution.tag}))
    monkeypatch.setattr(inverse, "periodic_prior_vector", lambda a, **k: inverse.prior_vector(a))
    anchors = session.solve_anchor(_cycles(3), subject=SUBJECT, k_afo_nm_per_deg=3.4,
                                   afo_side="left",
                                   options=inverse.InverseOptions(wide_anchor_retry=retry,
                                                                  anchor_seed_retries=0))
    if not retry:
        assert anchors[0]["tag"] == "narrow" and seen == [(1, 256), (1, 256)]
        return
    assert anchors[0]["tag"] == "wide"
    assert seen[:3] == [(1, 256), (1, 256), (2, 1024)]  # prior, periodic, then both, wider
    assert inverse.wide_anchor_options().n_local_starts == 8


@pytest.mark.parametrize("feasible_seed", [None, 1, 2, 3])
def test_an_anchor_both_starts_miss_is_searched_again_with_the_next_seeds(
    monkeypatch, feasible_seed: int | None
) -> None:
    """Prior and periodic gait both infeasible at the session's seed: the same two searches
    with the next ``anchor_seed_retries`` (2) seeds' candidate batches, stopping at the first
    feasible one; otherwise the nearest to feasible is kept (measured on a no-AFO session:
    seeds 1 and 2 left its median anchor 2 000 and 45 bands off, 4 and 5 of 34 cycles
    feasible against 33 at seed 0)."""
    seen: list[tuple[int, str]] = []

    prior = inverse.prior_vector(session.subject_anthropometry(SUBJECT))

    def fake_solve(evaluator, targets, *, seed, warm_start, options):
        start = "prior" if warm_start[0] == prior else "periodic"
        seen.append((seed, start))
        ok = seed == feasible_seed and start == "periodic"
        far = 9.0 - seed - (0.5 if start == "periodic" else 0.0)
        return SimpleNamespace(complete=True, feasible=ok, violation=0.0 if ok else far,
                               tag=f"{seed}/{start}")

    periodic = [v + 1.0 for v in prior]
    monkeypatch.setattr(inverse, "solve_cycle_with", fake_solve)
    monkeypatch.setattr(inverse, "warm_start_at",
                        lambda solution, evaluator, *, options: SimpleNamespace(
                            to_dict=lambda: {"tag": solution.tag}))
    monkeypatch.setattr(inverse, "periodic_prior_vector", lambda *a, **k: periodic)
    anchors = session.solve_anchor(_cycles(3), subject=SUBJECT, k_afo_nm_per_deg=3.4,
                                   afo_side="left", seed=1)
    every = [(1, "prior"), (1, "periodic"), (2, "prior"), (2, "periodic"), (3, "prior"),
             (3, "periodic")]
    if feasible_seed is None:  # none feasible: all six, the least violation kept (seed 3)
        assert seen == every and anchors[0]["tag"] == "3/periodic"
    else:
        stop = every.index((feasible_seed, "periodic")) + 1
        assert seen == every[:stop] and anchors[0]["tag"] == f"{feasible_seed}/periodic"
    with pytest.raises(inverse.InputError):
        inverse.InverseOptions(anchor_seed_retries=-1)


# The median cycle of the 1.78 m, 68.4 kg male's synthetic session at 6.9 N m/deg (AFO left)
# as the IMU pipeline measures it (``scripts/make_inverse_figures.py``, condition 2, seed 0,
# the shipped body-scaled model): the IMU's toe-offs are late (its t0 rate reads 115 deg/s
# where the model cycles' median is 130), and the nine constraints stay 12.7 bands off from
# the prior; without the ninth the eight are met from the prior.
LATE_TOE_OFF_MEDIAN_CYCLE = {
    "index": -1, "swing_time_s": 0.5557, "stance_time_s": 1.1349,
    "shank_pitch_deg": [38.951, -29.963, 38.937],
    "shank_pitch_rate_deg_s": [115.29, 9.37, 115.29],
    "double_stance_2_s": 0.2268073888541009,
    "shank_pitch_contralateral_hs_deg": 31.022088984528903,
    "shank_pitch_mid_support_deg": -4.894308717872259,
}


def test_an_anchor_no_start_reaches_is_continued_from_its_relaxed_problems_solution() -> None:
    """The last resort of solve_anchor: the full problem's relaxations in turn, the first
    feasible one continued back to all nine constraints from its own point; the result is the
    full problem's solution (all nine residuals) and much nearer feasible than any start got."""
    targets = inverse.CycleTargets.from_mapping(LATE_TOE_OFF_MEDIAN_CYCLE)
    assert len(targets.residual_names) == 9
    anthropometry = session.subject_anthropometry(SUBJECT)
    evaluator = inverse.ModelEvaluator(anthropometry, targets, k_afo_nm_per_deg=6.9,
                                       afo_side="left")
    prior = inverse.prior_vector(anthropometry)
    opts = inverse.anchor_options()
    from_prior = inverse.solve_cycle_with(evaluator, targets, seed=0, warm_start=[prior],
                                          options=opts)
    assert not from_prior.feasible and from_prior.violation > 5.0, (
        "the prior alone now gets near: pick a case it misses", from_prior.violation)

    continued = session._anchor_through_relaxations(
        from_prior, evaluator, targets, [prior], anthropometry=anthropometry,
        k_afo_nm_per_deg=6.9, afo_side="left", seed=0, options=opts,
        cycle_options=inverse.InverseOptions(), model_options=None)
    assert continued.targets == targets and len(continued.residuals) == 9
    assert continued.violation < 1.0 < from_prior.violation
    # no constraint more than half a band outside its band (measured: at most 1.36 bands,
    # the ninth; from the prior the worst was 3.5, the contralateral pitch)
    bands = np.abs(continued.residuals) / continued.tolerances
    assert np.all(bands <= 1.5), bands


def test_relaxations_are_the_last_resort_and_leave_the_anchor_alone_when_none_is_feasible(
    monkeypatch,
) -> None:
    """Tried only after every start (and seed) ended infeasible on all the constraints; when no
    relaxation is feasible either, the nearest full-problem point is kept."""
    seen: list[int] = []

    def fake_solve(evaluator, targets, *, seed, warm_start, options):
        seen.append(len(targets.residual_names))
        return SimpleNamespace(complete=True, feasible=False, violation=9.0 - len(seen) * 0.1,
                               tag=f"{len(targets.residual_names)}/{len(seen)}")

    monkeypatch.setattr(inverse, "solve_cycle_with", fake_solve)
    monkeypatch.setattr(inverse, "warm_start_at",
                        lambda solution, evaluator, *, options: SimpleNamespace(
                            to_dict=lambda: {"tag": solution.tag}))
    monkeypatch.setattr(inverse, "periodic_prior_vector", lambda *a, **k: None)
    anchors = session.solve_anchor([LATE_TOE_OFF_MEDIAN_CYCLE], subject=SUBJECT,
                                   k_afo_nm_per_deg=6.9, afo_side="left",
                                   options=inverse.InverseOptions(anchor_seed_retries=1))
    # prior at seeds 0 and 1 on all nine, then without the ninth, then the seed's six
    assert seen == [9, 9, 8, 6]
    assert anchors[0]["tag"] == "9/2"  # the nearest nine-constraint point, not a relaxed one
