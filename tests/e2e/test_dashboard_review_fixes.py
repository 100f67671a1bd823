"""The UX review's dashboard defects, each pinned in headless Chromium against the in-memory
API (tests/e2e/mock_api.py): polling that outlived its page, what-if honesty (population
defaults, the current stiffness, non-periodic points), n with each mean, undated sessions,
the AFO worn, expired sign-in, network errors, form limits and focus."""

from __future__ import annotations

import pytest
from playwright.sync_api import expect

from tests.e2e.mock_api import MockApi, example_clinic
from tests.e2e.test_dashboard_mocked import open_dashboard

pytestmark = pytest.mark.e2e


@pytest.fixture
def mock_api():
    return example_clinic(1.2)


def polls(api: MockApi) -> int:
    return len([c for c in api.calls if c.startswith("GET analyses/")])


def drop_file(page) -> None:
    page.evaluate("""() => {
      const zone = document.querySelector('[data-testid=dropzone]');
      const data = new DataTransfer();
      data.items.add(new File(['t_s,acc_x\\n0,1\\n'], 'walk.csv', { type: 'text/csv' }));
      zone.dispatchEvent(new DragEvent('drop', { dataTransfer: data, bubbles: true }));
    }""")


def run_whatif_on_first_session(page, static_frontend, api, sessions, stiffnesses: str) -> None:
    """Sign in, open the first session's page and run a what-if over ``stiffnesses`` (the
    mocked API's ``whatif_edit`` shapes the document it answers with)."""
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/sessions/{sessions[0]['id']}")
    page.get_by_label("AFO stiffnesses (Nm/deg)").fill(stiffnesses)
    page.get_by_role("button", name="Run what-if").click()


def test_an_upload_finishing_after_the_page_was_left_does_not_redraw_it(
    watched_page, static_frontend, mock_api
):
    page, watch = watched_page
    api, ana, _ = mock_api
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/patients/{ana['id']}")
    page.get_by_test_id("dropzone").wait_for()
    drop_file(page)
    page.get_by_test_id("analysis-progress").wait_for()
    page.get_by_role("link", name="Model demo").click()
    page.get_by_role("heading", name="Model demo").wait_for()
    left_at = polls(api)
    page.wait_for_timeout(3000)  # the mock's analysis would finish within 3 polls (2.1 s)
    assert polls(api) <= left_at + 1, "the upload kept polling after its page was left"
    expect(page.get_by_role("heading", name="Model demo")).to_be_visible()
    assert page.url.endswith("#/demo")
    assert page.locator("main[data-ready='model demo']").count() == 1
    watch.assert_clean()


def test_leaving_a_running_whatif_stops_its_polling(watched_page, static_frontend, mock_api):
    page, watch = watched_page
    api, _, sessions = mock_api
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/sessions/{sessions[0]['id']}")
    page.get_by_role("button", name="Run what-if").click()
    page.get_by_test_id("analysis-progress").wait_for()
    page.get_by_role("link", name="Patients", exact=True).first.click()
    page.get_by_role("heading", name="Patients").wait_for()
    left_at = polls(api)
    page.wait_for_timeout(2500)
    assert polls(api) <= left_at + 1
    expect(page.get_by_role("heading", name="Patients")).to_be_visible()
    watch.assert_clean()


