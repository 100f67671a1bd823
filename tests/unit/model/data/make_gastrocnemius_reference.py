"""Write gastrocnemius_off_reference.npz: the pilot's three Table 2-7 cycles as the kernel ran them
before ``ModelOptions.gastrocnemius_knee_ratio`` existed, the reference of
tests/unit/model/test_gastrocnemius.py (the option at 0 must change no bit of them).

Generated once with the model of commit 6a8e0cc (before the option), from a copy of that commit:

    git archive 6a8e0cc app tests | tar -x -C /tmp/before
    (cd /tmp/before && PYTHONPATH=. /work/main/.venv/bin/python \\
        tests/unit/model/data/make_gastrocnemius_reference.py)

and the npz copied here. A later change of the model that moves these cycles on purpose
regenerates it with this script (then it pins that change's model).

States: the fast search's periodic states of docs/figures/model_report.json (2026-12-24) at 0 /
3.4 / 6.9 N m/deg, AFO on the left, cycle from the right toe-off, default options; for each the
kernel's result vector and the recorded trajectory arrays of ``run_cycle``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.model import kernel as K  # noqa: N812
from app.model.anthropometry import pilot_subject
from app.model.parameters import DEFAULT_LUMPED_PARAMETERS, ModelOptions
from app.model.params_vector import parameter_vector

OUT = Path(__file__).with_name("gastrocnemius_off_reference.npz")

CONDITIONS = {  # name: (k_AFO N m/deg, theta_deg, thetadot_deg_s) at the right toe-off
    "k0": (0.0, [6.9771553983992955, 0.0, -6.9771553983992955, -11.709162340632119,
                 31.941929627673552, -18.837507447138623],
           [-41.89034276367028, 0.0, 41.89034276367028, 359.2021626115695, 497.3739482632093,
            -614.9581466258295]),
    "k3.4": (3.4, [1.5332697856950819, 0.0, -1.5332697856950819, -12.712812886789845,
                   29.30622171555942, -18.900272309113237],
             [-56.71985936707762, 0.0, 56.71985936707762, 329.1494129156175, 492.1288320326841,
              -544.1647694891459]),
    "k6.9": (6.9, [3.4823929172357126, 0.0, -3.4823929172357126, -15.983368721938442,
                   24.955713933998986, -18.984376547579767],
             [-63.63606581316484, 0.0, 63.63606581316484, 324.5061040337836, 514.6551738827595,
              -473.2415415733188]),
}
REC_NAMES = ("t", "th", "thd", "hip", "phase", "f")


def afo_side(k_afo: float) -> str:
    return "left" if k_afo > 0.0 else "none"


def record(P: np.ndarray, theta_deg, thetadot_deg_s) -> dict[str, np.ndarray]:
    """One recorded forward pass from the right toe-off: the result vector and the recorded
    arrays of ``run_cycle`` (up to the number of records)."""
    options = ModelOptions()
    nmax = int(4 * options.max_phase_time_s / options.dt_s) + 400
    arrays = {"t": np.zeros(nmax), "th": np.zeros((nmax, 6)), "thd": np.zeros((nmax, 6)),
              "hip": np.zeros((nmax, 2)), "phase": np.zeros(nmax, np.int64),
              "f": np.zeros((nmax, 2))}
    res = np.zeros(K.NRES)
    K.run_cycle(P, np.radians(np.asarray(theta_deg, float)),
                np.radians(np.asarray(thetadot_deg_s, float)), 1, *(arrays[n] for n in REC_NAMES),
                res)
    n = int(res[K.R_NREC])
    return {"res": res, **{name: a[:n] for name, a in arrays.items()}}


def main() -> None:
    pilot = pilot_subject()
    out: dict[str, np.ndarray] = {}
    for name, (k, th, thd) in CONDITIONS.items():
        P = parameter_vector(pilot, DEFAULT_LUMPED_PARAMETERS, k_afo_nm_per_deg=k,
                             afo_side=afo_side(k), options=ModelOptions())
        for key, value in record(P, th, thd).items():
            out[f"{name}/{key}"] = value
    np.savez_compressed(OUT, **out)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
