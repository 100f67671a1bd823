"""The dashboard in real headless Chromium against an in-memory API (tests/e2e/mock_api.py):
every page, the controls and the accessibility basics, without the service."""

from __future__ import annotations

import pytest
from playwright.sync_api import expect

from tests.e2e.browser import assert_controls_labelled, assert_text_contrast, screenshot
from tests.e2e.mock_api import example_clinic

pytestmark = pytest.mark.e2e


@pytest.fixture
def mock_api():
    api, ana, _ = example_clinic(3.4)
    return api, ana


def open_dashboard(page, base, api):
    page.route("**/api/v1/**", api.handle)
    page.goto(f"{base}/#/patients")
    page.get_by_label("Email").fill("clinician@example.org")
    page.get_by_label("Password").fill("secret")
    page.get_by_role("button", name="Sign in").click()
    page.get_by_role("heading", name="Patients").wait_for()
    assert_controls_labelled(page)
    assert_text_contrast(page)


def test_login_rejects_a_wrong_password(watched_page, static_frontend, mock_api):
    page, watch = watched_page
    api, _ = mock_api
    page.route("**/api/v1/**", api.handle)
    page.goto(f"{static_frontend}/#/patients")
    page.get_by_label("Email").fill("clinician@example.org")
    page.get_by_label("Password").fill("wrong")
    page.get_by_role("button", name="Sign in").click()
    page.get_by_text("Email or password is not correct.").wait_for()
    assert "#/login" in page.url
    # The failed sign-in is a 400 the browser logs as a failed resource load; nothing else.
    watch.assert_clean(allowed_console=("status of 400",))


def test_patients_search_and_patient_page(watched_page, static_frontend, mock_api):
    page, watch = watched_page
    api, _ = mock_api
    open_dashboard(page, static_frontend, api)
    rows = page.locator("table.data tbody tr")
    assert rows.count() == 2
    expect(rows.nth(0)).to_contain_text("Analysed")
    expect(rows.nth(1)).to_contain_text("No session")
    # the list's latest_session: headline figures, a link to the session, no per-row requests
    expect(rows.nth(0).get_by_test_id("latest-headline")).to_contain_text("m/s")
    expect(rows.nth(0).get_by_test_id("latest-headline")).to_contain_text("SI step")
    assert rows.nth(0).locator("a[href^='#/sessions/']").count() == 1
    assert not [c for c in api.calls if "/sessions" in c and c.startswith("GET patients/")]
    page.get_by_label("Search patients").fill("mrn-002")
    expect(rows).to_have_count(1)
    assert "Bo Other" in rows.nth(0).inner_text()
    page.get_by_label("Search patients").fill("")
    page.get_by_role("link", name="Ana Example").click()
    page.get_by_role("heading", name="Trends over sessions").wait_for()
    page.locator(".trend-chart canvas").first.wait_for()
    assert page.locator(".trend-chart").count() == 3
    assert page.locator("[data-testid=sessions-timeline] li").count() == 3
    screenshot(page, "mocked-patient")
    assert_controls_labelled(page)
    assert_text_contrast(page)

    # Keyboard: Enter on the drop zone opens the file chooser.
    with page.expect_file_chooser():
        page.get_by_test_id("dropzone").focus()
        page.keyboard.press("Enter")

    # Register a device: the token is shown once.
    page.get_by_label("IMU serial").fill("IMU-0002")
    page.get_by_role("button", name="Register device").click()
    token = page.get_by_test_id("device-token")
    token.wait_for()
    assert token.inner_text().startswith("dev-")
    page.get_by_role("button", name="Revoke device IMU-0002").wait_for()

    # Upload by drop with live progress.
    page.get_by_label("Upload for device").select_option(label="IMU-0001")
    page.evaluate("""() => {
      const zone = document.querySelector('[data-testid=dropzone]');
      const data = new DataTransfer();
      data.items.add(new File(['t_s,acc_x\\n0,1\\n'], 'walk.csv', { type: 'text/csv' }));
      zone.dispatchEvent(new DragEvent('drop', { dataTransfer: data, bubbles: true }));
    }""")
    page.get_by_test_id("upload-done").wait_for()
    expect(page.locator("[data-testid=sessions-timeline] li")).to_have_count(4)
    page.once("dialog", lambda dialog: dialog.accept())
    revoke = page.get_by_role("button", name="Revoke device IMU-0002")
    revoke.click()
    expect(revoke).to_be_disabled()
    watch.assert_clean()