def test_whatif_includes_the_current_stiffness_and_marks_non_periodic_points(
    watched_page, static_frontend, mock_api
):
    page, watch = watched_page
    api, _, sessions = mock_api

    def one_periodic(doc):
        for r in doc["results"]:
            r["periodic"] = r["k_afo"] == 1.2
            r["global_error"] = 0.4 if r["periodic"] else 7.5
    api.whatif_edit = one_periodic
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/sessions/{sessions[0]['id']}")
    stiffnesses = page.get_by_label("AFO stiffnesses (Nm/deg)")
    expect(stiffnesses).to_have_value("0, 1, 1.2, 2, 3, 4, 5, 6, 7, 8.2")
    stiffnesses.fill("0, 3")  # the current 1.2 is added even when the clinician leaves it out
    page.get_by_role("button", name="Run what-if").click()
    line = page.get_by_test_id("recommendation")
    line.wait_for()
    assert api.whatif_request["stiffnesses_nm_per_deg"] == [0, 1.2, 3]
    # 1 periodic point of 3: no recommendation, and why
    expect(line).to_contain_text("No stiffness recommended")
    expect(line).to_contain_text("only 1 of 3 stiffnesses gave a periodic gait")
    expect(page.get_by_test_id("legend-not-periodic")).to_contain_text("best guess")
    assert "recommended" not in page.get_by_test_id("tradeoff-legend").inner_text()
    # each chart has a second, hollow-marker series for the non-periodic points
    legend = page.locator(".tradeoff-chart").first.locator(".u-legend").inner_text()
    assert "(not periodic)" in legend
    compare = page.get_by_test_id("whatif-compare").inner_text()
    assert "Current 1.2 Nm/deg" in compare
    watch.assert_clean()


def test_whatif_with_enough_periodic_candidates_says_how_many(
    watched_page, static_frontend, mock_api
):
    page, watch = watched_page
    api, _, sessions = mock_api

    def two_of_three(doc):
        for r in doc["results"]:
            r["periodic"] = r["k_afo"] != 0
    api.whatif_edit = two_of_three
    run_whatif_on_first_session(page, static_frontend, api, sessions, "0, 3")
    page.get_by_test_id("recommendation").wait_for()
    expect(page.get_by_test_id("recommendation")).to_contain_text("Recommended stiffness")
    expect(page.get_by_test_id("recommendation-candidates")).to_have_text(
        " · chosen from 2 periodic candidates (2 of 3 stiffnesses gave a periodic gait)")
    watch.assert_clean()


def test_whatif_lists_the_other_periodic_gaits_the_cross_check_found(
    watched_page, static_frontend, mock_api
):
    """The model can walk two periodic gaits at one stiffness (the pilot at 2.05 Nm/deg,
    docs/model.md 5.9): the panel names the one the curves do not show."""
    page, watch = watched_page
    api, _, sessions = mock_api

    def second_gait_at_3(doc):
        doc["alternative_gaits"] = [
            {"k_afo": 1.025, "seeded_from_k_afo": 3.0, "point_periodic": False,
             "global_error": 1.91, "gait": {"si_step_length_pct": 15.8,
                                            "si_swing_time_pct": 19.6, "walking_speed_m_s": 0.7}},
            {"k_afo": 3.0, "seeded_from_k_afo": 1.2, "point_periodic": True,
             "global_error": 0.37, "gait": {"si_step_length_pct": 19.6,
                                            "si_swing_time_pct": 47.5,
                                            "walking_speed_m_s": 0.72},
             "search": {"periodic_spread": {"n_states": 64,
                                            "si_step_length_pct": [17.8, 25.9],
                                            "si_swing_time_pct": [39.2, 50.1],
                                            "walking_speed_m_s": [0.716, 0.719]}}}]
        doc["cross_check"] = {"checked": True, "reason": "each stiffness searched again"}
    api.whatif_edit = second_gait_at_3
    run_whatif_on_first_session(page, static_frontend, api, sessions, "0, 3")
    note = page.get_by_test_id("whatif-alternatives")
    note.wait_for()
    expect(note).to_contain_text("The model also has other periodic gaits.")
    # in brackets the other gait's own spread, where it was probed
    expect(note).to_contain_text(
        "3.0 Nm/deg: SI step 19.6 % [17.8-25.9], SI swing 47.5 % [39.2-50.1], 0.72 m/s "
        "[0.72-0.72] (global error 0.37)")
    expect(note).to_contain_text(
        "1.025 Nm/deg: SI step 15.8 %, SI swing 19.6 %, 0.70 m/s (global error 1.91) — where "
        "the point's own search found none")
    assert page.get_by_test_id("whatif-cross-check").count() == 0
    # on the charts: a grey-filled marker series at those stiffnesses, and its legend entry
    expect(page.get_by_test_id("legend-other-gait")).to_contain_text("another periodic gait")
    legend = page.locator(".tradeoff-chart").first.locator(".u-legend").inner_text()
    assert "SI step length (other periodic gait)" in legend
    watch.assert_clean()


