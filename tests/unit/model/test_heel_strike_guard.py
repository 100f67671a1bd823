"""When a swing foot reaching the ground is a heel strike (``ModelOptions.heel_strike_guard``,
docs/model.md 4, addition 10): by default once the swing ankle has passed the stance ankle;
with ``ahead_of_hip`` only once it is ahead of the hip, as at a human initial contact, so a
foot that sags to the ground under or behind the body is a scuff and not a landing.

The guard's evidence was measured under ``PRIOR_LUMPED_PARAMETERS`` (the defaults until
2026-12-24), whose grid has the shuffles the guard removes; the defaults' grid has almost none
(docs/model.md 4, addition 10), so the grid tests run under the prior."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.errors import InputError
from app.model.cycle import simulate
from app.model.parameters import (
    DEFAULT_LUMPED_PARAMETERS,
    PRIOR_LUMPED_PARAMETERS,
    ModelOptions,
)
from app.model.search import find_periodic_state
from app.model.sensitivity import run_sensitivity_grid

GUARDED = ModelOptions(heel_strike_guard="ahead_of_hip")


def _ankle_ahead_of_hip_m(pilot, theta_deg: np.ndarray, side: int) -> float:
    """Horizontal distance of ``side``'s ankle ahead of the hip (thigh and shank angles from
    the vertical, forward positive; knee = thigh - shank)."""
    hip, knee = math.radians(theta_deg[3 * side]), math.radians(theta_deg[3 * side + 1])
    return pilot.upper_leg_m * math.sin(hip) + pilot.lower_leg_m * math.sin(hip - knee)


def _landings_ahead_of_hip_m(pilot, run, index: int, options: ModelOptions) -> list[float]:
    """For one complete grid state: where each landing foot's ankle was, relative to the hip,
    just before its heel strike (t1 ends the right leg's swing, t3 the left's)."""
    result = simulate(pilot, PRIOR_LUMPED_PARAMETERS, start_side="right", options=options,
                      initial_state={"theta_deg": list(np.degrees(run.theta0_rad[index])),
                                     "thetadot_deg_s": list(np.degrees(run.thetadot0_rad[index]))},
                      output_dt_s=0.001)
    d = result.to_dict()
    t = np.asarray(d["trajectory"]["t_s"])
    theta = np.asarray(d["trajectory"]["theta_deg"])
    out = []
    for event, swing_side in ((1, 1), (3, 0)):  # from the right toe-off: right swings first
        t_event = d["events_s"][event]
        j = int(np.searchsorted(t, t_event - 1e-9)) - 1
        out.append(_ankle_ahead_of_hip_m(pilot, theta[j], swing_side))
    return out


@pytest.fixture(scope="module")
def grids(pilot):
    return {
        "default": run_sensitivity_grid(pilot, PRIOR_LUMPED_PARAMETERS),
        "guarded": run_sensitivity_grid(pilot, PRIOR_LUMPED_PARAMETERS, options=GUARDED),
    }


def test_with_the_guard_every_landing_is_ahead_of_the_hip(pilot, grids) -> None:
    rng = np.random.default_rng(3)
    for name, options in (("default", ModelOptions()), ("guarded", GUARDED)):
        complete = np.flatnonzero(grids[name].complete)
        sample = rng.choice(complete, size=25, replace=False)
        positions = np.array([_landings_ahead_of_hip_m(pilot, grids[name], i, options)
                              for i in sample])
        if name == "guarded":
            # 1 ms output samples: the ankle moves about 3 mm per sample at heel strike
            assert positions.min() > -0.005, positions.min()
        else:  # the default admits landings under and behind the body (the grid's shuffles)
            assert (positions < -0.05).any()


def test_the_guard_removes_the_shuffles_and_keeps_the_plausible_gaits(grids) -> None:
    default, guarded = grids["default"], grids["guarded"]
    assert guarded.complete.sum() < default.complete.sum()
    # the gaits in the plausible bands survive (measured 162 of 163, docs/model.md 5.1)
    assert guarded.plausible.sum() >= 0.95 * default.plausible.sum()
    share = lambda run: run.plausible.sum() / run.complete.sum()  # noqa: E731
    assert share(guarded) > 1.5 * share(default)


def test_the_guard_leaves_a_walking_gait_unchanged(pilot) -> None:
    """The pilot's periodic no-AFO gait (the defaults) lands ahead of the hip: the same cycle
    either way."""
    found = find_periodic_state(pilot, DEFAULT_LUMPED_PARAMETERS)
    assert found.global_error < 1.0
    runs = [simulate(pilot, DEFAULT_LUMPED_PARAMETERS, initial_state=found.initial_state,
                     options=options).to_dict() for options in (ModelOptions(), GUARDED)]
    assert runs[0]["status"] == runs[1]["status"] == "complete"
    assert runs[1]["events_s"] == pytest.approx(runs[0]["events_s"], abs=1e-12)
    assert runs[1]["global_error"] == pytest.approx(runs[0]["global_error"], abs=1e-9)


def test_an_unknown_guard_is_rejected_by_name() -> None:
    with pytest.raises(InputError) as err:
        ModelOptions(heel_strike_guard="ahead_of_toe")
    assert err.value.problems[0].field == "heel_strike_guard"
