"""Periodic-state search: the fast method is never worse than the grid reference."""

import numpy as np

from app.model.parameters import DEFAULT_LUMPED_PARAMETERS
from app.model.search import (
    SENSITIVITY_GRID,
    SIMULATION_GRID,
    fast_search,
    grid_search,
    grid_states,
    grid_values,
)

SMALL_GRID = ((15, 25, 5), (-15, -25, -5), (20, 30, 10), (-100, -150, -50), (150, 150, 50),
              (150, 200, 50))


def test_table_2_5_grids_have_the_seed_sizes() -> None:
    assert len(grid_states(SENSITIVITY_GRID)) == 6480
    n = np.prod([len(v) for v in grid_values(SIMULATION_GRID)])
    assert n == 527_280


def test_fast_search_is_never_worse_than_the_grid_on_the_same_problem(pilot) -> None:
    grid = grid_search(pilot, DEFAULT_LUMPED_PARAMETERS, grid=SMALL_GRID)
    fast = fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, max_evaluations=300)
    assert np.isfinite(grid.global_error)
    assert fast.global_error <= grid.global_error
    again = fast_search(pilot, DEFAULT_LUMPED_PARAMETERS, max_evaluations=300)
    assert again.global_error == fast.global_error  # deterministic
    assert np.array_equal(again.reduced, fast.reduced)