def test_patients_list_pages_through_many_patients(watched_page, static_frontend, mock_api):
    page, watch = watched_page
    api, _ = mock_api
    for i in range(60):
        api.add_patient(f"Zed Patient {i:02d}", f"Z-{i:02d}")
    open_dashboard(page, static_frontend, api)
    rows = page.locator("table.data tbody tr")
    expect(rows).to_have_count(50)
    expect(page.get_by_text("1–50 of 62 patients")).to_be_visible()
    expect(page.get_by_role("button", name="Previous")).to_be_disabled()
    page.get_by_role("button", name="Next").click()
    expect(rows).to_have_count(12)
    expect(page.get_by_text("51–62 of 62 patients")).to_be_visible()
    expect(page.get_by_role("button", name="Next")).to_be_disabled()
    watch.assert_clean()


def test_session_page_animation_table_whatif_export(watched_page, static_frontend, mock_api):
    page, watch = watched_page
    api, _ = mock_api
    open_dashboard(page, static_frontend, api)
    page.get_by_role("link", name="Ana Example").click()
    page.locator("[data-testid=sessions-timeline] a").first.click()
    page.get_by_test_id("summary-cards").wait_for()
    assert page.get_by_test_id("card-feasible").inner_text().split("\n")[1] == "7 / 8"
    assert "±" in page.get_by_test_id("card-walking_speed_m_s").inner_text()
    # each card says what determines it: the AFO side's swing is measured, the other's is not
    assert "measured by the IMU" in page.get_by_test_id("card-swing_time_left_s").inner_text()
    other = page.get_by_test_id("card-swing_time_right_s").locator("[data-basis]")
    assert other.inner_text() == "mean ± SD · model estimate"
    assert "other leg's toe-off is not observed" in other.get_attribute("title")
    assert "constrained by the IMU" in page.get_by_test_id("card-walking_speed_m_s").inner_text()

    # Infeasible cycles are marked; sorting by a column reorders the rows.
    assert page.locator("tr.infeasible").count() == 1
    assert "infeasible" in page.locator("tr.infeasible").inner_text()
    page.get_by_role("button", name="Cycle", exact=True).click()
    assert page.locator("tbody tr").first.get_attribute("data-cycle") == "7"
    page.get_by_role("button", name="Cycle", exact=True).click()
    assert page.locator("tbody tr").first.get_attribute("data-cycle") == "0"

    # Animation: six angle charts, scrub moves time and the phase label, play advances.
    page.locator(".angle-chart canvas").nth(5).wait_for()
    assert page.locator(".angle-chart").count() == 6
    scrub = page.get_by_label("Cycle 0 predicted gait: time in the cycle (s)")
    scrub.fill("0.6")
    label = page.get_by_test_id("phase-label")
    expect(page.get_by_test_id("afo-side")).to_have_text(
        "AFO on the left leg · cycle starts at the right toe-off")
    assert label.get_attribute("data-phase") == "SS"
    scrub.fill("0.1")
    assert label.get_attribute("data-phase") == "SW"
    scrub.focus()
    page.keyboard.press("ArrowRight")
    assert float(scrub.input_value()) > 0.1
    page.get_by_label("Speed").select_option("1")
    page.get_by_role("button", name="Play").click()
    # playing moves the playhead on (waited for, not timed: a loaded machine draws fewer
    # frames per second, and a fixed 400 ms once saw it reach only 0.05 s)
    page.wait_for_function("([el, from]) => Number(el.value) > from + 0.1",
                           arg=[scrub.element_handle(), float(scrub.input_value())],
                           timeout=10_000)
    page.get_by_role("button", name="Pause").click()
    assert float(scrub.input_value()) > 0.2
    screenshot(page, "mocked-session")
    assert_controls_labelled(page)
    assert_text_contrast(page)

    # Keyboard: the play button works from the keyboard, Space inside the viewer toggles too.
    page.get_by_role("button", name="Play").focus()
    page.keyboard.press("Enter")
    expect(page.locator(".gait-viewer button.play")).to_have_text("Pause")
    page.locator(".gait-viewer canvas.stick-figure").focus()
    page.keyboard.press("Space")
    expect(page.locator(".gait-viewer button.play")).to_have_text("Play")
    before = float(scrub.input_value())
    page.keyboard.press("ArrowRight")
    assert float(scrub.input_value()) == pytest.approx(min(before + 0.01, 0.95), abs=1e-6)

    # What-if: curves, recommendation, slider, side-by-side animation.
    page.get_by_label("Recommend by").select_option("walking_speed")
    page.get_by_role("button", name="Run what-if").click()
    page.get_by_test_id("recommendation").wait_for()
    assert api.whatif_request["objective"] == "walking_speed"
    # the patient's current AFO (3.4 Nm/deg) is always one of the swept points
    assert api.whatif_request["stiffnesses_nm_per_deg"] == [0, 1, 2, 3, 3.4, 4, 5, 6, 7, 8.2]
    assert "Recommended stiffness: 8.2 Nm/deg" in page.get_by_test_id("recommendation").inner_text()
    expect(page.get_by_test_id("recommendation-candidates")).to_contain_text(
        "chosen from 10 periodic candidates")
    assert "Current 3.4 Nm/deg" in page.get_by_test_id("whatif-compare").inner_text()
    assert page.locator(".tradeoff-chart").count() == 4
    slider = page.get_by_label("Proposed AFO stiffness")
    slider.fill("2")
    assert "Proposed 2.0 Nm/deg" in page.get_by_test_id("whatif-compare").inner_text()
    # where the parameters came from, and how far each point moved them
    assert page.get_by_test_id("whatif-parameters").inner_text() == (
        "Lumped parameters: mean of 12 feasible cycles of session s-1; calibrated to this "
        "session's IMU at 3.4 Nm/deg (periodic, parameters changed by up to 21 %); at each "
        "stiffness adapted to the nearest periodic gait (changed by up to 16 % from the "
        "calibrated set).")
    change = page.get_by_test_id("whatif-parameter-change").inner_text().split("\t")
    assert change[1:] == ["–", "7", "4"], change  # current 3.4 (6.8 %); proposed 2
    # the session's own outputs beside the model's, to judge the model's baseline
    compare = page.get_by_test_id("whatif-compare")
    assert "This session" in compare.locator("thead").inner_text()
    speed = compare.locator("tbody tr").first.inner_text().split("\t")
    assert speed[0] == "Walking speed (m/s)" and len(speed) == 4 and speed[1] != "–", speed
    assert page.locator(".compare-pane canvas").count() == 2
    page.locator(".whatif").screenshot(path=str(screenshot(page, "mocked-session-full")))
    assert_controls_labelled(page)

    # CSV export.
    with page.expect_download() as info:
        page.get_by_role("button", name="Export CSV").click()
    with open(info.value.path(), encoding="utf-8", newline="") as handle:
        text = handle.read()
    lines = text.split("\r\n")
    assert lines[0] == "# cycles"
    assert lines[1].startswith("cycle_index,feasible,step_length_left_m")
    assert "[object Object]" not in text
    assert len([line for line in lines if line[:2] in {"0,", "1,", "2,", "3,"}]) >= 4
    assert "# summary" in text
    page.emulate_media(media="print")
    screenshot(page, "mocked-session-print")
    watch.assert_clean()


def test_model_demo_simulates_and_animates(watched_page, static_frontend, mock_api):
    page, watch = watched_page
    api, _ = mock_api
    open_dashboard(page, static_frontend, api)
    page.get_by_role("link", name="Model demo").click()
    page.get_by_label("AFO stiffness (Nm/deg)").fill("6.9")
    page.get_by_role("button", name="Simulate").click()
    page.get_by_test_id("demo-outputs").wait_for()
    assert api.simulated == {"stature_m": 1.78, "mass_kg": 68.4, "sex": "male",
                             "k_afo_nm_per_deg": 6.9, "afo_side": "left", "start_side": "right"}
    assert api.simulation_polls >= 2  # the job was polled until it succeeded
    expect(page.locator(".angle-chart")).to_have_count(6)
    expect(page.get_by_text("global error E = 0.80")).to_be_visible()
    screenshot(page, "mocked-demo")
    assert_controls_labelled(page)
    watch.assert_clean()
