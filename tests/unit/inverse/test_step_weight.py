"""The unimpaired-side step weight (InverseOptions.unimpaired_step_weight): the solver's
least-change steps move the unimpaired side's five lumped parameters less when they cost more."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.errors import InputError
from app.model.anthropometry import anthropometry_from_stature
from app.model.cycle import simulate
from app.model.inverse import (
    LUMPED_NAMES,
    N_INITIAL,
    CycleTargets,
    InverseOptions,
    ModelEvaluator,
    solve_cycle,
)
from app.model.parameters import PRIOR_LUMPED_PARAMETERS, LumpedParameters

DATA = Path(__file__).parent / "data"
K_AFO = 3.4


def test_the_step_scale_is_one_over_the_root_of_the_weight_on_the_unimpaired_side() -> None:
    sc = InverseOptions(unimpaired_step_weight=4.0).step_scale()
    assert np.all(sc[: N_INITIAL + 5] == 1.0) and np.all(sc[N_INITIAL + 5 :] == 0.5)
    assert LUMPED_NAMES[5:] == ("k_212", "k_222", "r_232", "k_213", "k_223")
    assert np.all(InverseOptions().step_scale() == 1.0)
    with pytest.raises(InputError):
        InverseOptions(unimpaired_step_weight=0.0)


def test_a_heavier_unimpaired_side_moves_less_from_the_warm_start() -> None:
    anth = anthropometry_from_stature(1.78, 68.4, "male")
    init = json.loads((DATA / "walking_initial_state.json").read_text())
    params = PRIOR_LUMPED_PARAMETERS.to_dict()
    res = simulate(anth, LumpedParameters.from_dict(params), k_afo_nm_per_deg=K_AFO,
                   afo_side="left", start_side="left", initial_state=init)
    d = res.to_dict()
    s = d["initial_state"]
    x = np.array([s["theta_deg"][0], s["theta_deg"][2], s["thetadot_deg_s"][0],
                  s["thetadot_deg_s"][2], *(params[n] for n in LUMPED_NAMES)])
    t0, t1, _, _, t4 = d["events_s"]
    th, thd = d["trajectory"]["theta_deg"], d["trajectory"]["thetadot_deg_s"]
    p0, r0 = th[0][1] - th[0][0], thd[0][1] - thd[0][0]
    probe = CycleTargets(t1 - t0, t4 - t1, (p0, 0.0, 0.0), (r0, 0.0, 0.0))
    f = ModelEvaluator(anth, probe, k_afo_nm_per_deg=K_AFO, afo_side="left")(x[None, :])
    targets = CycleTargets(t1 - t0, t4 - t1, (p0, f.features[0, 2], f.features[0, 4]),
                           (r0, f.features[0, 3], f.features[0, 5]))
    warm = x * 1.04
    moved = {}
    for w in (1.0, 100.0):
        sol = solve_cycle(targets, anth, k_afo_nm_per_deg=K_AFO, afo_side="left",
                          warm_start=[warm.tolist()],
                          options=InverseOptions(unimpaired_step_weight=w,
                                                 minimize_energy=False))
        assert sol.feasible, sol.message
        assert sol.extra["step_weight"] == w
        rel = np.abs(sol.variables[N_INITIAL + 5 :] / warm[N_INITIAL + 5 :] - 1.0)
        moved[w] = float(np.max(rel))
    assert moved[100.0] < moved[1.0]
