"""The dashboard is honest about the forward model's known limits (docs/model.md section 6)
wherever it animates a model gait: the swing foot below the ground is drawn in the warning
colour and captioned with its depth (from the trajectory of known geometry, or from the
forward result's diagnostics where the payload carries them), nothing is said when the foot
clears the ground, an infeasible cycle and a non-periodic gait say what they are. Headless
Chromium against the in-memory API (tests/e2e/mock_api.py, routes overridden here), and the
drawn depth against the real forward model's own diagnostic."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from playwright.sync_api import expect

from app.model.anthropometry import pilot_subject
from app.model.cycle import default_initial_state, simulate
from app.model.search import PERIODIC_E_MAX
from tests.e2e import fixtures
from tests.e2e.browser import assert_controls_labelled, assert_text_contrast, screenshot
from tests.e2e.mock_api import MockApi, example_clinic
from tests.e2e.test_dashboard_mocked import open_dashboard

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]
PENETRATION_JS = Path(__file__).resolve().parent / "js" / "swing_penetration.mjs"
A = fixtures.ANTHROPOMETRY  # thigh 0.41, shank 0.40, ankle 0.07 m, foot 0.22 (heel 0.05) m
LEG_M = A["upper_leg_m"] + A["lower_leg_m"] + A["ankle_height_m"]
TAIL = " Step lengths and times are still computed from the feet's positions at heel strike."


def plantarflexed_swing(peak_deg: float, swing_angles: list[float] | None = None) -> dict:
    """0.4 s of right swing, then 0.1 s of double stance, sampled every 10 ms, the hip at leg
    height over the left foot (straight leg, flat on the ground). The right leg hangs straight
    with its ankle plantarflexed by peak_deg * sin(pi t / 0.4), so at mid-swing (0.2 s) its toe
    is 0.17 sin(a) - 0.07 (1 - cos(a)) below the ground; `swing_angles` (hip, knee, ankle)
    replace that leg's angles during the swing."""
    t_s, theta, phase, hip = [], [], [], []
    for i in range(51):
        t = i / 100
        swing = t <= 0.4 + 1e-9
        a = peak_deg * math.sin(math.pi * t / 0.4) if swing else 0.0
        t_s.append(t)
        theta.append([0.0, 0.0, 0.0, *(swing_angles if swing and swing_angles else [0, 0, -a])])
        phase.append("swing_right" if swing else "double_stance_right_front")
        hip.append([1.2 * t, LEG_M])
    return {
        "t_s": t_s,
        "theta_deg": theta,
        "thetadot_deg_s": [[0.0] * 6 for _ in t_s],
        "phase": phase,
        "hip_xy_m": hip,
    }


def toe_depth_mm(peak_deg: float) -> float:
    a = math.radians(peak_deg)
    return 1000 * (0.17 * math.sin(a) - 0.07 * (1 - math.cos(a)))


CLEARING = [20.0, 40.0, 20.0]  # hip 20, knee 40 deg, foot flat: the swing foot 49 mm up


class TrajectoryApi(MockApi):
    """The mock API with the session's cycle trajectories of a test's choosing, and their
    forward pass's ``diagnostics`` (None: a cycle stored before results kept them)."""

    def __init__(self, trajectory: dict, diagnostics: dict | None = None) -> None:
        super().__init__()
        self.cycle_trajectory = trajectory
        self.cycle_diagnostics = diagnostics

    def routes(self):
        def trajectory(sid, i, **_):
            return 200, {
                "session_id": sid,
                "index": int(i),
                "trajectory": self.cycle_trajectory,
                "anthropometry": A,
                "start_side": "right",
                "afo_side": "left",
                "diagnostics": self.cycle_diagnostics,
            }

        return [(r"GET sessions/([\w-]+)/cycles/(\d+)/trajectory", trajectory), *super().routes()]


def clinic_with(
    trajectory: dict, diagnostics: dict | None = None
) -> tuple[TrajectoryApi, list[dict]]:
    api = TrajectoryApi(trajectory, diagnostics)
    ana = api.add_patient("Ana Example", "MRN-001")
    afo = api.add_afo(ana["id"], "Carbon AFO", 3.4)
    device = api.add_device(ana["id"], afo["id"], "IMU-0001")
    return api, [api.add_session(device, day) for day in (0, 5)]


WARNING_PIXELS_JS = """(canvas) => {
  // the warning colour #c0007a (and its 40 % fill): red high, green low, blue present; the
  // legs are blue (#1a5fb4) and orange (#c64600, no blue), the ground grey
  const d = canvas.getContext('2d').getImageData(0, 0, canvas.width, canvas.height).data;
  let n = 0;
  for (let i = 0; i < d.length; i += 4) {
    if (d[i] > 150 && d[i + 1] < 120 && d[i + 2] > 90 && d[i] - d[i + 1] > 80) n += 1;
  }
  return n;
}"""


