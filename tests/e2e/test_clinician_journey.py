"""The clinician's whole journey against the real service, in real headless Chromium: sign in,
create a patient with an AFO and a device, upload a synthetic session (``afogait synth``) by
drag-and-drop, watch the analysis finish, open the session, play and scrub the animation, run
a what-if, export the CSV, print. Screenshots go to artifacts/e2e/; the browser console must
stay free of errors and no request may leave localhost."""

from __future__ import annotations

import csv
import io
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from playwright.sync_api import TimeoutError as PlaywrightTimeoutError
from playwright.sync_api import expect

from tests.e2e.browser import screenshot
from tests.e2e.service import EMAIL, PASSWORD, REPO, running_service

# Synthesis, analysis and what-if take 3-4 minutes alone; more on a loaded machine.
pytestmark = [pytest.mark.e2e, pytest.mark.slow, pytest.mark.timeout(1800)]

SUBJECT = {"stature": "1.78", "mass": "68.4", "sex": "male", "k_afo": "3.4", "side": "left"}
ANALYSIS_TIMEOUT_MS = 900_000


@pytest.fixture(scope="module")
def service_data_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("afogait-data")


@pytest.fixture(scope="module")
def service(service_data_dir):
    with running_service(service_data_dir) as base:
        yield base


def wait_or_explain(locator, data_dir: Path, what: str, timeout_ms: float) -> None:
    """Wait for ``locator``; on a timeout fail with the service's (API + worker) log tail, so a
    slow or stuck job in CI says where it stood instead of only that it did not finish."""
    try:
        locator.wait_for(timeout=timeout_ms)
    except PlaywrightTimeoutError:
        log = data_dir / "serve.log"
        tail = log.read_text(errors="replace")[-6000:] if log.exists() else "(no serve.log)"
        pytest.fail(f"{what} did not appear within {timeout_ms / 1000:.0f} s; the last lines "
                    f"of {log}:\n{tail}", pytrace=False)


@pytest.fixture(scope="module")
def synthetic_session(tmp_path_factory) -> bytes:
    out = tmp_path_factory.mktemp("synth")
    path = out / "walk.csv"
    subprocess.run(
        [sys.executable, "-m", "app.cli", "synth", "--stature", SUBJECT["stature"], "--mass",
         SUBJECT["mass"], "--sex", SUBJECT["sex"], "--k-afo", SUBJECT["k_afo"], "--afo-side",
         SUBJECT["side"], "--cycles", "3", "--seed", "7", "-o", str(path), "--truth",
         str(out / "truth.json"), "--quiet"],
        check=True, cwd=REPO, capture_output=True, timeout=600)
    return path.read_bytes()


def drop_file(page, selector: str, name: str, content: str, mime: str) -> None:
    """Drop a file on an element the way a browser's drag-and-drop does."""
    page.evaluate("""([selector, name, content, mime]) => {
      const data = new DataTransfer();
      data.items.add(new File([content], name, { type: mime }));
      const zone = document.querySelector(selector);
      for (const type of ['dragenter', 'dragover', 'drop']) {
        const init = { dataTransfer: data, bubbles: true, cancelable: true };
        zone.dispatchEvent(new DragEvent(type, init));
      }
    }""", [selector, name, content, mime])


def api_get(page, base: str, path: str):
    token = page.evaluate("() => sessionStorage.getItem('afogait.token')")
    response = page.request.get(base + path, headers={"Authorization": f"Bearer {token}"})
    assert response.ok, f"{path}: {response.status}"
    return response.json()


