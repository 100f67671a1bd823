"""Load on loopback against the production configuration, with the raw ingest limit of this
machine measured in the same run.

Starts a PostgreSQL cluster (durable settings) and a redis-server of its own, uvicorn with
several worker processes, and two Celery workers (concurrency 1 each) that analyse what is
uploaded. Then, with the workers analysing:

1. raw ingest limit: the same session files hashed, parsed (``app.imu.io.load_session``) and
   written to disk by a plain script, one process per core;
2. load: ``--devices`` devices upload distinct 10-minute 100 Hz sessions back to back while
   ``--readers`` clinicians read patient pages, session lists, analyses and trends.

Prints accepted uploads/s, p50/p95/p99 latencies, the error rate, the ratio to the raw limit,
the analysis throughput of the two workers and the queue drain time it implies.

    .venv/bin/python bench/load_uploads.py --session /tmp/s600.csv --seconds 60

Without ``--session`` a 10-minute session is synthesised first (about 10 minutes).
"""

from __future__ import annotations

import argparse
import asyncio
import hashlib
import json
import os
import secrets
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import sqlalchemy as sa

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.integration.throwaway import PgCluster, RedisServer, Worker, free_port  # noqa: E402


def variant(base: bytes, n: int) -> bytes:
    """A distinct file (its own sha256) with the same samples: one comment line more."""
    return f"# upload {n} {secrets.token_hex(4)}\n".encode() + base


