"""The spread of a stiffness's gait over the periodic states around it.

E <= 3 (the seed's periodicity test, Table 2-7) does not pin the gait down: states that pass it
as well as the reported one walk differently. A search keeps every periodic state it evaluated
at the model's step (``PeriodicSet``); the spread reported (``search.periodic_spread``, the
middle 90 % of the gait outputs) is that of one fixed exploration around the reported state
(``spread_probe``), the same for every point, which the what-if shows and its recommendation
weighs.
"""

import numpy as np
import pytest

from app.model import kernel as K  # noqa: N812
from app.model.cycle import gait_of_results, run_forward
from app.model.gait import symmetry_index_pct
from app.model.parameters import ModelOptions, default_lumped_parameters
from app.model.params_vector import parameter_vector
from app.model.search import (
    CMA_POPSIZE,
    PERIODIC_E_MAX,
    SPREAD_EVALUATIONS,
    SPREAD_MIN_STATES,
    SPREAD_OUTPUTS,
    SPREAD_QUANTILES,
    PeriodicSet,
    batch_errors,
    fast_search,
    spread_probe,
)


def _rows(step_left_m, step_right_m, events_s):
    """Kernel result rows with only the step lengths and the five event times set."""
    RES = np.zeros((len(step_left_m), K.NRES))
    RES[:, K.R_SL] = step_left_m
    RES[:, K.R_SL + 1] = step_right_m
    RES[:, K.R_T:K.R_T + 5] = events_s
    return RES


def test_gait_of_results_reads_the_cycle_of_fig_2_3_from_the_events() -> None:
    """Start leg right: it swings t0..t1 and stands t1..t4; the left swings t2..t3."""
    RES = _rows([0.5], [0.6], [[0.0, 0.4, 0.5, 0.95, 1.1]])
    g = {k: float(v[0]) for k, v in gait_of_results(RES, "right").items()}
    assert g["swing_time_right_s"] == pytest.approx(0.4)
    assert g["swing_time_left_s"] == pytest.approx(0.45)
    assert g["stance_time_right_s"] == pytest.approx(0.7)
    assert g["stance_time_left_s"] == pytest.approx(0.15 + 0.5)
    assert g["cycle_time_s"] == pytest.approx(1.1)
    assert g["walking_speed_m_s"] == pytest.approx(1.1 / 1.1)
    assert g["si_step_length_pct"] == pytest.approx(symmetry_index_pct(0.6, 0.5))
    assert g["si_swing_time_pct"] == pytest.approx(symmetry_index_pct(0.4, 0.45))
    mirrored = gait_of_results(RES, "left")
    assert mirrored["swing_time_left_s"][0] == pytest.approx(0.4)


def test_a_periodic_set_keeps_only_periodic_states_each_once() -> None:
    states = np.array([[1.0, 0, 0, 0, 0, 0], [2.0, 0, 0, 0, 0, 0], [3.0, 0, 0, 0, 0, 0]])
    E = np.array([0.5, PERIODIC_E_MAX + 0.01, PERIODIC_E_MAX])
    RES = _rows([0.5, 0.9, 0.7], [0.5, 0.1, 0.5], [[0, 0.4, 0.5, 0.9, 1.0]] * 3)
    kept = PeriodicSet("right")
    kept.add(states, E, RES)
    kept.add(states[:1], E[:1], RES[:1])  # a state re-ranked later is not counted twice
    assert len(kept.states) == 2
    np.testing.assert_array_equal(kept.states, states[[0, 2]])
    spread = kept.spread()
    assert spread["n_states"] == 2 and spread["quantiles"] == list(SPREAD_QUANTILES)
    si = [symmetry_index_pct(0.5, 0.5), symmetry_index_pct(0.5, 0.7)]
    assert spread["si_step_length_pct"] == pytest.approx(list(np.quantile(si, SPREAD_QUANTILES)))
    merged = kept.merged(kept)
    assert len(merged.states) == 2  # the same states from another search are the same states
    assert PeriodicSet("right").spread() is None  # no periodic state visited: no spread


