"""Evidence for the what-if's spreads (``search.periodic_spread``) and its ``decisive`` flag
(docs/model.md 5.10): default 9-point sweeps of four bodies, AFO left and right, and a
patient's sweep (fitted parameters adapted minimally), each point's spread over the periodic
states around its gait (``spread_probe``), and for each of the four objectives whether the
recommendation is decisive (the cross-check's other periodic gaits, with their own spreads,
weighed with the points). Writes ``docs/figures/whatif_spread.json``.

    .venv/bin/python scripts/whatif_spread_probe.py
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.analysis.whatif import DEFAULT_BLEND, OBJECTIVES, recommend, run_whatif  # noqa: E402
from app.model.anthropometry import anthropometry_from_stature, pilot_subject  # noqa: E402
from app.model.parameters import LumpedParameters  # noqa: E402


def main() -> None:
    bodies = {"pilot": pilot_subject(),
              "female 1.60 m": anthropometry_from_stature(1.60, 55.0, "female"),
              "male 1.78 m": anthropometry_from_stature(1.78, 68.4, "male"),
              "male 1.90 m": anthropometry_from_stature(1.90, 90.0, "male")}
    # a patient's what-if: the fitted parameters of bench/bench_search.py, adapted minimally
    fitted = LumpedParameters(k_112=132.1, k_122=20.2, r_132=1.49, k_113=26.3, k_123=3.85,
                              k_212=140.5, k_222=19.9, r_232=1.43, k_213=20.5, k_223=7.73)
    sweeps = [(name, a, side, None, "none") for name, a in bodies.items()
              for side in ("left", "right")]
    sweeps.append(("male 1.78 m, fitted", bodies["male 1.78 m"], "left", fitted, "minimal"))
    out = []
    for name, a, side, params, adaptation in sweeps:
        t = time.perf_counter()
        doc = run_whatif(a, params, afo_side=side, include_trajectory=False, workers=2,
                         adaptation=adaptation)
        seconds = time.perf_counter() - t
        results = doc["results"]
        points = []
        for r in results:
            spread = (r.get("search") or {}).get("periodic_spread")
            points.append({"k_afo": r["k_afo"], "periodic": r["periodic"],
                           "global_error": r["global_error"],
                           "si_step_length_pct": r["gait"]["si_step_length_pct"],
                           "si_swing_time_pct": r["gait"]["si_swing_time_pct"],
                           "walking_speed_m_s": r["gait"]["walking_speed_m_s"],
                           "periodic_spread": spread})
            if r["periodic"] and spread:
                print(f"{name}, AFO {side}, {r['k_afo']:g}: n {spread['n_states']}, SI step "
                      f"{r['gait']['si_step_length_pct']:.1f} "
                      f"({spread['si_step_length_pct'][0]:.1f}-"
                      f"{spread['si_step_length_pct'][1]:.1f}), SI swing "
                      f"{r['gait']['si_swing_time_pct']:.1f} "
                      f"({spread['si_swing_time_pct'][0]:.1f}-"
                      f"{spread['si_swing_time_pct'][1]:.1f}), speed "
                      f"{r['gait']['walking_speed_m_s']:.3f} "
                      f"({spread['walking_speed_m_s'][0]:.3f}-"
                      f"{spread['walking_speed_m_s'][1]:.3f})")
        recs = {}
        for objective in OBJECTIVES:
            rec = recommend(results, objective, dict(DEFAULT_BLEND),
                            alternatives=doc["alternative_gaits"])
            recs[objective] = {"k_afo": rec["k_afo"], "decisive": rec.get("decisive"),
                               "comparable_k_afo": rec.get("comparable_k_afo")}
            print(f"{name}, AFO {side}: {objective} -> {rec['k_afo']}, decisive "
                  f"{rec.get('decisive')}, comparable {rec.get('comparable_k_afo')}")
        # the cross-check's other periodic gaits, each with its own spread (weighed in decisive)
        others = [{"k_afo": o["k_afo"], "seeded_from_k_afo": o["seeded_from_k_afo"],
                   "point_periodic": o["point_periodic"], "global_error": o["global_error"],
                   "si_step_length_pct": o["gait"]["si_step_length_pct"],
                   "si_swing_time_pct": o["gait"]["si_swing_time_pct"],
                   "walking_speed_m_s": o["gait"]["walking_speed_m_s"],
                   "periodic_spread": o["search"].get("periodic_spread")}
                  for o in doc["alternative_gaits"]]
        out.append({"body": name, "afo_side": side, "adaptation": adaptation,
                    "seconds": seconds, "points": points, "alternative_gaits": others,
                    "recommendations": recs})
    path = ROOT / "docs/figures/whatif_spread.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {path.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
