"""Why the previous default model (``ModelOptions.plastic_walker()``) has no periodic gait
(E <= 3) for the pilot: four probes.

1. Newton-type fixed-point solve: Levenberg-Marquardt on the 12 error-vector components
   (deg, and deg/s x f = 0.1 s, so that the sum of squares matches Eq. 2-22's weighting) over
   the 6 reduced initial-state variables, from the best states of the fast search's coarse
   batch, default parameters.
2. Joint calibration: the same residuals over the 6 initial-state variables AND the model's
   free constants (k_i12, k_i22, r_i32, k_i13, k_i23 for both sides, the swing-knee rest
   angle, the push-off fade angle), bounded, lightly regularised towards the defaults. If a
   periodic gait existed anywhere near the defaults for this model structure, this would find
   an E far below the fixed-parameter one.
3. The cliff: E along each initial-state coordinate around the best state of probe 1, where
   it meets states the model rejects (inf: Eq. 2-16* infeasible or a failed cycle).
4. (``--global``) Global searches that need no smoothness: scipy's differential evolution over
   the initial state (default constants), and over the initial state and the seven constants
   together (both vectorised through the compiled batch; the joint one takes ~15 min).

Writes docs/figures/periodicity_probe.json; docs/model.md section 6 quotes it.

    .venv/bin/python scripts/model_periodicity_probe.py
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import differential_evolution, least_squares

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.model import dynamics as D  # noqa: E402, N812
from app.model import kernel as K  # noqa: E402, N812
from app.model.anthropometry import pilot_subject  # noqa: E402
from app.model.gait import F_GLOBAL_ERROR_S  # noqa: E402
from app.model.parameters import LumpedParameters, ModelOptions  # noqa: E402
from app.model.params_vector import parameter_vector  # noqa: E402
from app.model.search import FAST_COARSE_STATES, REDUCED_NAMES, SEARCH_BOX  # noqa: E402
from app.model.state import chapter2_arrays  # noqa: E402

OUT = ROOT / "docs" / "figures" / "periodicity_probe.json"
STATE_SCALE = np.array([1.0, 1.0, 1.0, 10.0, 10.0, 10.0])
LO = np.array([b[0] for b in SEARCH_BOX])
HI = np.array([b[1] for b in SEARCH_BOX])
CONSTANT_NAMES = ("k_i12", "k_i22", "r_i32", "k_i13", "k_i23", "swing_knee_rest_deg",
                  "push_off_fade_deg")
CONSTANT_SCALE = np.array([20.0, 5.0, 0.3, 5.0, 2.0, math.radians(10), math.radians(10)])
CONSTANT_LO = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, math.radians(5)])
CONSTANT_HI = np.array([400.0, 200.0, 4.0, 200.0, 100.0, math.radians(60), math.radians(45)])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--global", dest="global_search", action="store_true",
                    help="also run the differential-evolution probes (slow)")
    args = ap.parse_args()
    a = pilot_subject()
    P0 = parameter_vector(a, LumpedParameters(), k_afo_nm_per_deg=0.0, afo_side="none",
                          options=ModelOptions.plastic_walker())
    c0 = np.array([P0[D.P_K + i] for i in range(5)] + [P0[D.P_KNEEREST], P0[D.P_FADE]])

    def with_constants(c: np.ndarray) -> np.ndarray:
        P = P0.copy()
        for s in range(2):
            P[D.P_K + 5 * s:D.P_K + 5 * s + 5] = c[:5]
        P[D.P_KNEEREST], P[D.P_FADE] = c[5], c[6]
        return P

    def residuals(X: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        TH, THD, ok = chapter2_arrays(a, *X.T, start_side="right")
        RES = np.zeros((len(X), K.NRES))
        K.run_batch(P, TH, THD, 1, RES)
        d = np.degrees(RES[:, K.R_TH_END:K.R_TH_END + 6] - TH)
        dd = np.degrees(RES[:, K.R_THD_END:K.R_THD_END + 6] - THD)
        R = np.hstack([d, F_GLOBAL_ERROR_S * dd])
        R[(RES[:, K.R_STATUS] != 1.0) | ~ok] = 100.0
        return R, RES

    def global_error(r: np.ndarray) -> float:
        return float(np.linalg.norm(r[:6]) + np.linalg.norm(r[6:]))

    def describe(x: np.ndarray, r: np.ndarray, res: np.ndarray) -> dict:
        return {
            "global_error": round(global_error(r), 2),
            "reduced_state": dict(zip(REDUCED_NAMES, np.round(x, 2).tolist(), strict=True)),
            "e_theta_deg": np.round(r[:6], 2).tolist(),
            "e_thetadot_deg_s": np.round(r[6:] / F_GLOBAL_ERROR_S, 1).tolist(),
            "swing_time_right_s": round(float(res[K.R_T + 1]), 3),
            "double_stance_1_s": round(float(res[K.R_T + 2] - res[K.R_T + 1]), 3),
            "cycle_time_s": round(float(res[K.R_T + 4]), 3),
            "step_length_m": np.round(res[K.R_SL:K.R_SL + 2], 3).tolist(),
        }

    t0 = time.perf_counter()
    R, _ = residuals(FAST_COARSE_STATES, P0)
    E = np.array([global_error(r) for r in R])
    starts = [FAST_COARSE_STATES[i] for i in np.argsort(E, kind="stable")[:4]]
    report: dict = {"subject": "pilot (Table 2-1, measured)", "k_afo_nm_per_deg": 0.0}

    # 1. fixed-point solve, default constants
    fixed = []
    for x0 in starts:
        def fun(z: np.ndarray) -> np.ndarray:
            return residuals(np.clip(z * STATE_SCALE, LO, HI)[None], P0)[0][0]

        sol = least_squares(fun, x0 / STATE_SCALE, method="lm", max_nfev=300, diff_step=1e-3)
        x = np.clip(sol.x * STATE_SCALE, LO, HI)
        r, res = residuals(x[None], P0)
        fixed.append({"start": x0.tolist(), **describe(x, r[0], res[0])})
    report["fixed_point_lm"] = fixed
    best = min(fixed, key=lambda d: d["global_error"])
    x_best = np.array(list(best["reduced_state"].values()))

    # 2. joint calibration of the initial state and the model's constants
    joint = []
    zlo = np.concatenate([LO / STATE_SCALE, (CONSTANT_LO - c0) / CONSTANT_SCALE])
    zhi = np.concatenate([HI / STATE_SCALE, (CONSTANT_HI - c0) / CONSTANT_SCALE])
    for x0 in starts[:2]:
        def fun_joint(z: np.ndarray) -> np.ndarray:
            c = c0 + z[6:] * CONSTANT_SCALE
            r = residuals((z[:6] * STATE_SCALE)[None], with_constants(c))[0][0]
            return np.concatenate([r, 0.02 * z[6:]])

        z0 = np.clip(np.concatenate([x0 / STATE_SCALE, np.zeros(7)]), zlo + 1e-9, zhi - 1e-9)
        sol = least_squares(fun_joint, z0, method="trf", bounds=(zlo, zhi), max_nfev=300,
                            diff_step=1e-3)
        x = sol.x[:6] * STATE_SCALE
        c = c0 + sol.x[6:] * CONSTANT_SCALE
        r, res = residuals(x[None], with_constants(c))
        shown = np.concatenate([c[:5], np.degrees(c[5:])])
        joint.append({"start": x0.tolist(), **describe(x, r[0], res[0]),
                      "constants": dict(zip(CONSTANT_NAMES, np.round(shown, 2).tolist(),
                                            strict=True))})
    report["joint_calibration"] = joint

    # 3. the cliff around the best fixed-parameter state
    cliff = {}
    for j, name in enumerate(REDUCED_NAMES):
        step = 0.1 if j < 3 else 1.0
        X = np.tile(x_best, (11, 1))
        X[:, j] += step * np.arange(-5, 6)
        Rj, _ = residuals(X, P0)
        cliff[name] = {"step": step,
                       "global_error": [round(global_error(r), 2) if r[0] != 100.0 else None
                                        for r in Rj]}
    report["cliff"] = cliff

    # 4. global searches (no smoothness needed)
    if args.global_search:
        def batch_e(X: np.ndarray, P: np.ndarray) -> np.ndarray:
            R, _ = residuals(X, P)
            return np.array([global_error(r) for r in R])

        de = differential_evolution(lambda Z: batch_e(Z.T, P0), SEARCH_BOX, popsize=20,
                                    maxiter=120, vectorized=True, updating="deferred",
                                    seed=1, polish=False, tol=1e-8, mutation=(0.5, 1.0),
                                    recombination=0.9)
        r, res = residuals(de.x[None], P0)
        report["global_state_de"] = {"generations": int(de.nit),
                                     **describe(de.x, r[0], res[0])}

        def joint_e(Z: np.ndarray) -> np.ndarray:
            out = np.empty(Z.shape[1])
            for i, z in enumerate(Z.T):
                c = np.concatenate([z[6:11], np.radians(z[11:])])
                out[i] = batch_e(z[None, :6], with_constants(c))[0]
            return out

        bounds = [*SEARCH_BOX, (0, 200), (0, 200), (0, 3), (0, 200), (0, 100), (0, 60),
                  (5, 40)]
        dj = differential_evolution(joint_e, bounds, popsize=15, maxiter=150, vectorized=True,
                                    updating="deferred", seed=2, polish=False, tol=1e-8,
                                    mutation=(0.5, 1.0), recombination=0.9)
        c = np.concatenate([dj.x[6:11], np.radians(dj.x[11:])])
        r, res = residuals(dj.x[None, :6], with_constants(c))
        report["global_joint_de"] = {
            "generations": int(dj.nit), **describe(dj.x[:6], r[0], res[0]),
            "constants": dict(zip(CONSTANT_NAMES, np.round(dj.x[6:], 2).tolist(), strict=True))}
    report["wall_time_s"] = round(time.perf_counter() - t0, 1)
    OUT.write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps({k: v for k, v in report.items() if k != "cliff"}, indent=1))
    print(f"wrote {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
