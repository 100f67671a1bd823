"""What an ideal AFO-side IMU measures of a cycle the forward model walked (shared by the
inverse-mode tests)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from app.model.anthropometry import anthropometry_from_stature
from app.model.cycle import simulate
from app.model.inverse import LUMPED_NAMES, CycleTargets, ModelEvaluator
from app.model.parameters import LumpedParameters, prior_lumped_parameters

WALKING_STATE = Path(__file__).parent / "data" / "walking_initial_state.json"
"""A state from which the 1.78 m 68.4 kg male (ratios) walks a cycle at the model defaults with
a 3.4 N m/deg AFO on the left, from the left toe-off."""


def walking_cycle(*, k_afo_nm_per_deg: float = 3.4,
                  output_dt_s: float = 0.005) -> tuple[Any, dict, dict[str, float]]:
    """The anthropometry, the ``simulate`` document (with the trajectory) and the lumped
    parameters of the cycle walked from :data:`WALKING_STATE` under the inverse mode's prior
    for this body (``prior_lumped_parameters``: the pilot's scaled by similarity, what
    ``afogait synth`` draws its cycles around)."""
    anth = anthropometry_from_stature(1.78, 68.4, "male")
    params = prior_lumped_parameters(anth).to_dict()
    res = simulate(anth, LumpedParameters.from_dict(params), k_afo_nm_per_deg=k_afo_nm_per_deg,
                   afo_side="left", start_side="left",
                   initial_state=json.loads(WALKING_STATE.read_text()), output_dt_s=output_dt_s)
    assert res.complete, "the stored walking state no longer walks at the model defaults"
    return anth, res.to_dict(), params


def ideal_measurement(anthropometry: Any, doc: dict, lumped: dict[str, float], *,
                      k_afo_nm_per_deg: float, index: int = 0,
                      contralateral: bool = False,
                      mid_support: bool = False) -> dict[str, Any]:
    """From a ``simulate`` document of a cycle started at the left (AFO-side) toe-off, with
    the trajectory: its Eq. 3-15 vector ``x`` (with ``lumped``), the :class:`CycleTargets`
    an ideal IMU measures (the t1 rate as the default ``hs_rate_mode`` defines it: the mean
    of the kernel's shank rates either side of the heel-strike impact; the trajectory holds
    only the after side) and that after-side rate ``post_rate_t1``.

    ``contralateral``: the targets also carry the seventh and eighth constraints (the last
    double stance t4 - t3 and the AFO shank's pitch at t3), and every value after t0 is the
    evaluator's own at its events (the t2 state at the toe-off event itself, not the
    trajectory's last sample); ``mid_support`` (with ``contralateral``) adds the ninth, the AFO
    shank's pitch halfway from t1 to t3."""
    t0, t1, _, t3, t4 = doc["events_s"]
    t = np.asarray(doc["trajectory"]["t_s"])
    th = np.asarray(doc["trajectory"]["theta_deg"])
    thd = np.asarray(doc["trajectory"]["thetadot_deg_s"])
    i1 = int(np.searchsorted(t, t1 - 1e-9))  # first sample at t1: just after the impact
    pitch, rate = th[:, 1] - th[:, 0], thd[:, 1] - thd[:, 0]
    s = doc["initial_state"]
    x = np.array([s["theta_deg"][0], s["theta_deg"][2], s["thetadot_deg_s"][0],
                  s["thetadot_deg_s"][2], *(lumped[n] for n in LUMPED_NAMES)])
    angles = (pitch[0], pitch[i1], pitch[-1])
    provisional = CycleTargets(t1 - t0, t4 - t1, angles, (rate[0], rate[i1], rate[-1]))
    _, hs, _ = ModelEvaluator(anthropometry, provisional, k_afo_nm_per_deg=k_afo_nm_per_deg,
                              afo_side="left").raw(x[None, :])
    r1 = float(np.degrees(0.5 * (hs[0, 1] + hs[0, 3])))
    targets = CycleTargets(t1 - t0, t4 - t1, angles, (rate[0], r1, rate[-1]), index=index)
    if contralateral:
        probe = CycleTargets(t1 - t0, t4 - t1, angles, targets.shank_pitch_rate_deg_s,
                             double_stance_2_s=t4 - t3, shank_pitch_contralateral_hs_deg=0.0,
                             shank_pitch_mid_support_deg=0.0)
        f = ModelEvaluator(anthropometry, probe, k_afo_nm_per_deg=k_afo_nm_per_deg,
                           afo_side="left")(x[None, :])
        assert f.complete[0], "the cycle does not complete from its own state"
        targets = CycleTargets(t1 - t0, t4 - t1, (pitch[0], f.features[0, 2], f.features[0, 4]),
                               (rate[0], f.features[0, 3], f.features[0, 5]), index=index,
                               double_stance_2_s=t4 - t3,
                               shank_pitch_contralateral_hs_deg=float(f.features[0, 7]),
                               shank_pitch_mid_support_deg=(float(f.features[0, 8])
                                                            if mid_support else None))
    return {"targets": targets, "x": x, "post_rate_t1": float(rate[i1])}


def truth_walk(truth: dict, t_toe_off_s: float, anthropometry: Any, *,
               k_afo_nm_per_deg: float) -> tuple[dict, dict] | None:
    """The ``afogait synth`` truth cycle whose toe-off is within 0.1 s of ``t_toe_off_s`` and
    its re-simulated ``simulate`` document (1 ms trajectory; AFO and start on the left), or
    None when no truth cycle is that near."""
    times = np.array([c["t_toe_off_s"] for c in truth["cycles"]])
    k = int(np.argmin(np.abs(times - t_toe_off_s)))
    if abs(times[k] - t_toe_off_s) > 0.1:
        return None
    true = truth["cycles"][k]
    res = simulate(anthropometry, LumpedParameters.from_dict(true["lumped_parameters"]),
                   k_afo_nm_per_deg=k_afo_nm_per_deg, afo_side="left", start_side="left",
                   initial_state=true["initial_state"], output_dt_s=0.001)
    return true, res.to_dict()


def left_shank_pitch_at(doc: dict, at_s: float) -> float:
    """The left (AFO) shank's pitch (knee - hip, deg) of a ``simulate`` document at ``at_s``."""
    t = np.asarray(doc["trajectory"]["t_s"])
    th = np.asarray(doc["trajectory"]["theta_deg"])
    return float(np.interp(at_s, t, th[:, 1] - th[:, 0]))