def warning_pixels(page, canvas) -> int:
    return canvas.evaluate(WARNING_PIXELS_JS)


def open_session(page, base, api, session) -> None:
    open_dashboard(page, base, api)
    page.goto(f"{base}/#/sessions/{session['id']}")
    page.locator(".gait-viewer canvas.stick-figure").wait_for()


def test_a_swing_toe_below_the_ground_is_drawn_and_captioned_with_its_depth(
    watched_page, static_frontend
):
    page, watch = watched_page
    assert round(toe_depth_mm(7.0)) == 20  # 20.20 mm at mid-swing
    api, sessions = clinic_with(plantarflexed_swing(7.0))
    open_session(page, static_frontend, api, sessions[0])
    note = page.get_by_test_id("model-limitation")
    expect(note).to_have_text(
        "Model limitation: the swing toe passes 20 mm below the floor at mid-swing (the model "
        "has no toe-clearance mechanism)." + TAIL
    )
    # a cycle stored before its result kept the diagnostics: the route says null
    assert note.get_attribute("data-source") == "trajectory"
    assert note.get_attribute("role") == "note"
    canvas = page.locator(".gait-viewer canvas.stick-figure")
    scrub = page.get_by_label("Cycle 0 predicted gait: time in the cycle (s)")
    scrub.fill("0.2")
    expect(canvas).to_have_attribute("data-below-ground", "right:20")
    assert warning_pixels(page, canvas) > 30
    screenshot(page, "limitations-session-below-ground")
    # in double stance both feet are flat on the ground: nothing below it, nothing drawn
    scrub.fill("0.45")
    expect(canvas).to_have_attribute("data-below-ground", "")
    assert warning_pixels(page, canvas) == 0
    assert_controls_labelled(page)
    assert_text_contrast(page)
    watch.assert_clean()


def test_a_session_cycle_states_the_depth_its_trajectory_route_diagnoses(
    watched_page, static_frontend
):
    """The route's ``diagnostics`` (the cycle's forward pass, measured at every integration
    step) are deeper than the drawn samples: the caption states the model's numbers."""
    page, watch = watched_page
    api, sessions = clinic_with(
        plantarflexed_swing(7.0),
        {"min_swing_toe_clearance_m": -0.0262, "heel_height_before_strike_m": [-0.0138, None]},
    )
    open_session(page, static_frontend, api, sessions[0])
    note = page.get_by_test_id("model-limitation")
    expect(note).to_have_text(
        "Model limitation: the swing toe passes 26 mm below the floor at mid-swing and the heel "
        "14 mm at heel strike (the model has no toe-clearance mechanism). The animation's "
        "samples show 20 mm." + TAIL
    )
    assert note.get_attribute("data-source") == "diagnostics"
    watch.assert_clean()


def test_the_mocked_clinics_made_up_gait_stands_on_the_ground():
    """tests/e2e/fixtures.py's trajectory: the stance foot's lowest point on the ground (the
    lower foot in double stance) and every swing foot above it, by the model's own geometry."""
    import numpy as np

    from app.model.kinematics import body_points

    for cycle_time_s in (0.95, 0.95 + 0.005 * 8.2):  # a session cycle, the what-if's longest
        tr = fixtures.trajectory(cycle_time_s)
        points = body_points(fixtures.BODY, np.array(tr["theta_deg"]), np.array(tr["hip_xy_m"]))
        lowest = {
            side: np.minimum(points[f"heel_{side}"][:, 1], points[f"toe_{side}"][:, 1])
            for side in ("left", "right")
        }
        for i, phase in enumerate(tr["phase"]):
            stance = min(lowest[side][i] for side in fixtures.STANCE[phase])
            assert stance == pytest.approx(0.0, abs=1e-6), (cycle_time_s, tr["t_s"][i])
            assert min(lowest["left"][i], lowest["right"][i]) > -1e-4, (cycle_time_s, i)


def test_the_mocked_clinics_session_page_has_no_limitation_caption(
    watched_page, static_frontend
):
    page, watch = watched_page
    api, _, sessions = example_clinic(3.4)
    open_session(page, static_frontend, api, sessions[0])
    expect(page.get_by_test_id("phase-label")).not_to_have_text("")
    expect(page.get_by_test_id("model-limitation")).to_have_count(0)
    watch.assert_clean()


