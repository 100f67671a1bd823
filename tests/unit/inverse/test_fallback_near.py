"""The solver's fallback looks next to a warm start before it looks across the box: a warm start
a little off a narrow walking region, whose own state does not complete a cycle, still leads to
a feasible solution (it did not before: "no candidate completed a gait cycle")."""

from __future__ import annotations

import numpy as np
import pytest

from app.model.anthropometry import anthropometry_from_stature
from app.model.cycle import simulate
from app.model.inverse import (
    MODEL_BOX,
    N_INITIAL,
    NEAR_RADII,
    InverseOptions,
    ModelEvaluator,
    _near_candidates,
    solve_cycle,
)
from app.model.parameters import DEFAULT_LUMPED_PARAMETERS
from app.model.search import find_periodic_state
from tests.unit.inverse.ideal_imu import ideal_measurement

K_AFO = 3.4
# the box the default (forward) parameters' gaits need; the inverse box is built around the prior
# (docs/model.md 4)
WIDE_BOX = MODEL_BOX.replaced(thetadot_13_deg_s=(-450.0, 450.0), k_112=(1.0, 300.0),
                              k_212=(1.0, 300.0))


def test_near_candidates_stay_in_their_balls_and_keep_the_lumped_parameters() -> None:
    u = np.full(14, 0.5)
    u[0] = 0.995  # near the box's edge: clipped, never outside [0, 1]
    pts = _near_candidates(u, 24, seed=3)
    assert pts.shape == (24, 14)
    assert np.array_equal(pts[:, N_INITIAL:], np.repeat(u[None, N_INITIAL:], 24, axis=0))
    assert pts.min() >= 0.0 and pts.max() <= 1.0
    radius = np.array([NEAR_RADII[i % len(NEAR_RADII)] for i in range(24)])
    assert np.all(np.abs(pts[:, :N_INITIAL] - u[:N_INITIAL]).max(axis=1) <= radius + 1e-12)
    assert np.array_equal(pts, _near_candidates(u, 24, seed=3))
    assert _near_candidates(u, 0, seed=3).shape == (0, 14)


@pytest.fixture(scope="module")
def walked():
    """One cycle of the 1.78 m ratios male with a 3.4 N m/deg AFO (left) under
    the default lumped parameters, from its periodic state, and what an ideal IMU measures."""
    a = anthropometry_from_stature(1.78, 68.4, "male")
    params = DEFAULT_LUMPED_PARAMETERS
    found = find_periodic_state(a, params, k_afo_nm_per_deg=K_AFO, afo_side="left",
                                start_side="left")
    d = simulate(a, params, k_afo_nm_per_deg=K_AFO, afo_side="left", start_side="left",
                 initial_state=found.initial_state, output_dt_s=0.001).to_dict()
    m = ideal_measurement(a, d, params.to_dict(), k_afo_nm_per_deg=K_AFO)
    return a, m["targets"], m["x"]


def test_a_warm_start_whose_own_state_does_not_complete_is_still_solved(walked) -> None:
    a, targets, x = walked
    assert WIDE_BOX.contains(x)
    off = np.r_[x[:N_INITIAL] * 1.02, x[N_INITIAL:]]  # the four initial conditions 2 % off
    options = InverseOptions(box=WIDE_BOX, contralateral="ignore")
    evaluator = ModelEvaluator(a, targets, k_afo_nm_per_deg=K_AFO, afo_side="left")
    assert not evaluator(np.array([off])).complete[0]  # the warm start itself does not walk
    sol = solve_cycle(targets, a, k_afo_nm_per_deg=K_AFO, afo_side="left",
                      warm_start=[off.tolist()], options=options)
    assert sol.feasible, sol.message
    assert np.all(np.abs(sol.residuals) <= sol.tolerances)
    without = solve_cycle(targets, a, k_afo_nm_per_deg=K_AFO, afo_side="left",
                          warm_start=[off.tolist()],
                          options=InverseOptions(box=WIDE_BOX, contralateral="ignore", n_near=0))
    assert not without.feasible and without.message == "no candidate completed a gait cycle"