def percentile(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    values = sorted(values)
    return values[min(len(values) - 1, round(q / 100 * (len(values) - 1)))]


# ------------------------------------------------------------------ raw ingest limit
def _ingest_one(args: tuple[bytes, str]) -> float:
    from app.imu.io import load_session

    raw, folder = args
    t0 = time.perf_counter()
    digest = hashlib.sha256(raw).hexdigest()
    load_session(raw, source_name="session.csv", content_type="text/csv")
    path = Path(folder) / digest
    with open(path, "wb") as fh:
        fh.write(raw)
        fh.flush()
        os.fsync(fh.fileno())
    return time.perf_counter() - t0


def raw_ingest(base: bytes, n_files: int, processes: int) -> dict[str, float]:
    folder = tempfile.mkdtemp(prefix="afogait-raw-")
    files = [(variant(base, 10_000 + i), folder) for i in range(n_files)]
    with ProcessPoolExecutor(processes) as pool:
        list(pool.map(_ingest_one, files[:processes]))  # warm up imports
        t0 = time.perf_counter()
        times = list(pool.map(_ingest_one, files))
        wall = time.perf_counter() - t0
    return {"files_per_s": n_files / wall, "median_s": statistics.median(times)}


# ------------------------------------------------------------------ the service
def start_api(env: dict[str, str], port: int, processes: int, log: Path) -> subprocess.Popen[bytes]:
    proc = subprocess.Popen(
        [
            sys.executable, "-m", "uvicorn", "app.main:create_app", "--factory",
            "--host", "127.0.0.1", "--port", str(port), "--workers", str(processes),
            "--no-access-log", "--log-level", "warning",
        ],
        env=env, cwd=ROOT, stdout=open(log, "wb"), stderr=subprocess.STDOUT,  # noqa: SIM115
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/readyz", timeout=2).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        time.sleep(0.5)
    raise RuntimeError("API did not start:\n" + log.read_text()[-3000:])


async def run_load(
    base_url: str,
    devices: list[dict[str, str]],
    readers: list[dict[str, str]],
    patient_ids: list[str],
    body: bytes,
    seconds: float,
) -> dict[str, Any]:
    uploads: list[tuple[float, int]] = []
    reads: list[tuple[float, int]] = []
    analysis_ids: list[str] = []
    stop = time.monotonic() + seconds
    counter = iter(range(10**9))
    limits = httpx.Limits(max_connections=len(devices) + len(readers) + 4)
    async with httpx.AsyncClient(base_url=base_url, timeout=60, limits=limits) as client:

        async def device_loop(headers: dict[str, str]) -> None:
            while time.monotonic() < stop:
                content = variant(body, next(counter))
                t0 = time.perf_counter()
                try:
                    r = await client.post(
                        "/api/v1/device/sessions",
                        content=content,
                        headers={**headers, "Content-Type": "text/csv"},
                    )
                    status = r.status_code
                    if status == 202:
                        analysis_ids.append(r.json()["analysis_id"])
                except httpx.HTTPError:
                    status = 0
                uploads.append((time.perf_counter() - t0, status))

        async def reader_loop(headers: dict[str, str], k: int) -> None:
            i = 0
            while time.monotonic() < stop:
                pid = patient_ids[(k + i) % len(patient_ids)]
                paths = [
                    f"/api/v1/patients/{pid}",
                    f"/api/v1/patients/{pid}/sessions?limit=20",
                    f"/api/v1/patients/{pid}/trends",
                ]
                if analysis_ids:
                    paths.append(f"/api/v1/analyses/{analysis_ids[-1 - (i % len(analysis_ids))]}")
                for path in paths:
                    t0 = time.perf_counter()
                    try:
                        status = (await client.get(path, headers=headers)).status_code
                    except httpx.HTTPError:
                        status = 0
                    reads.append((time.perf_counter() - t0, status))
                i += 1
                await asyncio.sleep(0.05)

        t0 = time.perf_counter()
        await asyncio.gather(
            *(device_loop(h) for h in devices),
            *(reader_loop(h, k) for k, h in enumerate(readers)),
        )
        wall = time.perf_counter() - t0
    return {"uploads": uploads, "reads": reads, "wall_s": wall}


def summary(samples: list[tuple[float, int]], ok: set[int], wall: float) -> dict[str, Any]:
    lat = [t for t, _ in samples]
    good = [t for t, s in samples if s in ok]
    return {
        "n": len(samples),
        "accepted_per_s": len(good) / wall,
        "error_rate": 1 - len(good) / max(1, len(samples)),
        "p50_ms": 1000 * percentile(lat, 50),
        "p95_ms": 1000 * percentile(lat, 95),
        "p99_ms": 1000 * percentile(lat, 99),
        "statuses": sorted({s for _, s in samples}),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--session", type=Path, help="a 10-minute 100 Hz session CSV")
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--devices", type=int, default=6)
    parser.add_argument("--readers", type=int, default=2)
    parser.add_argument("--api-processes", type=int, default=3)
    parser.add_argument("--raw-files", type=int, default=16)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    if args.session is None:
        args.session = Path(tempfile.mkdtemp()) / "s600.csv"
        full = args.session.with_name("full.csv")
        subprocess.run(
            [
                str(Path(sys.executable).parent / "afogait"), "synth",
                "--stature", "1.78", "--mass", "68.4",
                "--sex", "male", "--k-afo", "3.4", "--afo-side", "left", "--cycles", "520",
                "--seed", "1", "-o", str(full), "--truth", str(full.with_suffix(".json")),
                "--anthropometry", str(ROOT / "tests/data/pilot_anthropometry.json"),
                "--initial", str(ROOT / "tests/data/pilot_afo_left_initial_state.json"),
                "--quiet",
            ],
            check=True, cwd=ROOT,
        )  # fmt: skip
        lines = full.read_bytes().split(b"\n")
        header = sum(1 for line in lines if line.startswith(b"#")) + 1
        args.session.write_bytes(b"\n".join(lines[: header + 60000]) + b"\n")
    body = args.session.read_bytes()

    from app.db.migrate import upgrade

    pg, rd = PgCluster(), RedisServer()
    pg.init()
    pg.start(durable=True)
    rd.start()
    data = Path(tempfile.mkdtemp(prefix="afogait-load-"))
    url = pg.create_database("afogait_load")
    upgrade(url)
    env = {
        **os.environ,
        "AFOGAIT_ENVIRONMENT": "production",
        "AFOGAIT_DATA_DIR": str(data),
        "AFOGAIT_DATABASE_URL": url,
        "AFOGAIT_BROKER_URL": rd.url,
        "AFOGAIT_SECRET_KEY": secrets.token_urlsafe(48),
        "AFOGAIT_QUEUE": "afogait-load",
    }
    port = free_port()
    procs: list[Any] = []
    workers = [Worker(env, "afogait-load", data / f"worker{i}.log") for i in range(2)]
    try:
        for w in workers:
            w.start()
        for w in workers:
            w.wait_ready()
        api = start_api(env, port, args.api_processes, data / "api.log")
        procs.append(api)
        base_url = f"http://127.0.0.1:{port}"

        # clinics, patients and devices through the public API
        from app.api.service import create_user
        from app.db.engine import sessionmaker_for

        with sessionmaker_for(url)() as db:
            for i in range(args.readers):
                create_user(
                    db=db, email=f"clin{i}@load.org", password="load-test-password",
                    role="clinician", organisation="Load Clinic",
                )  # fmt: skip
            db.commit()
        client = httpx.Client(base_url=base_url, timeout=60)
        readers = []
        for i in range(args.readers):
            r = client.post(
                "/api/v1/auth/token",
                data={"username": f"clin{i}@load.org", "password": "load-test-password"},
            )
            r.raise_for_status()
            readers.append({"Authorization": f"Bearer {r.json()['access_token']}"})
        devices, patient_ids = [], []
        for i in range(args.devices):
            p = client.post(
                "/api/v1/patients",
                json={
                    "mrn": f"L-{i}", "display_name": f"Load {i}", "stature_m": 1.78,
                    "mass_kg": 68.4, "sex": "male", "afo_side": "left",
                },
                headers=readers[0],
            ).json()  # fmt: skip
            afo = client.post(
                f"/api/v1/patients/{p['id']}/afos",
                json={"label": "PLS", "stiffness_nm_per_deg": 3.4},
                headers=readers[0],
            ).json()
            dev = client.post(
                f"/api/v1/patients/{p['id']}/devices",
                json={"serial": f"IMU-{i}", "afo_id": afo["id"]},
                headers=readers[0],
            ).json()
            devices.append({"Authorization": f"Bearer {dev['token']}"})
            patient_ids.append(p["id"])

        # the workers start analysing before anything is measured
        for i, h in enumerate(devices[:2]):
            r = client.post(
                "/api/v1/device/sessions",
                content=variant(body, -1 - i),
                headers={**h, "Content-Type": "text/csv"},
            )
            assert r.status_code == 202, r.text
        time.sleep(5)

        raw = raw_ingest(body, args.raw_files, os.cpu_count() or 2)
        engine = sa.create_engine(url)

        def cycles_done() -> int:
            with engine.connect() as conn:
                return int(conn.execute(sa.text("SELECT count(*) FROM cycle_results")).scalar())

        c0, t0 = cycles_done(), time.monotonic()
        result = asyncio.run(run_load(base_url, devices, readers, patient_ids, body, args.seconds))
        c1, t1 = cycles_done(), time.monotonic()
        up = summary(result["uploads"], {202, 200}, result["wall_s"])
        rd_sum = summary(result["reads"], {200}, result["wall_s"])
        with engine.connect() as conn:
            backlog = conn.execute(
                sa.text(
                    "SELECT count(*) FILTER (WHERE status IN ('queued','running')),"
                    " max(n_tasks), count(*) FROM analyses"
                )
            ).one()
        cycles_per_s = (c1 - c0) / (t1 - t0)
        per_session = backlog[1] or 0
        drain_s = (backlog[0] * per_session) / cycles_per_s if cycles_per_s > 0 else float("inf")
        out = {
            "session_bytes": len(body),
            "api_processes": args.api_processes,
            "devices": args.devices,
            "readers": args.readers,
            "seconds": result["wall_s"],
            "raw_ingest_files_per_s": raw["files_per_s"],
            "raw_ingest_median_s": raw["median_s"],
            "uploads": up,
            "reads": rd_sum,
            "ratio_to_raw": up["accepted_per_s"] / raw["files_per_s"],
            "analysis_cycles_per_s": cycles_per_s,
            "cycles_per_session": per_session,
            "analyses_waiting": backlog[0],
            "queue_drain_s_estimated": drain_s,
        }
        if args.json:
            print(json.dumps(out, indent=2))
        else:
            print(
                f"session: {len(body) / 1e6:.2f} MB, {args.devices} devices, "
                f"{args.readers} readers, {args.api_processes} API processes, 2 workers"
            )
            print(
                f"raw ingest limit (hash+parse+write, {os.cpu_count()} processes): "
                f"{raw['files_per_s']:.2f} files/s (median {raw['median_s'] * 1000:.0f} ms)"
            )
            print(
                f"uploads: {up['accepted_per_s']:.2f}/s accepted, p50 {up['p50_ms']:.0f} ms, "
                f"p95 {up['p95_ms']:.0f} ms, p99 {up['p99_ms']:.0f} ms, "
                f"errors {100 * up['error_rate']:.1f} % {up['statuses']}"
            )
            print(f"ratio to raw ingest: {out['ratio_to_raw']:.2f}")
            print(
                f"reads: {rd_sum['n']} , p50 {rd_sum['p50_ms']:.0f} ms, "
                f"p95 {rd_sum['p95_ms']:.0f} ms, p99 {rd_sum['p99_ms']:.0f} ms, "
                f"errors {100 * rd_sum['error_rate']:.1f} % {rd_sum['statuses']}"
            )
            print(
                f"analysis: {cycles_per_s:.3f} cycles/s on 2 workers, {per_session} cycles "
                f"per session, {backlog[0]} analyses waiting -> drain ~{drain_s / 3600:.1f} h"
            )
        return 0
    finally:
        for p in procs:
            p.terminate()
            p.wait(timeout=30)
        for w in workers:
            w.kill_all()
        rd.stop()
        pg.destroy()


if __name__ == "__main__":
    raise SystemExit(main())