def test_clinician_journey(watched_page, service, service_data_dir, synthetic_session):
    page, watch = watched_page
    page.goto(f"{service}/")

    # Sign in.
    page.get_by_label("Email").fill(EMAIL)
    page.get_by_label("Password").fill(PASSWORD)
    screenshot(page, "journey-01-login")
    page.get_by_role("button", name="Sign in").click()
    page.get_by_role("heading", name="Patients").wait_for()

    # Create a patient.
    page.get_by_role("button", name="New patient").click()
    page.get_by_label("MRN").fill("E2E-0001")
    page.get_by_label("Display name").fill("Jo Journey")
    page.get_by_label("Stature (m)").fill(SUBJECT["stature"])
    page.get_by_label("Body mass (kg)").fill(SUBJECT["mass"])
    page.get_by_label("Sex").select_option(SUBJECT["sex"])
    page.get_by_label("AFO side").select_option(SUBJECT["side"])
    page.get_by_role("button", name="Create patient").click()
    page.get_by_role("heading", name="Jo Journey").wait_for()
    patient_id = page.url.rsplit("/", 1)[-1]

    # An AFO and a device; the device token is shown once.
    page.get_by_label("Label").fill("Carbon AFO")
    page.get_by_label("Stiffness (Nm/deg)").fill(SUBJECT["k_afo"])
    page.get_by_role("button", name="Add AFO").click()
    page.get_by_text("Carbon AFO · 3.4 Nm/deg").wait_for()
    page.get_by_label("IMU serial").fill("IMU-E2E-1")
    page.get_by_role("button", name="Register device").click()
    token = page.get_by_test_id("device-token")
    token.wait_for()
    assert len(token.inner_text()) > 20
    screenshot(page, "journey-02-device-token")

    # Upload the synthetic session by drag-and-drop and watch the analysis.
    drop_file(page, "[data-testid=dropzone]", "walk.csv", synthetic_session.decode(), "text/csv")
    page.get_by_test_id("analysis-progress").wait_for()
    screenshot(page, "journey-03-analysing")
    done = page.get_by_test_id("upload-done")
    wait_or_explain(done, service_data_dir, "the finished upload", ANALYSIS_TIMEOUT_MS)
    expect(page.locator("[data-testid=sessions-timeline] li")).to_have_count(1)
    expect(page.locator("[data-testid=sessions-timeline] li")).to_contain_text("Analysed")
    page.locator(".trend-chart canvas").first.wait_for()
    screenshot(page, "journey-04-patient")

    # The session page: summary cards agree with the API's results.
    done.get_by_role("link", name="Open the session").click()
    page.get_by_test_id("summary-cards").wait_for()
    session_id = page.url.rsplit("/", 1)[-1]
    results = api_get(page, service, f"/api/v1/sessions/{session_id}/results")
    summary = results["summary"]
    expect(page.get_by_test_id("card-feasible")).to_contain_text(
        f"{summary['n_feasible']} / {summary['n_cycles']}")
    rows = page.locator("table.sortable tbody tr")
    expect(rows).to_have_count(len(results["cycles"]))
    n_infeasible = sum(1 for c in results["cycles"] if not c["feasible"])
    expect(page.locator("table.sortable tr.infeasible")).to_have_count(n_infeasible)

    # Play and scrub the animation of a completed cycle; the phase label and the curves follow.
    completed = [c["index"] for c in results["cycles"] if c.get("gait")]
    assert completed, "no cycle of the synthetic session has a predicted gait to animate"
    page.get_by_label("Cycle", exact=True).select_option(str(completed[0]))
    page.locator(".angle-chart canvas").nth(5).wait_for()
    expect(page.locator(".angle-chart")).to_have_count(6)
    scrub = page.locator(".gait-viewer input.scrub")
    duration = float(scrub.get_attribute("max"))
    assert 0.5 < duration < 2.5, duration
    label = page.get_by_test_id("phase-label")
    phases_seen = set()
    for fraction in (0.05, 0.3, 0.45, 0.6, 0.9):
        scrub.fill(f"{fraction * duration:.3f}")
        phases_seen.add(label.get_attribute("data-phase"))
    assert {"SW", "DS"} <= phases_seen, phases_seen
    scrub.fill("0")
    page.get_by_label("Speed").select_option("1")
    play = page.locator(".gait-viewer button.play")
    play.click()
    expect(play).to_have_text("Pause")
    # the playhead moves on (waited for, not timed: a loaded machine draws fewer frames)
    page.wait_for_function("(el) => Number(el.value) > 0.1", arg=scrub.element_handle(),
                           timeout=10_000)
    play.click()
    assert float(scrub.input_value()) > 0.1
    screenshot(page, "journey-05-session")

    # What-if over three stiffnesses (none, the current AFO, a stiffer one): trade-off curves,
    # the recommendation (or the reason there is none), the proposed-stiffness slider and the
    # current vs proposed comparison.
    page.get_by_label("AFO stiffnesses (Nm/deg)").fill("0, 3.4, 6.9")
    page.get_by_role("button", name="Run what-if").click()
    recommendation = page.get_by_test_id("recommendation")
    wait_or_explain(recommendation.or_(page.locator(".whatif .form-error:not(:empty)")),
                    service_data_dir, "the what-if's recommendation", ANALYSIS_TIMEOUT_MS)
    expect(page.locator(".whatif .form-error")).to_be_empty()
    expect(recommendation).to_contain_text(re.compile(r"Recommended stiffness|No stiffness"))
    # the session's fitted parameters, adapted per stiffness (or the defaults, held fixed)
    expect(page.get_by_test_id("whatif-parameters")).to_contain_text(re.compile(
        r"Lumped parameters: (mean of \d+ feasible cycles of session .*calibrated to this "
        r"session's IMU at 3.4 Nm/deg.*adapted to the nearest periodic gait|model defaults)"))
    expect(page.locator(".tradeoff-chart")).to_have_count(4)
    page.get_by_label("Proposed AFO stiffness").fill("2")
    expect(page.get_by_test_id("whatif-compare")).to_contain_text("Proposed 6.9 Nm/deg")
    expect(page.get_by_test_id("whatif-compare")).to_contain_text("Current 3.4 Nm/deg")
    page.locator(".whatif").screenshot(path=str(screenshot(page, "journey-06-whatif")))

    # CSV export: one row per cycle, equal to the API's results.
    with page.expect_download() as info:
        page.get_by_role("button", name="Export CSV").click()
    with open(info.value.path(), encoding="utf-8", newline="") as handle:
        text = handle.read()
    cycles_part, summary_part = text.split("\r\n# summary\r\n")
    table = list(csv.DictReader(io.StringIO(cycles_part.removeprefix("# cycles\r\n"))))
    assert [int(r["cycle_index"]) for r in table] == [c["index"] for c in results["cycles"]]
    for row, cycle in zip(table, results["cycles"], strict=True):
        assert row["feasible"] == json.dumps(bool(cycle["feasible"]))
        for key, value in (cycle.get("gait") or {}).items():
            if isinstance(value, float):
                assert float(row[key]) == pytest.approx(value, rel=1e-12)
    summary_rows = {r["metric"]: r for r in csv.DictReader(io.StringIO(summary_part))}
    assert int(summary_rows["n_cycles"]["mean"]) == summary["n_cycles"]
    speed = summary["gait"].get("walking_speed_m_s")
    if speed and speed["mean"] is not None:
        assert float(summary_rows["walking_speed_m_s"]["mean"]) == pytest.approx(speed["mean"])

    # The printable report.
    page.emulate_media(media="print")
    screenshot(page, "journey-07-print")
    page.emulate_media(media="screen")

    # The body mass was entered wrong: corrected on the patient page, the session says its
    # results are of the record as it was, and is analysed again for the corrected one.
    page.get_by_role("link", name="Jo Journey").click()
    record = page.get_by_role("form", name="Edit the patient's record")
    record.get_by_label("Body mass (kg)").fill("72.5")
    record.get_by_role("button", name="Save record").click()
    page.get_by_test_id("record-changed").wait_for()
    page.locator("[data-testid=sessions-timeline] li a").first.click()
    notice = page.get_by_test_id("reanalysis-notice")
    expect(notice).to_contain_text(f"body mass {float(SUBJECT['mass'])} kg then, 72.5 kg now")
    notice.get_by_role("button", name="Re-analyse for the current record").click()
    # the earlier results stay on the page, with the new analysis's progress above them
    page.get_by_test_id("reanalysis-progress").wait_for()
    expect(page.get_by_test_id("summary-cards")).to_be_visible()
    wait_or_explain(page.locator("#status", has_text="The analysis finished"), service_data_dir,
                    "the re-analysed session", ANALYSIS_TIMEOUT_MS)
    page.get_by_test_id("summary-cards").wait_for()
    expect(page.get_by_test_id("reanalysis-progress")).to_have_count(0)
    expect(page.get_by_test_id("reanalysis-notice")).to_have_count(0)
    detail = api_get(page, service, f"/api/v1/sessions/{session_id}")
    assert detail["analysed_for_another_body"] is None
    assert detail["latest_analysis"]["status"] == "succeeded"
    assert detail["latest_analysis"]["parameters"]["subject"]["mass_kg"] == 72.5
    reanalysed = api_get(page, service, f"/api/v1/sessions/{session_id}/results")
    expect(page.get_by_test_id("card-feasible")).to_contain_text(
        f"{reanalysed['summary']['n_feasible']} / {reanalysed['summary']['n_cycles']}")
    screenshot(page, "journey-08-reanalysed")
    assert patient_id
    watch.assert_clean()
