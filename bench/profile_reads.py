"""CPU of one read alone: one uvicorn process of a revision on a PostgreSQL database of its
own (created on 127.0.0.1:5432, dropped after), a clinician reading a patient page, a session
list, the trends and an analysis, ``--n`` times each in turn; prints the server process's CPU
(user + system, from /proc) and the client's wall p50 per read.

    .venv/bin/python bench/profile_reads.py [--baseline 67bd204] [--n 300]

``--baseline REV`` measures that revision's API (exported with ``git archive``) first, the
work tree's second, each on a database of its own.
"""

from __future__ import annotations

import argparse
import os
import secrets
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import psycopg

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.integration.throwaway import free_port  # noqa: E402
from tests.service_helpers import imu_csv  # noqa: E402

PG_ADMIN = "postgresql://postgres@127.0.0.1:5432/test"
CLK_TCK = os.sysconf("SC_CLK_TCK")


def process_cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def measure(tree: Path, n: int) -> dict[str, tuple[float, float]]:
    name = f"afogait_reads_{secrets.token_hex(4)}"
    with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    url = f"postgresql+psycopg://postgres@127.0.0.1:5432/{name}"
    data = Path(tempfile.mkdtemp(prefix="afogait-reads-"))
    env = {
        **os.environ, "AFOGAIT_ENVIRONMENT": "test", "AFOGAIT_DATA_DIR": str(data),
        "AFOGAIT_DATABASE_URL": url, "AFOGAIT_REAPER_INTERVAL_S": "0", "PYTHONPATH": str(tree),
    }  # fmt: skip
    proc = None
    try:
        subprocess.run(
            [sys.executable, "-c", f"from app.db.migrate import upgrade; upgrade({url!r})"],
            env=env, cwd=tree, check=True,
        )  # fmt: skip
        subprocess.run(
            [sys.executable, "-m", "app.cli", "user", "create", "--email", "c@reads.org",
             "--role", "clinician", "--organisation", "Reads", "--password-stdin"],
            env=env, cwd=tree, check=True, input=b"load-test-password\n",
            stdout=subprocess.DEVNULL,
        )  # fmt: skip
        port = free_port()
        proc = subprocess.Popen(
            [sys.executable, "-m", "uvicorn", "app.main:create_app", "--factory", "--port",
             str(port), "--no-access-log", "--log-level", "warning"],
            env=env, cwd=tree,
        )  # fmt: skip
        client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60)
        deadline = time.monotonic() + 600
        while time.monotonic() < deadline:
            try:
                if client.get("/readyz").status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        token = client.post(
            "/api/v1/auth/token", data={"username": "c@reads.org", "password": "load-test-password"}
        ).json()["access_token"]
        h = {"Authorization": f"Bearer {token}"}
        pid = client.post(
            "/api/v1/patients",
            json={"mrn": "R-1", "display_name": "Reads", "stature_m": 1.78, "mass_kg": 68.4,
                  "sex": "male", "afo_side": "left"},
            headers=h,
        ).json()["id"]  # fmt: skip
        afo = client.post(
            f"/api/v1/patients/{pid}/afos", json={"label": "PLS", "stiffness_nm_per_deg": 3.4},
            headers=h,
        ).json()["id"]  # fmt: skip
        device = client.post(
            f"/api/v1/patients/{pid}/devices", json={"serial": "R-IMU", "afo_id": afo}, headers=h
        ).json()["token"]
        analysis = client.post(
            "/api/v1/device/sessions", content=imu_csv(),
            headers={"Authorization": f"Bearer {device}", "Content-Type": "text/csv"},
        ).json()["analysis_id"]  # fmt: skip
        reads = {
            "patient": f"/api/v1/patients/{pid}",
            "session list": f"/api/v1/patients/{pid}/sessions?limit=20",
            "trends": f"/api/v1/patients/{pid}/trends",
            "analysis": f"/api/v1/analyses/{analysis}",
        }
        for _ in range(50):  # warm up
            for path in reads.values():
                assert client.get(path, headers=h).status_code == 200
        out = {}
        for what, path in reads.items():
            cpu0, walls = process_cpu_s(proc.pid), []
            for _ in range(n):
                t0 = time.perf_counter()
                assert client.get(path, headers=h).status_code == 200
                walls.append(time.perf_counter() - t0)
            cpu = (process_cpu_s(proc.pid) - cpu0) / n
            out[what] = (1000 * cpu, 1000 * sorted(walls)[n // 2])
        return out
    finally:
        if proc is not None:
            proc.terminate()
            proc.wait(timeout=30)
        with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        shutil.rmtree(data, ignore_errors=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", metavar="REV")
    parser.add_argument("--n", type=int, default=300, help="reads of each kind")
    args = parser.parse_args()
    trees: list[tuple[str, Path]] = []
    made: list[Path] = []
    if args.baseline:
        tree = Path(tempfile.mkdtemp(prefix=f"afogait-{args.baseline[:12]}-"))
        made.append(tree)
        archive = subprocess.run(
            ["git", "archive", "--format=tar", args.baseline], cwd=ROOT, check=True,
            capture_output=True,
        ).stdout  # fmt: skip
        subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
        trees.append((f"baseline {args.baseline}", tree))
    trees.append(("work tree", ROOT))
    try:
        for label, tree in trees:
            print(f"== {label}, load average {'/'.join(f'{x:.2f}' for x in os.getloadavg())}")
            for what, (cpu_ms, wall_ms) in measure(tree, args.n).items():
                print(f"{what:13s} server CPU {cpu_ms:.2f} ms per read, wall p50 {wall_ms:.2f} ms")
    finally:
        for folder in made:
            shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
