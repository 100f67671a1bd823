"""Correcting a patient's record and analysing the sessions again, in headless Chromium
against the in-memory API (tests/e2e/mock_api.py): the record form sends only what changed,
the session page says when its results are of the record as it was and analyses it again,
and the patient page offers that for every session after a change of the body."""

from __future__ import annotations

import pytest
from playwright.sync_api import expect

from tests.e2e.mock_api import example_clinic
from tests.e2e.test_dashboard_mocked import open_dashboard

pytestmark = pytest.mark.e2e


@pytest.fixture
def mock_api():
    return example_clinic(1.2)


def test_the_record_form_sends_only_the_changed_fields_and_offers_reanalysis(
    watched_page, static_frontend, mock_api
):
    page, watch = watched_page
    api, ana, sessions = mock_api
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/patients/{ana['id']}")
    record = page.get_by_role("form", name="Edit the patient's record")
    expect(record.get_by_label("Stature (m)")).to_have_value("1.78")
    expect(record.get_by_label("AFO side")).to_have_value("left")
    expect(record.get_by_label("Upper leg (m)")).to_have_value("")  # estimated
    record.get_by_role("button", name="Save record").click()
    expect(page.locator("#status")).to_have_text("Nothing changed.")
    assert api.patched is None
    assert page.get_by_test_id("record-changed").count() == 0

    record.get_by_label("Stature (m)").fill("1.6")
    record.get_by_label("Lower leg (m)").fill("0.41")
    record.get_by_role("button", name="Save record").click()
    notice = page.get_by_test_id("record-changed")
    notice.wait_for()
    assert api.patched == {"stature_m": 1.6, "lower_leg_m": 0.41}
    expect(page.locator(".page-head")).to_contain_text("1.60 m")
    expect(notice).to_contain_text("All 3 sessions have results computed for another body or "
                                   "AFO side than the record now gives (stature 1.78 m then, "
                                   "1.6 m now; lower leg estimated then, 0.41 m now)")
    expect(notice).to_contain_text("a child who has grown")
    reanalyse_all = notice.get_by_role(
        "button", name="Re-analyse the 3 sessions for the record as it is now")
    expect(reanalyse_all).to_be_focused()  # the redraw after the save does not lose focus
    expect(page.get_by_test_id("timeline-other-body")).to_have_count(3)
    # the notice is the sessions', not the save's: it is still there on coming back
    page.get_by_role("link", name="Patients").first.click()
    page.get_by_role("heading", name="Patients").wait_for()
    page.goto(f"{static_frontend}/#/patients/{ana['id']}")
    notice = page.get_by_test_id("record-changed")
    reanalyse_all = notice.get_by_role(
        "button", name="Re-analyse the 3 sessions for the record as it is now")
    # every session: analysed again for the record as it is now
    reanalyse_all.click()
    expect(page.locator("#status")).to_have_text(
        "3 queued for analysis, 0 already analysed for this record.")
    expect(page.get_by_test_id("reanalyse-all-outcome")).to_have_text(
        "3 queued for analysis, 0 already analysed for this record.")
    expect(page.get_by_test_id("record-changed")).to_have_count(0)  # all are being analysed
    assert sorted(c for c in api.calls if c.endswith("/analyses")) == sorted(
        f"POST sessions/{s['id']}/analyses" for s in sessions)
    # the timeline follows the new analyses; meanwhile its figures are the earlier ones'
    timeline = page.get_by_test_id("sessions-timeline")
    expect(timeline.get_by_test_id("trend-earlier").first).to_be_visible()
    expect(timeline.get_by_test_id("timeline-status").filter(has_text="Analysed")).to_have_count(3)
    expect(timeline.get_by_test_id("trend-earlier")).to_have_count(0)
    expect(timeline.get_by_test_id("timeline-other-body")).to_have_count(0)
    expect(page.locator("#status")).to_contain_text("The analysis of the session recorded ")
    expect(page.locator(".trend-chart")).to_have_count(3)  # drawn again with the new figures
    assert len([c for c in api.calls if c == f"GET patients/{ana['id']}/trends"]) >= 2
    watch.assert_clean()


def test_a_session_of_the_record_as_it_was_says_so_and_is_analysed_again(
    watched_page, static_frontend, mock_api
):
    page, watch = watched_page
    api, _, sessions = mock_api
    session = sessions[0]
    session["_analysed_for_another_body"] = "stature_m 1.78 then, 1.6 now"
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/sessions/{session['id']}")
    notice = page.get_by_test_id("reanalysis-notice")
    expect(notice).to_contain_text("Analysed for another body or AFO side than the patient's "
                                   "record now gives (stature 1.78 m then, 1.6 m now)")
    # printed with the report, without its button
    page.emulate_media(media="print")
    expect(notice).to_be_visible()
    expect(notice.get_by_role("button")).to_be_hidden()
    expect(page.get_by_test_id("report-body")).to_have_text("Analysed for: model mock")
    page.emulate_media(media="screen")
    notice.get_by_role("button", name="Re-analyse for the current record").click()
    # the earlier results stay, with the progress above them; then the page follows the new
    # analysis to its results, and the notice is gone
    progress = page.get_by_test_id("reanalysis-progress")
    expect(progress).to_contain_text("Being analysed again")
    expect(page.get_by_test_id("summary-cards")).to_be_visible()
    expect(page.locator("#status")).to_have_text(
        "The analysis finished; the results below are the new ones.")
    expect(progress).to_have_count(0)
    expect(page.get_by_test_id("reanalysis-notice")).to_have_count(0)
    assert f"POST sessions/{session['id']}/analyses" in api.calls
    watch.assert_clean()