def test_whatif_without_other_gaits_says_whether_it_looked(
    watched_page, static_frontend, mock_api
):
    """None found: no note. Not checked (a patient's what-if adapts the parameters per
    stiffness): a line says so, so an empty list does not read as "none found"."""
    page, watch = watched_page
    api, _, sessions = mock_api
    checked = {"checked": True, "reason": "each stiffness searched again"}
    api.whatif_edit = lambda doc: doc.update(alternative_gaits=[], cross_check=checked)
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/sessions/{sessions[0]['id']}")
    page.get_by_role("button", name="Run what-if").click()
    page.get_by_test_id("recommendation").wait_for()
    assert page.get_by_test_id("whatif-alternatives").count() == 0
    assert page.get_by_test_id("whatif-cross-check").count() == 0
    assert page.get_by_test_id("legend-other-gait").count() == 0
    legend = page.locator(".tradeoff-chart").first.locator(".u-legend").inner_text()
    assert "(other periodic gait)" not in legend
    from app.analysis.whatif import NOT_CROSS_CHECKED_ADAPTED

    api.whatif_edit = lambda doc: doc.update(alternative_gaits=[],
                                             cross_check=dict(NOT_CROSS_CHECKED_ADAPTED))
    page.get_by_role("button", name="Run what-if").click()
    expect(page.get_by_test_id("whatif-cross-check")).to_contain_text(
        "Other periodic gaits at these stiffnesses: not checked: the lumped parameters are "
        "adapted per stiffness")
    watch.assert_clean()


def test_whatif_on_population_defaults_warns_and_drops_this_patients(
    watched_page, static_frontend, mock_api
):
    page, watch = watched_page
    api, _, sessions = mock_api
    s = sessions[0]
    s["_results"]["summary"].update(n_feasible=0, n_excluded=8, gait={})
    for c in s["_results"]["cycles"]:
        c.update(feasible=False, status="infeasible", gait=None)

    def defaults(doc):
        doc.update(lumped_parameters_source="model defaults (no analysed session with feasible "
                   "cycles)", lumped_parameters_basis="population_defaults", calibration=None,
                   adaptation="none")
        for r in doc["results"]:
            r.pop("adaptation")
    api.whatif_edit = defaults
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/sessions/{s['id']}")
    panel = page.locator(".whatif")
    panel.wait_for()
    assert "this patient's" not in panel.inner_text()
    expect(panel).to_contain_text("population-default lumped parameters")
    page.get_by_role("button", name="Run what-if").click()
    warning = page.get_by_test_id("whatif-defaults-warning")
    warning.wait_for()
    expect(warning).to_contain_text("Population defaults, not this patient's fit")
    expect(page.get_by_test_id("recommendation")).to_contain_text("(population defaults)")
    assert "this patient's gait" not in panel.inner_text()
    # the defaults were asked for explicitly (the API refuses a session without a fit)
    assert api.whatif_request["lumped_parameters_basis"] == "population_defaults"
    watch.assert_clean()


def test_means_show_n_and_flag_a_single_cycle(watched_page, static_frontend, mock_api):
    page, watch = watched_page
    api, ana, sessions = mock_api
    s = sessions[2]
    summary = s["_results"]["summary"]
    summary["n_feasible"] = 1
    for stat in summary["gait"].values():
        stat.update(n=1, sd=None)
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/sessions/{s['id']}")
    speed = page.get_by_test_id("card-walking_speed_m_s")
    speed.wait_for()
    text = speed.inner_text()
    assert "±" not in text and "n = 1, no SD" in text, text
    assert speed.locator(".low-n").count() == 1
    # a normal session: n with its mean, not flagged
    page.goto(f"{static_frontend}/#/sessions/{sessions[0]['id']}")
    page.get_by_test_id("card-walking_speed_m_s").wait_for()
    card = page.get_by_test_id("card-walking_speed_m_s")
    expect(card.get_by_test_id("card-n")).to_have_text("n = 7")
    # the patient page: the one-cycle session is flagged, the others carry their SD
    page.goto(f"{static_frontend}/#/patients/{ana['id']}")
    timeline = page.get_by_test_id("sessions-timeline")
    timeline.wait_for()
    expect(timeline.locator(f"li[data-session='{s['id']}']")).to_contain_text("n = 1, no SD")
    expect(timeline.locator(f"li[data-session='{sessions[0]['id']}']")).to_contain_text("±")
    watch.assert_clean()