def test_the_spread_takes_in_the_reported_state_where_it_lies_outside_the_middle_90_pct() -> None:
    """Twenty states with SI step 0..19 % (by their steps) and a reported one at 40 %: the 5th
    to 95th percentiles widened to 40; a reported state not among them widens nothing."""
    states = np.zeros((21, 6))
    states[:, 0] = np.arange(21)
    right = np.full(21, 0.5)
    si = np.append(np.arange(20.0), 40.0)
    left = right * (200.0 - si) / (200.0 + si)  # SI = 200 (R - L) / (R + L)
    kept = PeriodicSet("right")
    kept.add(states, np.zeros(21), _rows(left, right, [[0, 0.4, 0.5, 0.9, 1.0]] * 21))
    middle = list(np.quantile(si, SPREAD_QUANTILES))
    assert kept.spread()["si_step_length_pct"] == pytest.approx(middle)
    assert kept.spread(states[20])["si_step_length_pct"] == pytest.approx([middle[0], 40.0])
    assert kept.spread(states[20] + 0.5)["si_step_length_pct"] == pytest.approx(middle)
    halves = PeriodicSet("right"), PeriodicSet("right")
    for part, rows in zip(halves, (slice(0, 12), slice(9, 21)), strict=True):
        RES = _rows(left[rows], right[rows], [[0, 0.4, 0.5, 0.9, 1.0]] * len(si[rows]))
        part.add(states[rows], np.zeros(len(si[rows])), RES)
    merged = halves[0].merged(halves[1])  # the three shared states once
    assert len(merged.states) == 21
    assert merged.spread(states[20]) == kept.spread(states[20])


@pytest.fixture(scope="module")
def no_afo_search(pilot):
    params = default_lumped_parameters(pilot)
    return pilot, params, fast_search(pilot, params, keep_periodic=True)


def test_a_search_keeps_only_states_that_are_periodic_with_their_outputs(no_afo_search) -> None:
    """Every state a search kept, run again at the model's step, is periodic (E <= 3) and has
    the outputs kept."""
    pilot, params, found = no_afo_search
    kept = found.periodic_set
    assert found.periodic and kept is not None and len(kept.states) >= 100
    P = parameter_vector(pilot, params, k_afo_nm_per_deg=0.0, afo_side="none",
                         options=ModelOptions())
    E, RES, _, _ = batch_errors(P, pilot, kept.states, "right")
    assert np.all(E <= PERIODIC_E_MAX)
    again = gait_of_results(RES, "right")
    for k in SPREAD_OUTPUTS:
        np.testing.assert_allclose(kept.outputs[k], again[k], rtol=0, atol=1e-12)
    assert "periodic_spread" not in found.to_dict()  # a search's own sample is not a spread


def test_the_probe_holds_the_reported_gait_is_deterministic_and_wide_where_e_is_loose(
        no_afo_search) -> None:
    """The pilot without an AFO: the periodic states around the reported gait span several
    percentage points of SI step (docs/model.md 5.10); the forward pass's gait lies inside;
    the same probe gives the same spread."""
    pilot, params, found = no_afo_search
    spread = spread_probe(pilot, params, found.reduced)
    assert spread["n_states"] >= SPREAD_MIN_STATES
    assert spread["evaluations"] >= SPREAD_EVALUATIONS - CMA_POPSIZE
    gait = run_forward(pilot, params, found.initial_state, k_afo_nm_per_deg=0.0,
                       afo_side="none", options=ModelOptions()).to_dict()["gait"]
    for k in SPREAD_OUTPUTS:
        lo, hi = spread[k]
        assert lo - 1e-9 <= gait[k] <= hi + 1e-9, k
    assert spread_probe(pilot, params, found.reduced) == spread
    lo, hi = spread["si_step_length_pct"]
    assert hi - lo > 3.0


def test_a_gait_near_the_periodicity_limit_gets_its_spread_from_a_smaller_step() -> None:
    """The 1.60 m woman without an AFO (E 2.33, near the limit of 3): few states around her
    gait pass E <= 3, so the probe's first steps find fewer than 10; a smaller one finds
    enough, and the spread still holds the reported gait."""
    from app.analysis.whatif import whatif_point
    from app.model.anthropometry import anthropometry_from_stature
    from app.model.parameters import default_lumped_parameters

    woman = anthropometry_from_stature(1.60, 55.0, "female")
    doc = whatif_point(woman, default_lumped_parameters(woman), 0.0, afo_side="left")
    assert doc["periodic"] and doc["global_error"] > 2.0
    spread = doc["search"]["periodic_spread"]
    assert spread["n_states"] >= SPREAD_MIN_STATES
    assert spread["initial_step"] < 0.25  # the first three steps found fewer
    for k in SPREAD_OUTPUTS:
        lo, hi = spread[k]
        assert lo - 1e-9 <= doc["gait"][k] <= hi + 1e-9, k
