"""Evidence for ``app.analysis.whatif.CROSS_CHECK_STEPS`` (docs/model.md 5.9): for default
what-if sweeps of four bodies, AFO left and right, every pair of periodic neighbours is
cross-checked (the rule switched off) and each pair's state distance in search steps is printed
beside whether another periodic gait was found across it.

    .venv/bin/python scripts/whatif_cross_check_probe.py
"""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.analysis import whatif
from app.model.anthropometry import anthropometry_from_stature, pilot_subject


def main() -> None:
    rule = whatif.CROSS_CHECK_STEPS
    whatif.CROSS_CHECK_STEPS = -1.0  # every periodic neighbour pair
    bodies = {"pilot": pilot_subject(),
              "female 1.60 m": anthropometry_from_stature(1.60, 55.0, "female"),
              "male 1.78 m": anthropometry_from_stature(1.78, 68.4, "male"),
              "male 1.90 m": anthropometry_from_stature(1.90, 90.0, "male")}
    n_pairs = n_found = n_checked = n_caught = 0
    for name, a in bodies.items():
        for side in ("left", "right"):
            doc = whatif.run_whatif(a, None, afo_side=side, include_trajectory=False,
                                    workers=2)
            results = doc["results"]
            across = {frozenset((o["k_afo"], o["seeded_from_k_afo"]))
                      for o in doc["alternative_gaits"]}
            print(f"{name}, AFO {side}: {sum(r['periodic'] for r in results)}/9 periodic")
            for r, s in itertools.pairwise(results):
                if not (whatif._checkable(r) and whatif._checkable(s)):
                    continue
                steps = whatif._state_steps(a, None, r, s)
                found = frozenset((r["k_afo"], s["k_afo"])) in across
                n_pairs += 1
                n_found += found
                n_checked += steps > rule
                n_caught += found and steps > rule
                print(f"  {r['k_afo']:g}-{s['k_afo']:g} Nm/deg: {steps:.2f} steps apart"
                      + (", another gait found across" if found else ""))
    print(f"every pair checked: another gait across {n_found} of {n_pairs} pairs; the rule "
          f"(> {rule:g} steps) checks {n_checked} pairs and finds {n_caught} of the {n_found}")


if __name__ == "__main__":
    main()