def test_undated_sessions_are_listed_apart_and_not_plotted(watched_page, static_frontend, mock_api):
    page, watch = watched_page
    api, ana, sessions = mock_api
    sessions[0]["recorded_at"] = None
    sessions[0]["uploaded_at"] = "2026-12-30T10:00:00+00:00"  # uploaded last, recorded never
    sessions[1]["recorded_at"] = "2026-11-20T10:00:00+00:00"  # recorded before the others
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/patients/{ana['id']}")
    items = page.locator("[data-testid=sessions-timeline] li")
    expect(items).to_have_count(3)
    ids = [items.nth(i).get_attribute("data-session") for i in range(3)]
    assert ids == [sessions[2]["id"], sessions[1]["id"], sessions[0]["id"]]
    expect(items.nth(2)).to_contain_text("no recording date (uploaded")
    expect(page.get_by_test_id("trends-undated")).to_contain_text(
        "1 analysed session without a recording date not plotted")
    expect(page.get_by_test_id("trend-empty")).to_have_count(0)
    watch.assert_clean()


def test_charts_with_only_undated_sessions_do_not_say_no_cycle_was_feasible(
    watched_page, static_frontend, mock_api
):
    """A single feasible session uploaded without a start time plots nothing: the charts
    said "no feasible cycle in any session yet" beside its feasible cycles."""
    page, watch = watched_page
    api, ana, sessions = mock_api
    for s in sessions:
        s["recorded_at"] = None
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/patients/{ana['id']}")
    empty = page.get_by_test_id("trend-empty")
    expect(empty).to_have_count(3)
    expect(empty.first).to_have_text(
        " · no session with a recording date and a feasible cycle to plot")
    watch.assert_clean()


def test_the_afo_worn_is_on_the_session_page_report_and_list(
    watched_page, static_frontend, mock_api
):
    page, watch = watched_page
    api, ana, sessions = mock_api
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/patients/{ana['id']}")
    expect(page.get_by_test_id("timeline-afo").first).to_have_text(" · Carbon AFO · 1.2 Nm/deg")
    page.goto(f"{static_frontend}/#/sessions/{sessions[0]['id']}")
    expect(page.get_by_test_id("session-afo")).to_have_text("AFO worn: Carbon AFO · 1.2 Nm/deg")
    page.emulate_media(media="print")
    expect(page.get_by_test_id("report-afo")).to_be_visible()
    expect(page.get_by_test_id("report-afo")).to_have_text("AFO worn: Carbon AFO · 1.2 Nm/deg")
    watch.assert_clean()


def test_an_expired_sign_in_says_so_and_returns_to_the_page(
    watched_page, static_frontend, mock_api
):
    page, watch = watched_page
    api, ana, _ = mock_api
    open_dashboard(page, static_frontend, api)
    page.evaluate("sessionStorage.setItem('afogait.token', 'expired-token')")
    page.goto(f"{static_frontend}/#/patients/{ana['id']}")
    expect(page.get_by_test_id("session-expired")).to_have_text(
        "Your session expired, please sign in again.")
    assert "#/login" in page.url
    page.get_by_label("Email").fill("clinician@example.org")
    page.get_by_label("Password").fill("secret")
    page.get_by_role("button", name="Sign in").click()
    page.get_by_role("heading", name="Ana Example").wait_for()
    assert page.url.endswith(f"#/patients/{ana['id']}")
    watch.assert_clean(allowed_console=("status of 401",))


