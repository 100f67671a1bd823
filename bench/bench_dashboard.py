"""First load of a patient page with 20 analysed sessions, in real headless Chromium.

Starts ``afogait serve`` (temporary AFOGAIT_DATA_DIR), creates a patient with an AFO and a
device, uploads 20 sessions made by ``afogait synth`` (3 cycles each, different seeds) through
the device route, waits for every analysis, then, after one warm-up visit of the patients list,
opens the patient page in fresh browser contexts (empty cache) and in one context reloaded
(warm cache), and prints the time from navigation start to the page's data on screen (trend
plots, sessions timeline, AFOs, devices). Target: <= 1 s for the first load.

    .venv/bin/python bench/bench_dashboard.py [--sessions 20] [--runs 5] [--verbose]
    .venv/bin/python bench/bench_dashboard.py --example   # without afogait synth
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.e2e.browser import CHROMIUM_ARGS, PageWatch, chromium_path  # noqa: E402
from tests.e2e.service import Client, running_service  # noqa: E402

SUBJECT = {"stature_m": 1.78, "mass_kg": 68.4, "sex": "male", "afo_side": "left"}


def synth_session(out_dir: Path, seed: int, cycles: int) -> bytes:
    path = out_dir / f"session-{seed}.csv"
    subprocess.run(
        [sys.executable, "-m", "app.cli", "synth", "--stature", "1.78", "--mass", "68.4",
         "--sex", "male", "--k-afo", "3.4", "--afo-side", "left", "--cycles", str(cycles),
         "--seed", str(seed), "-o", str(path), "--truth", str(out_dir / f"truth-{seed}.json"),
         "--quiet"],
        check=True, cwd=REPO, capture_output=True, timeout=600)
    return path.read_bytes()


def example_session(seed: int) -> bytes:
    """docs/examples/walk_canonical.csv made distinct (the service dedups equal content)."""
    lines = (REPO / "docs/examples/walk_canonical.csv").read_bytes().split(b"\n")
    return b"\n".join([lines[0], f"# note: bench variant {seed}".encode(), *lines[1:]])


def seed_patient(client: Client, work: Path, n_sessions: int, cycles: int, example: bool,
                 timeout_s: float) -> str:
    patient = client.request("POST", "/api/v1/patients", {
        "mrn": "BENCH-1", "display_name": "Bench Patient", **SUBJECT})
    afo = client.request("POST", f"/api/v1/patients/{patient['id']}/afos",
                         {"label": "Carbon AFO", "stiffness_nm_per_deg": 3.4})
    device = client.request("POST", f"/api/v1/patients/{patient['id']}/devices",
                            {"serial": "IMU-BENCH", "afo_id": afo["id"]})
    started = time.perf_counter()
    seeds = range(1, n_sessions + 1)
    if example:
        files = [example_session(s) for s in seeds]
    else:
        with ThreadPoolExecutor(2) as pool:
            files = list(pool.map(lambda s: synth_session(work, s, cycles), seeds))
        print(f"synthesised {n_sessions} sessions in {time.perf_counter() - started:.1f} s")
    started = time.perf_counter()
    accepted = [client.upload(device["token"], raw) for raw in files]
    deadline = time.monotonic() + timeout_s  # one deadline for all: they share the workers
    states = [client.wait_analysis(a["analysis_id"], max(1.0, deadline - time.monotonic()))
              ["status"] for a in accepted]
    print(f"analysed {n_sessions} sessions in {time.perf_counter() - started:.1f} s: "
          f"{states.count('succeeded')} succeeded, {states.count('failed')} failed")
    return patient["id"]


def print_resources(page) -> None:
    """Start and duration of every request of the page, in ms since navigation start."""
    entries = page.evaluate("""() => performance.getEntriesByType('resource').map((e) => ({
        name: e.name, start: e.startTime, duration: e.duration }))""")
    nav = page.evaluate("""() => { const n = performance.getEntriesByType('navigation')[0];
        return { ttfb: n.responseStart, dcl: n.domContentLoadedEventEnd }; }""")
    print(f"  document: first byte {nav['ttfb']:.0f} ms, DOMContentLoaded {nav['dcl']:.0f} ms")
    for e in entries:
        name = e["name"].split("/", 3)[-1]
        print(f"  {e['start']:7.0f} ms +{e['duration']:5.0f} ms  {name}")


def measure(base: str, token: str, patient_id: str, runs: int,
            verbose: bool = False) -> tuple[list[float], list[float]]:
    from playwright.sync_api import sync_playwright

    url = f"{base}/#/patients/{patient_id}"
    cold, warm = [], []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS)
        init = f"sessionStorage.setItem('afogait.token', {token!r});"
        # One warm-up visit of the patients list (server and browser processes warm); each
        # measured run then uses a fresh context, so the patient page's cache is empty.
        context = browser.new_context()
        context.add_init_script(init)
        warmup = context.new_page()
        warmup.goto(f"{base}/#/patients")
        warmup.wait_for_selector("main[data-ready=patients]", timeout=30_000)
        context.close()
        for _ in range(runs):
            context = browser.new_context(viewport={"width": 1280, "height": 900})
            context.add_init_script(init)
            page = context.new_page()
            watch = PageWatch()
            watch.attach(page)
            page.goto(url)
            page.wait_for_selector("main[data-ready=patient]", timeout=30_000)
            cold.append(page.evaluate("window.afogaitReadyAt") / 1000)
            watch.assert_clean()
            if verbose and len(cold) == 1:
                print_resources(page)
            context.close()
        context = browser.new_context(viewport={"width": 1280, "height": 900})
        context.add_init_script(init)
        page = context.new_page()
        page.goto(url)
        page.wait_for_selector("main[data-ready=patient]", timeout=30_000)
        for _ in range(runs):
            page.reload()
            page.wait_for_selector("main[data-ready=patient]", timeout=30_000)
            warm.append(page.evaluate("window.afogaitReadyAt") / 1000)
        n_items = page.locator("[data-testid=sessions-timeline] li").count()
        print(f"sessions on the page: {n_items}")
        browser.close()
    return cold, warm


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=int, default=20)
    parser.add_argument("--cycles", type=int, default=3, help="cycles per synthetic session")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--timeout", type=float, default=3600,
                        help="seconds to wait for all the analyses")
    parser.add_argument("--verbose", action="store_true", help="print the first load's requests")
    parser.add_argument("--example", action="store_true",
                        help="upload variants of docs/examples/walk_canonical.csv instead of "
                        "afogait synth sessions")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="afogait-bench-") as tmp:
        work = Path(tmp)
        data_dir = work / "data"
        data_dir.mkdir()
        with running_service(data_dir) as base:
            client = Client(base)
            client.login()
            patient_id = seed_patient(client, work, args.sessions, args.cycles, args.example,
                                      args.timeout)
            cold, warm = measure(base, client.token, patient_id, args.runs, args.verbose)
    source = "docs/examples variants" if args.example else "afogait synth"
    print(f"{args.sessions} sessions from {source}")
    print(f"patient page, first load (fresh context, empty cache, {len(cold)} runs): median "
          f"{statistics.median(cold):.3f} s, max {max(cold):.3f} s (target <= 1 s)")
    print(f"patient page, reload (warm cache, {len(warm)} runs): median "
          f"{statistics.median(warm):.3f} s, max {max(warm):.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