def test_a_reanalysis_that_fails_leaves_the_earlier_results_and_the_caveat(
    watched_page, static_frontend, mock_api
):
    page, watch = watched_page
    api, _, sessions = mock_api
    session = sessions[0]
    session["_analysed_for_another_body"] = "mass_kg 68.4 then, 72 now"
    api.fail_next_analysis = "cycle 2 exceeded the time limit"
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/sessions/{session['id']}")
    page.get_by_test_id("reanalysis-notice").get_by_role(
        "button", name="Re-analyse for the current record").click()
    notice = page.get_by_test_id("reanalysis-notice")
    expect(notice).to_contain_text("The latest analysis failed: cycle 2 exceeded the time "
                                   "limit. The results below are of the analysis before it.")
    expect(notice).to_contain_text("body mass 68.4 kg then, 72 kg now")  # the earlier body
    page.get_by_test_id("summary-cards").wait_for()
    watch.assert_clean(allowed_console=("analysis failed",))


def test_a_failed_reanalysis_keeps_the_earlier_results_and_offers_another_try(
    watched_page, static_frontend, mock_api
):
    page, watch = watched_page
    api, _, sessions = mock_api
    session = sessions[1]
    failed = {**api.analyses[session["_analysis"]], "id": "failed-1", "status": "failed",
              "error": "the worker was lost"}
    api.analyses[failed["id"]] = failed
    earlier = session["_analysis"]
    session["_analysis"] = failed["id"]
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/sessions/{session['id']}")
    notice = page.get_by_test_id("reanalysis-notice")
    expect(notice).to_contain_text("The latest analysis failed: the worker was lost. The results "
                                   "below are of the analysis before it.")
    page.get_by_test_id("summary-cards").wait_for()  # the earlier analysis's results
    notice.get_by_role("button", name="Analyse again").click()
    page.get_by_test_id("summary-cards").wait_for()
    expect(page.get_by_test_id("reanalysis-notice")).to_have_count(0)
    assert session["_analysis"] not in (earlier, failed["id"])
    watch.assert_clean()


def test_a_refused_session_fit_offers_reanalysis_beside_the_population_defaults(
    watched_page, static_frontend, mock_api
):
    page, watch = watched_page
    api, _, sessions = mock_api
    sessions[0]["_analysed_for_another_body"] = "stature_m 1.78 then, 1.6 now"
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/sessions/{sessions[0]['id']}")
    page.get_by_test_id("reanalysis-notice").wait_for()
    # said before the clinician runs it, not only by the refusal
    expect(page.get_by_test_id("whatif-other-body")).to_contain_text("analyse it again first")
    page.get_by_role("button", name="Run what-if").click()
    expect(page.get_by_test_id("whatif-use-defaults")).to_be_focused()  # not lost to the page
    expect(page.locator(".whatif .form-error")).not_to_contain_text("Run on population")
    offer = page.locator(".whatif").get_by_role(
        "button", name="Re-analyse the session for the current record")
    offer.click()
    page.get_by_test_id("summary-cards").wait_for()
    expect(page.get_by_test_id("reanalysis-notice")).to_have_count(0)
    assert api.whatif_request is None
    watch.assert_clean(allowed_console=("status of 422",))


def test_a_failure_on_the_file_is_not_offered_again_for_the_same_record(
    watched_page, static_frontend, mock_api
):
    page, watch = watched_page
    api, _, sessions = mock_api
    session = sessions[2]
    failed = {**api.analyses[session["_analysis"]], "id": "failed-2", "status": "failed",
              "error": "no complete gait cycle was found in the session"}
    api.analyses[failed["id"]] = failed
    session["_analysis"] = failed["id"]
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/sessions/{session['id']}")
    notice = page.get_by_test_id("reanalysis-notice")
    expect(notice).to_contain_text("would fail the same way")
    expect(notice.get_by_role("button")).to_have_count(0)
    watch.assert_clean()


def test_a_record_the_api_refuses_marks_the_field_it_names(
    watched_page, static_frontend, mock_api
):
    page, watch = watched_page
    api, ana, _ = mock_api

    def refuse(pid, body, **_):
        return 422, {"title": "Unprocessable Content", "status": 422,
                     "detail": "field 'lower_leg_m': 0.9 is outside the allowed range",
                     "errors": [{"field": "lower_leg_m", "message": "outside the range"}]}

    api.update_patient = refuse
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/patients/{ana['id']}")
    record = page.get_by_role("form", name="Edit the patient's record")
    record.get_by_label("Lower leg (m)").fill("0.9")
    record.get_by_role("button", name="Save record").click()
    expect(record.locator(".form-error")).to_contain_text("0.9 is outside the allowed range")
    field = record.get_by_label("Lower leg (m)")
    expect(field).to_have_attribute("aria-invalid", "true")
    expect(field).to_be_focused()
    watch.assert_clean(allowed_console=("status of 422",))


def test_a_session_without_a_feasible_cycle_is_marked_in_the_timeline(
    watched_page, static_frontend, mock_api
):
    page, watch = watched_page
    api, ana, sessions = mock_api
    summary = sessions[1]["_results"]["summary"]
    summary["n_feasible"] = 0
    summary["gait"] = {}
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/patients/{ana['id']}")
    item = page.locator(f"[data-session='{sessions[1]['id']}']")
    expect(item.get_by_test_id("trend-none-feasible")).to_have_text(
        " (no feasible cycle: nothing to report or plot)")
    expect(page.get_by_test_id("trend-none-feasible")).to_have_count(1)
    watch.assert_clean()