def test_network_errors_offer_retry_and_a_failed_search_clears_the_list(
    watched_page, static_frontend, mock_api
):
    page, watch = watched_page
    api, ana, _ = mock_api
    open_dashboard(page, static_frontend, api)
    offline = {"on": True}

    def maybe_offline(route):
        if offline["on"]:
            route.abort("internetdisconnected")
        else:
            api.handle(route)
    page.route("**/api/v1/patients?*q=*", maybe_offline)
    page.get_by_label("Search patients").fill("bo")
    error = page.get_by_test_id("patients-load-error")
    expect(error).to_contain_text('Could not load patients matching "bo"')
    expect(page.locator("table.data tbody tr")).to_have_count(1)  # the old list is gone
    offline["on"] = False
    error.get_by_role("button", name="Retry").click()
    expect(page.locator("table.data tbody tr")).to_have_count(1)
    expect(page.locator("table.data tbody tr").first).to_contain_text("Bo Other")

    page.route(f"**/api/v1/patients/{ana['id']}", lambda route: route.abort("internetdisconnected")
               if offline["on"] else api.handle(route))
    offline["on"] = True
    page.goto(f"{static_frontend}/#/patients/{ana['id']}")
    box = page.get_by_test_id("page-error")
    expect(box).to_contain_text("could not be reached")
    offline["on"] = False
    box.get_by_role("button", name="Retry").click()
    page.get_by_role("heading", name="Ana Example").wait_for()
    watch.assert_clean(allowed_console=("ERR_INTERNET_DISCONNECTED",))


def test_stiffness_limits_match_the_api_and_an_error_clears_old_results(
    watched_page, static_frontend, mock_api
):
    page, watch = watched_page
    api, ana, _ = mock_api
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/patients/{ana['id']}")
    afo_k = page.get_by_label("Stiffness (Nm/deg)")
    assert afo_k.get_attribute("max") == "20"
    page.get_by_role("link", name="Model demo").click()
    k = page.get_by_label("AFO stiffness (Nm/deg)")
    assert k.get_attribute("max") == "20"
    expect(page.locator("form small.hint").filter(has_text="0–20")).to_have_count(1)
    page.get_by_role("button", name="Simulate").click()
    page.get_by_test_id("demo-outputs").wait_for()
    # past the browser's own check (as the review did), the API's 422 clears the old results
    k.evaluate("el => el.removeAttribute('max')")
    k.fill("50")
    page.get_by_role("button", name="Simulate").click()
    expect(page.locator("main .form-error")).to_contain_text("less than or equal to 20")
    expect(page.get_by_test_id("demo-outputs")).to_have_count(0)
    watch.assert_clean(allowed_console=("status of 422",))


def test_focus_and_hidden_controls(watched_page, static_frontend, mock_api):
    page, watch = watched_page
    api, _, _ = mock_api
    page.route("**/api/v1/**", api.handle)
    page.goto(f"{static_frontend}/#/login")
    page.get_by_label("Email").wait_for()
    page.wait_for_timeout(200)
    assert page.evaluate("document.activeElement.name") == "username"
    page.get_by_label("Email").fill("clinician@example.org")
    page.get_by_label("Password").fill("secret")
    page.get_by_role("button", name="Sign in").click()
    page.get_by_role("heading", name="Patients").wait_for()
    page.locator("main[data-ready=patients]").wait_for()
    # two patients: one page, so no Previous / Next
    expect(page.get_by_role("button", name="Previous")).to_be_hidden()
    expect(page.get_by_role("button", name="Next")).to_be_hidden()
    # <main> takes focus for screen readers but draws no ring
    style = page.evaluate("""() => { const m = document.getElementById('main'); m.focus();
      const s = getComputedStyle(m);
      return [document.activeElement === m, s.outlineStyle, s.boxShadow]; }""")
    assert style == [True, "none", "none"], style
    watch.assert_clean()


