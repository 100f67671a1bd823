"""The pilot subject (Table 2-1, measured links: tests/data/pilot_anthropometry.json) scaled to
other sizes, as the IMU round-trip bench and the model tests use it."""

from __future__ import annotations

import json
from pathlib import Path

DATA = Path(__file__).resolve().parent / "data"
SCALED = ("upper_leg_m", "lower_leg_m", "ankle_height_m", "heel_length_m", "forefoot_m",
          "midfoot_m", "stature_m")
"""The lengths scaled; the foot and toe lengths are dropped so that they follow from these."""


def scaled_pilot(scale: float) -> dict:
    """The pilot's anthropometry document with every length of :data:`SCALED` times ``scale``
    (rounded to 0.1 mm) and the masses kept."""
    a = json.loads((DATA / "pilot_anthropometry.json").read_text())
    for key in SCALED:
        a[key] = round(a[key] * scale, 4)
    a.pop("foot_length_m", None)
    a.pop("toe_length_m", None)
    return a