def test_no_caption_and_no_warning_colour_when_the_swing_foot_clears_the_ground(
    watched_page, static_frontend
):
    page, watch = watched_page
    api, sessions = clinic_with(plantarflexed_swing(0.0, CLEARING))
    open_session(page, static_frontend, api, sessions[0])
    expect(page.get_by_test_id("phase-label")).not_to_have_text("")
    expect(page.get_by_test_id("model-limitation")).to_have_count(0)
    canvas = page.locator(".gait-viewer canvas.stick-figure")
    page.get_by_label("Cycle 0 predicted gait: time in the cycle (s)").fill("0.2")
    expect(canvas).to_have_attribute("data-below-ground", "")
    assert warning_pixels(page, canvas) == 0
    watch.assert_clean()


def test_an_infeasible_cycle_says_its_animation_is_not_a_fit(watched_page, static_frontend):
    page, watch = watched_page
    api, _, sessions = example_clinic(3.4)  # cycle 3 of each session is infeasible
    open_session(page, static_frontend, api, sessions[0])
    expect(page.get_by_test_id("cycle-infeasible")).to_have_count(0)  # cycle 0 is feasible
    page.get_by_label("Cycle", exact=True).select_option("3")
    expect(page.get_by_test_id("cycle-infeasible")).to_have_text(
        "Cycle 3: infeasible fit (constraints not met: worst swing_time_s). The animation is the "
        "model's closest gait for this cycle, not a fit to the measured one; the cycle is "
        "excluded from the summary."
    )
    page.locator("tr[data-cycle='1'] button").click()
    expect(page.get_by_test_id("cycle-infeasible")).to_have_count(0)
    watch.assert_clean()


def test_whatif_panes_state_the_diagnosed_depth_and_a_non_periodic_stiffness(
    watched_page, static_frontend
):
    page, watch = watched_page
    api, sessions = clinic_with(plantarflexed_swing(0.0, CLEARING))

    def edit(doc):
        for r in doc["results"]:
            k = r["k_afo"]
            if k == 3.4:  # the current AFO: the model's diagnostic deeper than the samples
                r["trajectory"] = plantarflexed_swing(7.0)
                r["diagnostics"] = {
                    "min_swing_toe_clearance_m": -0.0262,
                    "heel_height_before_strike_m": [-0.0138, -0.0131],
                }
            elif k == 6.0:  # a point whose search found no periodic gait, toe clear
                r.update(
                    periodic=False,
                    global_error=7.46,
                    trajectory=plantarflexed_swing(0.0, CLEARING),
                    diagnostics={
                        "min_swing_toe_clearance_m": 0.012,
                        "heel_height_before_strike_m": [0.0, 0.0],
                    },
                )

    api.whatif_edit = edit
    open_session(page, static_frontend, api, sessions[0])
    page.get_by_label("AFO stiffnesses (Nm/deg)").fill("0, 3.4, 6, 8.2")
    page.get_by_role("button", name="Run what-if").click()
    page.get_by_test_id("recommendation").wait_for()
    page.get_by_label("Proposed AFO stiffness").fill("2")  # the third point: 6 Nm/deg
    panes = page.locator(".compare-pane")
    expect(panes).to_have_count(2)
    expect(panes.nth(0).locator("figcaption")).to_have_text("Current 3.4 Nm/deg")
    expect(panes.nth(1).locator("figcaption")).to_have_text(
        "Proposed 6.0 Nm/deg (not periodic, E = 7.5)"
    )
    current = panes.nth(0).get_by_test_id("model-limitation")
    expect(current).to_have_text(
        "Model limitation: the swing toe passes 26 mm below the floor at mid-swing and the heel "
        "14 mm at heel strike (the model has no toe-clearance mechanism). The animation's "
        "samples show 20 mm." + TAIL
    )
    assert current.get_attribute("data-source") == "diagnostics"
    expect(panes.nth(1).get_by_test_id("model-limitation")).to_have_count(0)
    page.locator(".whatif").screenshot(path=str(screenshot(page, "limitations-whatif")))
    assert_controls_labelled(page)
    assert_text_contrast(page)
    watch.assert_clean()


ABSENT = object()
"""A simulate document stored before it carried ``periodic``."""


class DemoApi(MockApi):
    """The mock API whose simulate document has the global error and the ``periodic`` (the
    search's verdict; ABSENT: no such key) of a test's choosing."""

    def __init__(self, global_error: float, periodic: object) -> None:
        super().__init__()
        self.global_error = global_error
        self.periodic = periodic

    def poll_simulation(self, jid, **kw):
        status, job = super().poll_simulation(jid, **kw)
        if job.get("result"):
            job["result"].pop("periodic", None)
            if self.periodic is not ABSENT:
                job["result"]["periodic"] = self.periodic
            job["result"]["global_error"] = self.global_error
        return status, job