def _loose_spreads(doc: dict) -> None:
    """Give every point of a mocked what-if a spread: SI step from 1 pp below to 7 pp above its
    own, speed within 0.01 m/s (as ``search.periodic_spread`` of app.model.search.spread_probe)."""
    for r in doc["results"]:
        si = r["gait"]["si_step_length_pct"]
        r["search"] = {"periodic_spread": {
            "n_states": 300, "quantiles": [0.05, 0.95],
            "si_step_length_pct": [si - 1.0, si + 7.0],
            "walking_speed_m_s": [r["gait"]["walking_speed_m_s"] - 0.01,
                                  r["gait"]["walking_speed_m_s"] + 0.01]}}


def test_whatif_shows_how_loose_each_gait_is_and_a_recommendation_that_is_not_decisive(
    watched_page, static_frontend, mock_api
):
    """E <= 3 leaves a gait loose (docs/model.md 5.10): each point's spread over the periodic
    states its search visited is drawn as whiskers, given in brackets beside the predicted
    outputs, and a recommendation the spreads do not separate says so."""
    page, watch = watched_page
    api, _, sessions = mock_api

    # the mock recommends by the service's rule: 3 (SI 6.9 %), whose spread (5.9-13.9 %)
    # reaches 0 Nm/deg's (11.9-19.9 %)
    api.whatif_edit = _loose_spreads
    run_whatif_on_first_session(page, static_frontend, api, sessions, "0, 3")
    warning = page.get_by_test_id("recommendation-not-decisive")
    warning.wait_for()
    expect(warning).to_contain_text("Not decisive")
    # the sweep asked for plus the AFO's current 1.2 Nm/deg; the chosen stiffness first
    expect(warning).to_contain_text("gaits at 3.0, 0.0, 1.2 Nm/deg overlap on this objective")
    expect(page.get_by_test_id("whatif-spread-note")).to_contain_text("middle 90 %")
    expect(page.get_by_test_id("legend-spread")).to_contain_text("whisker")
    objectives = page.get_by_test_id("whatif-by-objective")
    expect(objectives.locator("[data-objective=si_step_length]")).to_have_text(
        "Lowest SI of step length: 3.0 Nm/deg, not decisive (overlaps 0.0, 1.2 Nm/deg)")
    compare = page.get_by_test_id("whatif-compare").inner_text()
    assert "–" in compare and "(" in compare, compare
    charts = page.locator(".tradeoff-chart")
    # SI panel: one whisker per point for SI step (SI swing has none); speed panel: the same
    assert charts.nth(0).get_attribute("data-whiskers") == "3"
    assert charts.nth(1).get_attribute("data-whiskers") == "3"
    assert charts.nth(2).get_attribute("data-whiskers") == "0"
    watch.assert_clean()


