"""Redis and then PostgreSQL restarted during uploads, on servers of our own, against the
production configuration (uvicorn workers, two Celery workers, the reaper in the API).

Devices upload distinct copies of the example walk back to back; Redis is SIGKILLed and
restarted (no persistence: queued messages die with it), later PostgreSQL is stopped
(immediate) and restarted. Prints, per phase, how many uploads were accepted, answered 503
(and whether every 503 carried Retry-After), answered anything else, and the time from each
restart to the first accepted upload; then checks that every acknowledged session is in the
database and that their analyses all finish (the reaper re-sends what Redis lost).

    .venv/bin/python bench/faults_outage.py
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import httpx
import sqlalchemy as sa

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from load_uploads import start_api, start_stack  # noqa: E402

from tests.integration.throwaway import Worker, free_port  # noqa: E402

WALK = (ROOT / "docs" / "examples" / "walk_canonical.csv").read_bytes()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--devices", type=int, default=4)
    parser.add_argument("--outage-s", type=float, default=5.0)
    parser.add_argument("--drain-timeout-s", type=float, default=900.0)
    args = parser.parse_args()

    from app.api.service import create_user
    from app.db.engine import sessionmaker_for
    pg, rd, data, url, env = start_stack(
        "outage",
        AFOGAIT_REAPER_INTERVAL_S="2",
        AFOGAIT_ANALYSIS_LEASE_S="60",
        AFOGAIT_ANALYSIS_MAX_ATTEMPTS="20",
        AFOGAIT_UPLOAD_RATE_LIMIT="100000/minute",
    )
    workers = [Worker(env, "afogait-outage", data / f"worker{i}.log") for i in range(2)]
    api = None
    try:
        for w in workers:
            w.start()
        for w in workers:
            w.wait_ready()
        port = free_port()
        api = start_api(env, port, 2, data / "api.log")
        client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30)
        with sessionmaker_for(url)() as db:
            create_user(
                db=db, email="c@outage.org", password="outage-password", role="clinician",
                organisation="Outage Clinic",
            )  # fmt: skip
            db.commit()
        tok = client.post(
            "/api/v1/auth/token", data={"username": "c@outage.org", "password": "outage-password"}
        ).json()["access_token"]
        clin = {"Authorization": f"Bearer {tok}"}
        devices = []
        for i in range(args.devices):
            p = client.post(
                "/api/v1/patients",
                json={
                    "mrn": f"O-{i}", "display_name": f"Outage {i}", "stature_m": 1.72,
                    "mass_kg": 68.0, "sex": "female", "afo_side": "left",
                },
                headers=clin,
            ).json()  # fmt: skip
            afo = client.post(
                f"/api/v1/patients/{p['id']}/afos",
                json={"label": "PLS", "stiffness_nm_per_deg": 1.2},
                headers=clin,
            ).json()
            dev = client.post(
                f"/api/v1/patients/{p['id']}/devices",
                json={"serial": f"O-{i}", "afo_id": afo["id"]},
                headers=clin,
            ).json()
            devices.append({"Authorization": f"Bearer {dev['token']}"})

        phase = ["before"]
        log: list[tuple[float, str, int, bool]] = []
        acked: dict[str, str] = {}
        pending: list[bytes] = []  # a device keeps a refused file and retries it (as an IMU)
        stop = threading.Event()
        lock = threading.Lock()
        serial = iter(range(10**9))

        def device(headers: dict[str, str]) -> None:
            with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30) as c:
                body = None
                while not stop.is_set():
                    if body is None:
                        body = f"# copy {next(serial)}\n".encode() + WALK
                    try:
                        r = c.post(
                            "/api/v1/device/sessions",
                            content=body,
                            headers={**headers, "Content-Type": "text/csv"},
                        )
                        status, retry = r.status_code, "retry-after" in r.headers
                    except httpx.HTTPError:
                        status, retry = 0, False
                    with lock:
                        log.append((time.monotonic(), phase[0], status, retry))
                        if status in (200, 202):
                            acked[r.json()["session_id"]] = r.json()["analysis_id"]
                    if status in (200, 202):
                        body = None
                    else:
                        time.sleep(0.5)
                    time.sleep(0.2)
                if body is not None:
                    pending.append(body)

        threads = [threading.Thread(target=device, args=(h,)) for h in devices]
        for t in threads:
            t.start()
        time.sleep(10)
        phase[0] = "redis down"
        rd.stop()
        time.sleep(args.outage_s)
        rd.start()
        redis_back = time.monotonic()
        phase[0] = "after redis"
        time.sleep(10)
        phase[0] = "postgres down"
        pg.stop()
        time.sleep(args.outage_s)
        pg.start(durable=True)
        pg_back = time.monotonic()
        phase[0] = "after postgres"
        time.sleep(10)
        stop.set()
        for t in threads:
            t.join()

        print(
            f"{args.devices} devices, outages of {args.outage_s:.0f} s, 2 API processes, 2 workers"
        )
        for name in ("before", "redis down", "after redis", "postgres down", "after postgres"):
            rows = [r for r in log if r[1] == name]
            counts = Counter(s for _, _, s, _ in rows)
            no_retry = sum(1 for _, _, s, retry in rows if s == 503 and not retry)
            print(
                f"  {name:15s} {dict(sorted(counts.items()))}  503 without Retry-After: {no_retry}"
            )
        for name, back in (("redis", redis_back), ("postgres", pg_back)):
            first = min((t for t, _, s, _ in log if t >= back and s in (200, 202)), default=None)
            took = f"{first - back:.1f} s" if first else "never"
            print(f"  first accepted upload after {name} restart: {took}")
        bad = [s for _, _, s, _ in log if s not in (200, 202, 503)]
        print(f"  answers other than 2xx/503: {len(bad)} {Counter(bad)}")

        engine = sa.create_engine(url)
        with engine.connect() as conn:
            stored = {str(r[0]) for r in conn.execute(sa.text("SELECT id FROM sessions"))}
        lost = set(acked) - stored
        print(f"  acknowledged sessions: {len(acked)}, missing from the database: {len(lost)}")
        deadline = time.monotonic() + args.drain_timeout_s
        ids = list(acked.values())
        while time.monotonic() < deadline:
            with engine.connect() as conn:
                left = conn.execute(
                    sa.text(
                        "SELECT count(*) FROM analyses WHERE status IN ('queued','running') "
                        "AND id = ANY(CAST(:ids AS uuid[]))"
                    ),
                    {"ids": ids},
                ).scalar()
            if left == 0:
                break
            time.sleep(2)
        with engine.connect() as conn:
            states = dict(
                conn.execute(
                    sa.text(
                        "SELECT status, count(*) FROM analyses "
                        "WHERE id = ANY(CAST(:ids AS uuid[])) GROUP BY status"
                    ),
                    {"ids": ids},
                ).all()
            )
            dup = conn.execute(
                sa.text(
                    "SELECT count(*) FROM (SELECT analysis_id, index FROM cycle_results "
                    "GROUP BY analysis_id, index HAVING count(*) > 1) d"
                )
            ).scalar()
        print(f"  analyses of acknowledged sessions: {states}; duplicate cycle rows: {dup}")
        return 0 if not lost and not bad and not dup else 1
    finally:
        if api is not None:
            api.terminate()
            api.wait(timeout=30)
        for w in workers:
            w.kill_all()
        rd.stop()
        pg.destroy()


if __name__ == "__main__":
    raise SystemExit(main())
