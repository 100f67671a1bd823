"""The compiled kernel reproduces the results saved before its speed work (to 1e-9).

Reference: tests/unit/model/data/kernel_reference.npz, written by make_kernel_reference.py
in the same folder with the kernel of commit 2d3b49a (50 Table 2-5 grid states under five
model configurations, one recorded forward pass, a small grid search)."""

from pathlib import Path

import numpy as np
import pytest

from app.model import kernel as K  # noqa: N812
from app.model.params_vector import parameter_vector
from app.model.search import grid_search
from tests.unit.model.data.make_kernel_reference import (
    CONFIGS,
    REC_NAMES,
    REFERENCE_LUMPED,
    SMALL_GRID,
    options_of,
    record,
    run,
)

REF = np.load(Path(__file__).parent / "data" / "kernel_reference.npz")
RTOL, ATOL = 1e-9, 1e-12
STEP_SLOTS = [K.R_SL, K.R_SL + 1]
"""Since 2026-12-24 the step lengths are read after the heel strike's map, between the feet as
they lie (docs/model.md, "Events and transitions"); the reference's were read before it. Every
other slot must still equal the reference: the change touched nothing else."""


def _other_than_steps(res: np.ndarray) -> np.ndarray:
    keep = np.setdiff1d(np.arange(res.shape[-1]), STEP_SLOTS)
    return res[..., keep]


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_run_batch_reproduces_the_reference(pilot, name) -> None:
    k, afo, start, spec = CONFIGS[name]
    P = parameter_vector(pilot, REFERENCE_LUMPED, k_afo_nm_per_deg=k, afo_side=afo,
                         options=options_of(spec))
    got = run(pilot, P, REF["states"], start)
    want = REF[f"res/{name}"]
    # the reference predates the result slots added since (R_HS_STANCE_PITCH): its columns
    assert got.shape[0] == want.shape[0] == 50 and got.shape[1] >= want.shape[1]
    got = got[:, : want.shape[1]]
    for col in (K.R_STATUS, K.R_PHASE, K.R_REASON):
        assert np.array_equal(got[:, col], want[:, col])
    np.testing.assert_allclose(_other_than_steps(got), _other_than_steps(want), rtol=RTOL,
                               atol=ATOL, equal_nan=True)
    # the new steps are shorter by at most the flattened foot's heel shift (a few cm)
    complete = got[:, K.R_STATUS] == 1.0
    shift = want[complete][:, STEP_SLOTS] - got[complete][:, STEP_SLOTS]
    assert np.all(np.isfinite(shift)) and np.all(np.abs(shift) < 0.08)


def test_recorded_forward_pass_reproduces_the_reference(pilot) -> None:
    P = parameter_vector(pilot, REFERENCE_LUMPED, k_afo_nm_per_deg=0.0,
                         afo_side="none", options=options_of({}))
    res, rec = record(pilot, P)
    want = REF["rec/res"].copy()
    # since 2026-12-24 a complete pass also records its end (the t4 event) as a last sample,
    # after every sample of the reference
    n_ref = len(REF["rec/t"])
    assert int(res[K.R_NREC]) == n_ref + 1 and n_ref > 100
    want[K.R_NREC] = n_ref + 1
    np.testing.assert_allclose(_other_than_steps(res[: len(want)]), _other_than_steps(want),
                               rtol=RTOL, atol=ATOL, equal_nan=True)
    for name, arr in zip(REC_NAMES, rec, strict=True):
        np.testing.assert_allclose(arr[:n_ref], REF[f"rec/{name}"], rtol=RTOL, atol=ATOL)
    t, th, thd = rec[0], rec[1], rec[2]
    assert t[n_ref] == res[K.R_T + 4] > t[n_ref - 1]
    np.testing.assert_array_equal(th[n_ref], res[K.R_TH_END:K.R_TH_END + 6])
    np.testing.assert_array_equal(thd[n_ref], res[K.R_THD_END:K.R_THD_END + 6])


def test_grid_search_reproduces_the_reference(pilot) -> None:
    g = grid_search(pilot, REFERENCE_LUMPED, grid=SMALL_GRID, options=options_of({}))
    assert g.details["complete_cycles"] == int(REF["grid/complete_cycles"])
    assert np.array_equal(g.reduced, REF["grid/best_state"])
    assert g.global_error == pytest.approx(float(REF["grid/best_e"]), rel=RTOL)