def test_whatif_weighs_the_other_gaits_and_says_when_one_is_better_or_the_calibration_failed(
    watched_page, static_frontend, mock_api
):
    """The cross-check's other periodic gaits count in whether a recommendation is decisive
    (app.analysis.whatif._separation, which the mock runs): one wholly better than the choice is
    named as better, its spread drawn as a grey whisker beside the point's; a calibration that
    found no periodic gait is said to have failed, not to have calibrated."""
    page, watch = watched_page
    api, _, sessions = mock_api

    def other_gait_and_failed_calibration(doc):
        _loose_spreads(doc)
        for r in doc["results"]:  # the AFO's current 1.2 Nm/deg: no periodic gait of its own
            if r["k_afo"] == 1.2:
                r.update(periodic=False, global_error=5.0)
                r["search"] = {"periodic_spread": None}
        doc["alternative_gaits"] = [{
            "k_afo": 1.2, "seeded_from_k_afo": 3.0, "point_periodic": False,
            "global_error": 0.4, "gait": {"si_step_length_pct": 0.3, "si_swing_time_pct": 1.0,
                                          "walking_speed_m_s": 0.9},
            "search": {"periodic_spread": {"n_states": 40, "si_step_length_pct": [0.1, 0.5],
                                           "walking_speed_m_s": [0.89, 0.91]}}}]
        doc["cross_check"] = {"checked": True, "reason": "each stiffness searched again"}
        doc["calibration"] = {"k_afo": 3.4, "periodic": False, "global_error": 180.63,
                              "max_abs_change_pct": 0.0}

    api.whatif_edit = other_gait_and_failed_calibration
    run_whatif_on_first_session(page, static_frontend, api, sessions, "0, 3")
    warning = page.get_by_test_id("recommendation-not-decisive")
    warning.wait_for()
    expect(warning).to_contain_text(
        "another periodic gait the model can walk at 1.2 Nm/deg is better on this objective "
        "than the recommended stiffness")
    # and 0 Nm/deg's gait overlaps the choice's, as before
    expect(warning).to_contain_text("its gaits at 3.0, 0.0 Nm/deg overlap on this objective "
                                    "(whiskers on the curves, grey for the other periodic gaits)")
    expect(page.get_by_test_id("recommendation")).to_contain_text(
        "Recommended stiffness: 3.0 Nm/deg")
    expect(page.get_by_test_id("whatif-by-objective").locator(
        "[data-objective=si_step_length]")).to_contain_text(
        "3.0 Nm/deg, not decisive (overlaps 0.0 Nm/deg; another gait better at 1.2 Nm/deg)")
    # SI panel: a whisker per periodic point and one for the other gait
    assert page.locator(".tradeoff-chart").first.get_attribute("data-whiskers") == "3"
    parameters = page.get_by_test_id("whatif-parameters")
    expect(parameters).to_contain_text(
        "the calibration to this session's IMU at 3.4 Nm/deg found no periodic gait "
        "(smallest E 180.6), so it was not used: the points start from the fitted set")
    assert "calibrated to this session" not in parameters.inner_text()
    watch.assert_clean()


def test_whatif_without_spreads_draws_no_whiskers_and_no_verdict(
    watched_page, static_frontend, mock_api
):
    """An analysis from before the spreads were recorded: the page is as it was."""
    page, watch = watched_page
    api, _, sessions = mock_api
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/sessions/{sessions[0]['id']}")
    page.get_by_role("button", name="Run what-if").click()
    page.get_by_test_id("recommendation").wait_for()
    assert page.get_by_test_id("recommendation-not-decisive").count() == 0
    assert page.get_by_test_id("whatif-spread-note").count() == 0
    assert page.get_by_test_id("legend-spread").count() == 0
    expect(page.get_by_test_id("whatif-by-objective").locator(
        "[data-objective=walking_speed]")).to_contain_text("decisiveness not known")
    assert page.locator(".tradeoff-chart").first.get_attribute("data-whiskers") == "0"
    watch.assert_clean()


def test_a_session_fit_of_another_body_offers_the_population_defaults(
    watched_page, static_frontend, mock_api
):
    """After a PATCH of the patient's body or AFO side the API refuses a session's fit as one
    of another body (422 on session_id); the panel says why and offers the population defaults
    instead of leaving the clinician with an error they cannot act on."""
    page, watch = watched_page
    api, _, sessions = mock_api
    sessions[0]["_analysed_for_another_body"] = "stature_m 1.78 then, 1.6 now"
    open_dashboard(page, static_frontend, api)
    page.goto(f"{static_frontend}/#/sessions/{sessions[0]['id']}")
    page.get_by_role("button", name="Run what-if").click()
    offer = page.get_by_test_id("whatif-use-defaults")
    offer.wait_for()
    expect(page.locator(".whatif .form-error")).to_contain_text(
        "was analysed for another body or AFO side")
    assert api.whatif_request is None  # refused: nothing queued
    offer.click()
    page.get_by_test_id("recommendation").wait_for()
    assert api.whatif_request["lumped_parameters_basis"] == "population_defaults"
    assert api.whatif_request["session_id"] == sessions[0]["id"]
    watch.assert_clean(allowed_console=("status of 422",))