@pytest.mark.parametrize(
    ("global_error", "in_document", "periodic"),
    [
        (7.21, False, False),  # the search's verdict
        (0.8, True, True),
        (3.2, True, True),  # the document's verdict, not the dashboard's E <= 3
        (7.21, ABSENT, False),  # an older document: E against PERIODIC_E_MAX
        (0.8, ABSENT, True),
    ],
)
def test_the_demo_says_when_its_search_found_no_periodic_gait(
    watched_page, static_frontend, global_error, in_document, periodic
):
    page, watch = watched_page
    api = DemoApi(global_error, in_document)
    open_dashboard(page, static_frontend, api)
    page.get_by_role("link", name="Model demo").click()
    page.get_by_role("button", name="Simulate").click()
    page.get_by_test_id("demo-outputs").wait_for()
    notice = page.get_by_test_id("demo-not-periodic")
    if periodic:
        expect(notice).to_have_count(0)
        expect(
            page.get_by_text(f"Periodic gait found, global error E = {global_error:.2f}.")
        ).to_be_visible()
    else:
        expect(notice).to_have_text(
            "No periodic gait found for these inputs. The search's smallest global error is "
            "E = 7.21 (a periodic gait has E ≤ 3): the cycle below does not end where it "
            "started, so its outputs are the model's best guess, not a prediction."
        )
        expect(page.get_by_text(re.compile("^Periodic gait found"))).to_have_count(0)
        expect(
            page.get_by_text("Search done: no periodic gait, smallest global error E = 7.21.")
        ).to_be_visible()
        expect(page.get_by_role("region", name="Closest gait (not periodic)")).to_be_visible()
    watch.assert_clean()


def test_the_dashboards_periodic_threshold_is_the_searchs():
    source = (ROOT / "frontend/js/gait/limitations.js").read_text()
    match = re.search(r"export const PERIODIC_E_MAX = ([\d.]+);", source)
    assert match, "PERIODIC_E_MAX not found in limitations.js"
    assert float(match.group(1)) == PERIODIC_E_MAX


def test_the_drawn_depth_matches_the_forward_models_own_diagnostic():
    """The pilot's cycle from the documented fallback state (E 36, not periodic; its toe
    passes 17 mm below the ground): the dashboard's depth from the trajectory it draws (every
    5 ms) is the model's min_swing_toe_clearance_m (every integration step) within 0.5 mm."""
    node = shutil.which("node")
    assert node, "node is needed for the dashboard's clearance check"
    anthropometry = pilot_subject()
    doc = simulate(
        anthropometry,
        initial_state=default_initial_state(anthropometry, "right"),
        output_dt_s=0.005,
    ).to_dict()
    clearance = doc["diagnostics"]["min_swing_toe_clearance_m"]
    assert clearance < -0.01
    done = subprocess.run(
        [node, str(PENETRATION_JS)],
        input=json.dumps(doc),
        text=True,
        capture_output=True,
        check=True,
        timeout=60,
    )
    drawn = json.loads(done.stdout)
    assert drawn["estimate"]["toe"]["depthM"] == pytest.approx(-clearance, abs=5e-4)
    heel = -min(doc["diagnostics"]["heel_height_before_strike_m"])
    note = drawn["note"]
    assert note["source"] == "diagnostics"
    assert note["toeMm"] == round(-clearance * 1000)
    assert note["heelMm"] == round(heel * 1000)
    assert note["text"] == (
        f"Model limitation: the swing toe passes {round(-clearance * 1000)} mm below the floor "
        f"at mid-swing and the heel {round(heel * 1000)} mm at heel strike (the model has no "
        "toe-clearance mechanism)." + TAIL
    )


def test_the_objective_choice_says_which_recommendation_the_validation_supports(
    watched_page, static_frontend
):
    page, watch = watched_page
    api, _, sessions = example_clinic(3.4)
    open_session(page, static_frontend, api, sessions[0])
    select = page.get_by_label("Recommend by")
    hint = page.locator(f"#{select.get_attribute('aria-describedby')}")
    expect(hint).to_have_text(
        "Walking speed is the best-supported objective. In validation on synthetic patients, "
        "the symmetry-index recommendations agreed with the true model in a minority of "
        "sessions, and predicted changes of swing time and symmetry were less accurate than "
        "assuming no change (docs/model.md 5.7): read them as hypotheses."
    )
    watch.assert_clean()
