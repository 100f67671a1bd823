"""Specifications of the per-cycle solve: a cycle is continued from a solved warm start (the
session anchor), a near cycle costs a handful of model runs, a warm-started cycle of a
synthetic truth is feasible and reproduces that truth's gait outputs, and ``feasible`` is
never claimed for residuals outside their tolerances."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.errors import InputError
from app.model.anthropometry import anthropometry_from_stature
from app.model.cycle import simulate
from app.model.inverse import (
    RESIDUAL_NAMES,
    CycleTargets,
    Evaluation,
    InverseOptions,
    ModelEvaluator,
    WarmStart,
    simulate_solution,
    solve_cycle,
    solve_cycle_with,
    warm_start_at,
)
from app.model.parameters import PRIOR_LUMPED_PARAMETERS, LumpedParameters
from tests.unit.inverse.ideal_imu import ideal_measurement

DATA = Path(__file__).parent / "data"
K_AFO = 3.4


@pytest.fixture(scope="module")
def anthropometry():
    return anthropometry_from_stature(1.78, 68.4, "male")


def _walk(anthropometry, scale: float, dtheta: float) -> dict:
    """A forward cycle (AFO left) from the stored walking state with the prior parameters
    scaled by ``scale`` and the back hip moved by ``dtheta`` deg; what an ideal IMU measures."""
    init = json.loads((DATA / "walking_initial_state.json").read_text())
    init["theta_deg"] = list(init["theta_deg"])
    init["theta_deg"][0] += dtheta
    params = {k: v * scale for k, v in PRIOR_LUMPED_PARAMETERS.to_dict().items()}
    from app.model.state import complete_state

    state = complete_state(anthropometry, init["theta_deg"], init["thetadot_deg_s"],
                           start_side="left")
    res = simulate(anthropometry, LumpedParameters.from_dict(params), k_afo_nm_per_deg=K_AFO,
                   afo_side="left", start_side="left", initial_state=state, output_dt_s=0.001)
    assert res.complete
    d = res.to_dict()
    m = ideal_measurement(anthropometry, d, params, k_afo_nm_per_deg=K_AFO)
    return {"targets": m["targets"], "x": m["x"], "gait": d["gait"]}


@pytest.fixture(scope="module")
def anchor(anthropometry):
    """The first truth solved from a nearby guess, as a warm start with its derivatives."""
    truth = _walk(anthropometry, 1.0, 0.0)
    sol = solve_cycle(truth["targets"], anthropometry, k_afo_nm_per_deg=K_AFO,
                      afo_side="left", warm_start=[(truth["x"] * 1.02).tolist()])
    assert sol.feasible, sol.message
    ev = ModelEvaluator(anthropometry, truth["targets"], k_afo_nm_per_deg=K_AFO,
                        afo_side="left")
    return warm_start_at(sol, ev)


def test_the_anchor_carries_its_start_features_and_derivatives(anchor) -> None:
    assert anchor.start is not None and anchor.features is not None
    assert np.asarray(anchor.jacobian).shape == (6, 14)
    assert np.asarray(anchor.start_jacobian).shape == (6, 2)
    # JSON round trip: what the worker stores is what the cycles get
    again = WarmStart.coerce(json.loads(json.dumps(anchor.to_dict())))
    assert again == anchor


def test_a_cycle_equal_to_the_anchor_costs_one_model_run_before_the_energy_stage(
    anthropometry, anchor
) -> None:
    targets = CycleTargets(
        anchor.features[0], anchor.features[1], (anchor.start[0], anchor.features[2],
        anchor.features[4]), (anchor.start[1], anchor.features[3], anchor.features[5]),
    )
    sol = solve_cycle(targets, anthropometry, k_afo_nm_per_deg=K_AFO, afo_side="left",
                      warm_start=[anchor.to_dict()])
    assert sol.feasible
    assert sol.extra["evaluations_by_stage"]["warm"] == 1


def test_a_warm_started_cycle_of_another_truth_is_feasible_and_recovers_its_gait(
    anthropometry, anchor
) -> None:
    other = _walk(anthropometry, 1.03, 0.5)  # parameters +3 %, back hip +0.5 deg
    sol = solve_cycle(other["targets"], anthropometry, k_afo_nm_per_deg=K_AFO,
                      afo_side="left", warm_start=[anchor.to_dict()])
    assert sol.feasible, sol.message
    assert np.all(np.abs(sol.residuals) <= sol.tolerances)
    assert sol.stage in ("warm", "energy")  # no fallback search was needed
    assert sol.n_evaluations < InverseOptions().max_evaluations
    sim = simulate_solution(sol, anthropometry, k_afo_nm_per_deg=K_AFO, afo_side="left")
    assert sim is not None and sim.complete
    # issue 5's round-trip tolerances on what the AFO-side IMU pins down: the AFO side's swing
    # and step, and the speed. The unimpaired side's swing and step are not measured (its
    # swing is the middle part of the AFO side's stance): one cycle recovers them only to a
    # few centimetres (measured here: -14 ms, -4.4 cm), which docs/inverse.md reports.
    tolerances = {"swing_time_left_s": 0.01, "step_length_left_m": 0.03,
                  "walking_speed_m_s": 0.05}
    errors = {m: sim.gait[m] - other["gait"][m] for m in tolerances}
    assert all(abs(errors[m]) <= tol for m, tol in tolerances.items()), errors


def test_the_nearest_anchor_is_tried_first(anthropometry, anchor) -> None:
    far = WarmStart(anchor.variables, (anchor.start[0] + 5.0, anchor.start[1]),
                    anchor.features, anchor.jacobian, anchor.start_jacobian,
                    anchor.energy_gradient)
    targets = CycleTargets(
        anchor.features[0], anchor.features[1], (anchor.start[0], anchor.features[2],
        anchor.features[4]), (anchor.start[1], anchor.features[3], anchor.features[5]),
    )
    sol = solve_cycle(targets, anthropometry, k_afo_nm_per_deg=K_AFO, afo_side="left",
                      warm_start=[far.to_dict(), anchor.to_dict()])
    assert sol.feasible and sol.extra["evaluations_by_stage"]["warm"] == 1


def test_a_malformed_warm_start_is_an_input_error() -> None:
    with pytest.raises(InputError):
        WarmStart.coerce([1.0, 2.0])
    with pytest.raises(InputError):
        WarmStart.coerce({"variables": [0.0] * 14, "jacobian": [[0.0] * 3]})
    with pytest.raises(InputError):
        WarmStart.coerce({"variables": [0.0] * 14, "start": [40.0, 90.0]})  # no features


class _Bumpy:
    """A cheap stand-in for the model: six smooth, nonlinear features of the 14 variables,
    'incomplete' (no cycle) outside a ball, so that feasible and infeasible targets both
    occur."""

    def __init__(self) -> None:
        rng = np.random.default_rng(3)
        self.a = rng.normal(size=(6, 14))
        self.centre = np.array(InverseOptions().box.lower) * 0.5 + np.array(
            InverseOptions().box.upper) * 0.5

    def __call__(self, x: np.ndarray) -> Evaluation:
        z = (np.atleast_2d(x) - self.centre) / (np.array(InverseOptions().box.upper)
                                               - np.array(InverseOptions().box.lower))
        f = z @ self.a.T
        f = f + 0.3 * np.sin(3 * f)
        f[:, 0] = 0.5 + 0.05 * f[:, 0]  # swing time s
        f[:, 1] = 0.9 + 0.05 * f[:, 1]  # stance time s
        f[:, 2:] *= 10.0
        complete = np.linalg.norm(z, axis=1) < 0.6
        f[~complete] = np.nan
        return Evaluation(features=f, energy_j=np.sum(z**2, axis=1) * 100, complete=complete)


SPAN = np.array(InverseOptions().box.upper) - np.array(InverseOptions().box.lower)
OUT_OF_REACH = np.array([0.4, 0.4, 80.0, 400.0, 80.0, 400.0])
"""Per residual, a shift of its target that no point of :class:`_Bumpy`'s ball can reach
(eight times the features' own spread at least)."""


def _targets(f: np.ndarray) -> CycleTargets:
    return CycleTargets(f[0], f[1], (40.0, f[2], f[4]), (90.0, f[3], f[5]))


def _meets_every_tolerance(sol) -> bool:
    """The rule stated on its own: feasible means the cycle completed and, component by
    component, |model - measured| <= that component's tolerance (a residual exactly at its
    tolerance counts as met)."""
    if not sol.complete:
        return False
    return all(abs(float(r)) <= float(t) for r, t in zip(sol.residuals, sol.tolerances,
                                                         strict=True))


def _check_reported_residuals(ev, sol, targets: CycleTargets) -> None:
    """The reported residuals are the evaluator's features at the reported variables minus the
    targets (the solver cannot report better residuals than its answer has)."""
    again = ev(np.asarray(sol.variables)[None, :])
    assert bool(again.complete[0]) == sol.complete
    assert np.allclose(sol.residuals, again.features[0] - targets.measured(), rtol=0,
                       atol=1e-12)
    assert np.array_equal(sol.tolerances, InverseOptions().tolerances())


@pytest.mark.parametrize("k", range(12))
def test_feasible_is_claimed_exactly_when_every_residual_is_inside_its_tolerance(k) -> None:
    """Even k: targets are the features of a point inside the model's reach, so the solver
    must find a feasible answer. Odd k: one residual (a different one each time) has a target
    out of reach, so no answer is feasible; the message names that residual."""
    ev = _Bumpy()
    rng = np.random.default_rng(100 + k)
    x = ev.centre + rng.normal(scale=0.05, size=14) * SPAN
    f = ev(x[None, :]).features[0]
    reachable = k % 2 == 0
    j = (k // 2) % 6
    if not reachable:
        f[j] += OUT_OF_REACH[j] * (1 if k % 4 == 1 else -1)
    targets = _targets(f)
    sol = solve_cycle_with(ev, targets, warm_start=[ev.centre.tolist()],
                           options=InverseOptions(max_evaluations=150))
    _check_reported_residuals(ev, sol, targets)
    assert sol.complete
    assert sol.feasible == _meets_every_tolerance(sol)
    assert sol.feasible == reachable
    if reachable:
        assert sol.message == "constraints met"
    else:
        assert abs(sol.residuals[j]) > sol.tolerances[j]
        assert sol.message.startswith(f"constraints not met: worst {RESIDUAL_NAMES[j]} residual")


class _Pinned:
    """:class:`_Bumpy` with one feature held at a constant: the residual of that component is
    whatever its target makes it, whatever the solver does."""

    def __init__(self, j: int, value: float) -> None:
        self.ev, self.j, self.value = _Bumpy(), j, value

    def __call__(self, x: np.ndarray) -> Evaluation:
        e = self.ev(x)
        f = e.features.copy()
        f[e.complete, self.j] = self.value
        return Evaluation(features=f, energy_j=e.energy_j, complete=e.complete)


@pytest.mark.parametrize("margin", [0.98, 1.02])
@pytest.mark.parametrize("j", range(6))
def test_feasible_ends_at_each_components_tolerance(j, margin) -> None:
    """One feature pinned, its target 0.98 or 1.02 of its tolerance away (the others
    reachable): feasible at 0.98 and not at 1.02, for each of the six residuals (six feasible
    and six infeasible cases, the boundary within 2 % on both sides)."""
    ev = _Bumpy()
    tol = InverseOptions().tolerances()
    rng = np.random.default_rng(200 + j)
    f = ev((ev.centre + rng.normal(scale=0.05, size=14) * SPAN)[None, :]).features[0]
    pinned_value = float(ev(ev.centre[None, :]).features[0][j])
    sign = 1.0 if j % 2 else -1.0
    f[j] = pinned_value + sign * margin * tol[j]
    targets = _targets(f)
    pinned = _Pinned(j, pinned_value)
    sol = solve_cycle_with(pinned, targets, warm_start=[ev.centre.tolist()],
                           options=InverseOptions(max_evaluations=150))
    _check_reported_residuals(pinned, sol, targets)
    assert sol.residuals[j] == pytest.approx(-sign * margin * tol[j], rel=1e-9)
    assert sol.feasible == _meets_every_tolerance(sol)
    if margin < 1.0:
        assert sol.feasible and sol.message == "constraints met"
    else:
        assert not sol.feasible
        assert sol.message.startswith(f"constraints not met: worst {RESIDUAL_NAMES[j]} residual")


def test_a_sessions_cycles_do_not_depend_on_the_number_of_workers(anthropometry) -> None:
    from app.analysis.session import analyze_cycles

    cycles = []
    for i, (scale, dtheta) in enumerate(((1.0, 0.0), (1.03, 0.5), (1.01, 0.2))):
        cycle = _walk(anthropometry, scale, dtheta)["targets"].to_dict()
        cycles.append({**cycle, "index": i})
    subject = {"stature_m": 1.78, "mass_kg": 68.4, "sex": "male"}
    runs = [
        analyze_cycles(cycles, subject=subject, k_afo_nm_per_deg=K_AFO, afo_side="left",
                       workers=w)
        for w in (1, 2)
    ]
    for run in runs:
        for c in run["cycles"]:
            c["solver"].pop("wall_time_s")
    assert runs[0]["cycles"] == runs[1]["cycles"]
    assert runs[0]["anchor"]["n_anchors"] == runs[1]["anchor"]["n_anchors"] >= 1
    assert runs[0]["summary"]["n_feasible"] >= 2


def test_a_global_batch_larger_than_the_evaluators_memory_is_solved() -> None:
    """A search whose candidate batch exceeds half the per-cycle memo (``CACHE_MAX_POINTS``)
    keeps its own points until they are read (a 4,096-candidate Table 3-5 search had raised
    KeyError when the memo forgot them first)."""
    from app.model.inverse import CACHE_MAX_POINTS

    ev = _Bumpy()
    f = ev(ev.centre[None, :]).features[0]
    targets = CycleTargets(f[0], f[1], (40.0, f[2], f[4]), (90.0, f[3], f[5]))
    opts = InverseOptions(n_global=CACHE_MAX_POINTS + 200, n_neighbourhood=64,
                          max_evaluations=CACHE_MAX_POINTS + 1000)
    sol = solve_cycle_with(ev, targets, warm_start=[ev.centre.tolist()], options=opts)
    assert sol.complete and sol.n_evaluations <= opts.max_evaluations + opts.n_global
