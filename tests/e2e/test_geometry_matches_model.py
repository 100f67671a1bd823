"""The stick figure the dashboard draws (frontend/js/gait/geometry.js) is the model's own body
geometry (app.model.kinematics.body_points) at random states, to 1e-9 m."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np

from app.model.anthropometry import anthropometry_from_stature
from app.model.kinematics import body_points

SCRIPT = Path(__file__).resolve().parent / "js" / "body_points.mjs"


def test_dashboard_geometry_equals_model_body_points():
    node = shutil.which("node")
    assert node, "node is needed for the dashboard's geometry test"
    rng = np.random.default_rng(11)
    for stature, mass, sex in ((1.78, 68.4, "male"), (1.55, 52.0, "female")):
        anthropometry = anthropometry_from_stature(stature, mass, sex)
        thetas = rng.uniform([-40, -5, -30] * 2, [40, 80, 30] * 2, size=(25, 6))
        hips = np.column_stack([rng.uniform(-1, 2, 25), rng.uniform(0.6, 1.0, 25)])
        states = [{"theta": t.tolist(), "hip": h.tolist()}
                  for t, h in zip(thetas, hips, strict=True)]
        payload = {"anthropometry": anthropometry.to_dict(), "states": states}
        done = subprocess.run([node, str(SCRIPT)], input=json.dumps(payload), capture_output=True,
                              text=True, check=True, timeout=60)
        drawn = json.loads(done.stdout)
        expected = body_points(anthropometry, thetas, hips)
        for name, points in expected.items():
            ours = np.array([d[name] for d in drawn])
            np.testing.assert_allclose(ours, points, atol=1e-9, err_msg=name)
