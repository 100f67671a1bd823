"""Regenerate tests/data/pilot_afo_left_initial_state.json from the model's periodic search.

The synth tests and benches start the pilot (Table 2-1, measured) with a 3.4 Nm/deg AFO on the
left from this state (under the synthesiser's PRIOR_LUMPED_PARAMETERS) so they need not run
the search; rerun this script whenever the model or that prior changes.
"""

from __future__ import annotations

import json
from pathlib import Path

from app.model.anthropometry import Anthropometry
from app.model.parameters import PRIOR_LUMPED_PARAMETERS
from app.model.search import find_periodic_state

DATA = Path(__file__).resolve().parents[1] / "tests" / "data"


def main() -> None:
    body = json.loads((DATA / "pilot_anthropometry.json").read_text())
    anthropometry = Anthropometry.from_dict(body)
    found = find_periodic_state(anthropometry, PRIOR_LUMPED_PARAMETERS, k_afo_nm_per_deg=3.4,
                                afo_side="left", start_side="left")
    state = found.initial_state
    out = {"theta_deg": list(state.theta_deg), "thetadot_deg_s": list(state.thetadot_deg_s)}
    (DATA / "pilot_afo_left_initial_state.json").write_text(json.dumps(out))
    print(f"E = {found.global_error:.3g} (periodic: {found.periodic})")


if __name__ == "__main__":
    main()
