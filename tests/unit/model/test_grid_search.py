"""grid_search (chunked, infeasible states skipped) equals the plain enumeration: every grid
state through batch_errors, the first state of least E."""

import numpy as np
import pytest

from app.model import kernel as K  # noqa: N812
from app.model.parameters import DEFAULT_LUMPED_PARAMETERS, ModelOptions
from app.model.params_vector import parameter_vector
from app.model.search import batch_errors, grid_search, grid_states
from app.model.state import chapter2_arrays

GRID = ((5, 30, 5), (-10, -30, -10), (20, 40, 10), (-100, -200, -100), (100, 150, 50),
        (100, 300, 100))


@pytest.mark.parametrize("options", [ModelOptions(), ModelOptions.seed_structure()],
                         ids=["default", "seed"])
@pytest.mark.parametrize(("stride", "chunk"), [(1, 20000), (1, 37), (5, 11)])
def test_grid_search_equals_the_plain_enumeration(pilot, options, stride, chunk) -> None:
    P = parameter_vector(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=0.0,
                         afo_side="none", options=options)
    states = grid_states(GRID)[::stride]
    E, RES, _, _ = batch_errors(P, pilot, states, "right")
    _, _, ok = chapter2_arrays(pilot, *states.T, start_side="right")
    assert 0 < ok.sum() < len(states)  # the grid has infeasible states
    j = int(np.argmin(E))
    got = grid_search(pilot, DEFAULT_LUMPED_PARAMETERS, options=options, grid=GRID,
                      stride=stride, chunk=chunk)
    assert got.evaluations == len(states)
    assert got.global_error == E[j]  # bit-identical
    assert np.array_equal(got.reduced, states[j])
    assert got.details["complete_cycles"] == int(np.sum(RES[ok, K.R_STATUS] == 1.0))
    if options == ModelOptions():
        assert np.isfinite(got.global_error)
