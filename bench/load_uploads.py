"""Load on loopback against the production configuration, with the raw ingest limit of this
machine measured in the same run.

Starts a PostgreSQL cluster (durable settings) and a redis-server of its own, the API as
production runs it since round 4 (docker-compose.yml, deploy/nginx.conf): two uvicorn pools of
the same code, ``--api-processes`` (2) for the reads and ``--ingest-processes`` (3) for the
uploads, the ingest pool ``--ingest-nice`` (5) levels lower; the bench sends the uploads to the
ingest pool and everything else to the reads pool on loopback, as the proxy routes them, with
no proxy process in between (``--ingest-processes 0``: one pool for both, as before round 4).
And two Celery workers (concurrency 1 each) that analyse what is uploaded. Then, with the
workers analysing:

1. raw ingest limit: the same session files hashed, parsed (``app.imu.io.load_session``) and
   written to disk by a plain script, one process per core;
2. load: ``--concurrency`` upload loops send distinct 10-minute 100 Hz sessions back to back,
   each upload from the next of ``--devices`` devices in turn (so that no device passes its
   own rate limit, 120 uploads/min, as a few devices uploading 20/s would), while
   ``--readers`` clinicians read patient pages, session lists, analyses and trends. With
   ``--rate R`` the uploads are paced instead (upload k starts at k / R s; still at most
   ``--concurrency`` in flight): reads and latencies at a given upload rate rather than at the
   most the service accepts.

Prints accepted uploads/s, p50/p95/p99 latencies, the error rate, the ratio to the raw limit,
the analysis throughput of the two workers and the queue drain time it implies, the load
average around each phase and the CPU each process group used during it (API, workers,
PostgreSQL, Redis, this client, everyone else: the machine is shared), and the API's CPU per
accepted upload. The workers lower their own CPU weight (process and autogroup nice,
``AFOGAIT_WORKER_NICE``, 10 in production); ``--worker-nice N`` sets another value (0: the
API's weight).

``--baseline REV`` measures the API of another git revision side by side in the same run (its
tree is exported with ``git archive``; the same PostgreSQL, Redis and workers, its own clinic,
its own raw ingest limit with its own parser), alternating the two in ``--rounds`` rounds
(A B, B A, ...) so that neither always runs on the emptier database or the quieter machine.
The baseline runs in the configuration before round 4 (one pool of
``--baseline-api-processes`` 3; ``--baseline-ingest-processes M`` gives it an ingest pool too).
The exported trees (and a synthesised session) are deleted at the end.

    .venv/bin/python bench/load_uploads.py --session /tmp/s600.csv --seconds 60
    .venv/bin/python bench/load_uploads.py --session /tmp/s600.csv --baseline 10bde2f \
        --candidate HEAD --rounds 2 [--worker-nice 19] [--json]

(``--candidate REV`` measures a committed revision instead of the work tree.)

Without ``--session`` a 10-minute session is synthesised first (about 10 minutes).
"""

from __future__ import annotations

import argparse
import asyncio
import hashlib
import json
import os
import secrets
import shutil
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
        os.posix_fadvise(fh.fileno(), 0, 0, os.POSIX_FADV_DONTNEED)  # as LocalStorage.put
    return time.perf_counter() - t0


def raw_ingest(base: bytes, n_files: int, processes: int) -> dict[str, float]:
    folder = tempfile.mkdtemp(prefix="afogait-raw-")
    files = [(variant(base, 10_000 + i), folder) for i in range(n_files)]
    with ProcessPoolExecutor(processes) as pool:
        list(pool.map(_ingest_one, files[:processes]))  # warm up imports
        t0 = time.perf_counter()
        times = list(pool.map(_ingest_one, files))
        wall = time.perf_counter() - t0
    shutil.rmtree(folder, ignore_errors=True)
    return {"files_per_s": n_files / wall, "median_s": statistics.median(times)}


def raw_ingest_in(tree: Path, session: Path, n_files: int, processes: int) -> dict[str, float]:
    """:func:`raw_ingest` with ``app`` imported from ``tree`` (a fresh process)."""
    out = subprocess.run(
        [sys.executable, __file__, "--raw-only", "--tree", str(tree), "--session", str(session),
         "--raw-files", str(n_files), "--raw-processes", str(processes)],
        check=True, capture_output=True, cwd=tree,
    )  # fmt: skip
    return json.loads(out.stdout.decode().strip().splitlines()[-1])


# ------------------------------------------------------------------ the service
def start_stack(name: str, **extra_env: str) -> tuple[PgCluster, RedisServer, Path, str, dict]:
    """Throwaway PostgreSQL (durable) and Redis, a migrated database ``afogait_<name>``, a data
    directory and the production-configuration environment for API and workers (queue
    ``afogait-<name>``, plus ``extra_env``). Returns (pg, redis, data_dir, database_url, env)."""
    from app.db.migrate import upgrade

    pg, rd = PgCluster(), RedisServer()
    pg.init()
    pg.start(durable=True)
    rd.start()
    data = Path(tempfile.mkdtemp(prefix=f"afogait-{name}-"))
    url = pg.create_database(f"afogait_{name}")
    upgrade(url)
    env = {
        **os.environ,
        "AFOGAIT_ENVIRONMENT": "production",
        "AFOGAIT_DATA_DIR": str(data),
        "AFOGAIT_DATABASE_URL": url,
        "AFOGAIT_BROKER_URL": rd.url,
        "AFOGAIT_SECRET_KEY": secrets.token_urlsafe(48),
        "AFOGAIT_QUEUE": f"afogait-{name}",
        **extra_env,
    }
    return pg, rd, data, url, env


def start_api(
    env: dict[str, str], port: int, processes: int, log: Path, tree: Path = ROOT, nice: int = 0
) -> subprocess.Popen[bytes]:
    """uvicorn with ``processes`` processes, ``nice`` levels below this bench (as ``afogait
    serve --nice``)."""
    proc = subprocess.Popen(
        [
            sys.executable, "-m", "uvicorn", "app.main:create_app", "--factory",
            "--host", "127.0.0.1", "--port", str(port), "--workers", str(processes),
            "--no-access-log", "--log-level", "warning",
        ],
        env={**env, "PYTHONPATH": str(tree)}, cwd=tree,
        stdout=open(log, "wb"), stderr=subprocess.STDOUT,  # noqa: SIM115
        preexec_fn=(lambda: os.nice(nice)) if nice else None,
    )  # fmt: skip
    deadline = time.monotonic() + 600  # imports take minutes on a loaded machine
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/readyz", timeout=2).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        time.sleep(0.5)
    proc.terminate()  # not left running (it would outlive the bench)
    proc.wait(timeout=30)
    raise RuntimeError("API did not start:\n" + log.read_text()[-3000:])


async def run_load(
    base_url: str,
    ingest_url: str,
    devices: list[dict[str, str]],
    readers: list[dict[str, str]],
    patient_ids: list[str],
    body: bytes,
    seconds: float,
    concurrency: int,
    rate: float | None = None,
    read_rate: float | None = None,
) -> dict[str, Any]:
    """``concurrency`` upload loops back to back, or with ``rate`` paced: upload k starts at
    ``k / rate`` s (a loop that is behind starts the next at once, so no more than
    ``concurrency`` are in flight and a slower service accepts fewer). Uploads go to
    ``ingest_url``, reads to ``base_url`` (the same with one API pool). The readers read
    back to back with a 50 ms pause after each patient's pages, or with ``read_rate`` paced
    (read k starts at k / read_rate s, over all readers): the same read load whatever the
    reads' latency, where back to back a faster service is also asked for more reads."""
    uploads: list[tuple[float, int]] = []
    reads: list[tuple[float, int]] = []
    analysis_ids: list[str] = []
    stop = time.monotonic() + seconds
    counter = iter(range(10**9))
    limits = httpx.Limits(max_connections=concurrency + len(readers) + 4)
    turn = iter(range(10**9))
    async with (
        httpx.AsyncClient(base_url=base_url, timeout=60, limits=limits) as client,
        httpx.AsyncClient(base_url=ingest_url, timeout=60, limits=limits) as ingest,
    ):

        slots = iter(range(10**9))
        read_slots = iter(range(10**9))
        start = time.monotonic()

        async def device_loop() -> None:
            while time.monotonic() < stop:
                if rate is not None:
                    due = start + next(slots) / rate
                    if due >= stop:
                        return
                    await asyncio.sleep(max(0.0, due - time.monotonic()))
                headers = devices[next(turn) % len(devices)]
                content = variant(body, next(counter))
                t0 = time.perf_counter()
                try:
                    r = await ingest.post(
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
                    if read_rate is not None:  # read k starts at k / read_rate s
                        due = start + next(read_slots) / read_rate
                        if due >= stop:
                            return
                        await asyncio.sleep(max(0.0, due - time.monotonic()))
                    t0 = time.perf_counter()
                    try:
                        status = (await client.get(path, headers=headers)).status_code
                    except httpx.HTTPError:
                        status = 0
                    reads.append((time.perf_counter() - t0, status))
                i += 1
                if read_rate is None:
                    await asyncio.sleep(0.05)

        t0 = time.perf_counter()
        await asyncio.gather(
            *(device_loop() for _ in range(concurrency)),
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


CLK_TCK = os.sysconf("SC_CLK_TCK")


def tree_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process and its live descendants."""
    total, stack = 0.0, [pid]
    while stack:
        p = stack.pop()
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / CLK_TCK
            for task in Path(f"/proc/{p}/task").iterdir():
                stack += [int(c) for c in (task / "children").read_text().split()]
        except (OSError, ValueError):
            continue
    return total


def machine_cpu_s() -> float:
    """CPU seconds the whole machine spent busy (all cores, /proc/stat)."""
    f = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return (sum(f[:8]) - f[3] - f[4]) / CLK_TCK  # all but idle and iowait


def cpu_snapshot(groups: dict[str, list[int]]) -> dict[str, float]:
    snap = {name: sum(tree_cpu_s(p) for p in pids) for name, pids in groups.items()}
    snap["bench client"] = sum(os.times()[:2])
    snap["machine"] = machine_cpu_s()
    return snap


def load_avg() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def export_tree(rev: str) -> Path:
    """The files of git revision ``rev`` in a temporary directory (``git archive``)."""
    tree = Path(tempfile.mkdtemp(prefix=f"afogait-{rev[:12]}-"))
    archive = subprocess.run(
        ["git", "archive", "--format=tar", rev], cwd=ROOT, check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    return tree


def make_session_file(path: Path) -> None:
    full = path.with_name("full.csv")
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
    path.write_bytes(b"\n".join(lines[: header + 60000]) + b"\n")


def make_clinic(
    url: str,
    base_url: str,
    label: str,
    n_readers: int,
    n_patients: int,
    n_devices: int,
    client: Any = None,
) -> tuple[list[dict[str, str]], list[dict[str, str]], list[str]]:
    """Clinicians (direct in the database), patients with an AFO each and devices spread over
    them (through the API at ``base_url``, or through ``client``)."""
    from app.api.service import create_user
    from app.db.engine import sessionmaker_for

    with sessionmaker_for(url)() as db:
        for i in range(n_readers):
            create_user(
                db=db, email=f"clin{i}@{label}.load.org", password="load-test-password",
                role="clinician", organisation=f"Load Clinic {label}",
            )  # fmt: skip
        db.commit()
    own_client = client is None
    if own_client:
        client = httpx.Client(base_url=base_url, timeout=60)
    readers = []
    for i in range(n_readers):
        r = client.post(
            "/api/v1/auth/token",
            data={"username": f"clin{i}@{label}.load.org", "password": "load-test-password"},
        )
        r.raise_for_status()
        readers.append({"Authorization": f"Bearer {r.json()['access_token']}"})
    patient_ids, afo_ids = [], []
    for i in range(n_patients):
        p = client.post(
            "/api/v1/patients",
            json={
                "mrn": f"L-{label}-{i}", "display_name": f"Load {i}", "stature_m": 1.78,
                "mass_kg": 68.4, "sex": "male", "afo_side": "left",
            },
            headers=readers[0],
        ).json()  # fmt: skip
        afo = client.post(
            f"/api/v1/patients/{p['id']}/afos",
            json={"label": "PLS", "stiffness_nm_per_deg": 3.4},
            headers=readers[0],
        ).json()
        patient_ids.append(p["id"])
        afo_ids.append(afo["id"])
    devices = []
    for i in range(n_devices):
        k = i % n_patients
        dev = client.post(
            f"/api/v1/patients/{patient_ids[k]}/devices",
            json={"serial": f"IMU-{label}-{i}", "afo_id": afo_ids[k]},
            headers=readers[0],
        )
        dev.raise_for_status()
        devices.append({"Authorization": f"Bearer {dev.json()['token']}"})
    if own_client:
        client.close()
    return readers, devices, patient_ids


def raw_only(args: argparse.Namespace) -> int:
    """``--raw-only``: the raw ingest limit with ``app`` imported from ``--tree``."""
    sys.path.insert(0, str(args.tree))
    import app.imu.io

    assert Path(app.imu.io.__file__).resolve().is_relative_to(args.tree.resolve())
    result = raw_ingest(args.session.read_bytes(), args.raw_files, args.raw_processes)
    print(json.dumps(result))
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--session", type=Path, help="a 10-minute 100 Hz session CSV")
    parser.add_argument("--seconds", type=float, default=60.0, help="load per phase")
    parser.add_argument("--concurrency", type=int, default=6, help="upload loops")
    parser.add_argument(
        "--rate",
        type=float,
        default=None,
        help="uploads/s offered (paced, at most --concurrency in flight); default: back to back",
    )
    parser.add_argument("--devices", type=int, default=60, help="device identities in turn")
    parser.add_argument("--patients", type=int, default=6)
    parser.add_argument("--readers", type=int, default=2)
    parser.add_argument(
        "--read-rate", type=float, default=None,
        help="reads/s offered over all readers (paced); default: back to back, 50 ms pause "
        "after each patient's pages",
    )
    parser.add_argument(
        "--api-processes", type=int, default=2,
        help="API processes (the reads pool when --ingest-processes > 0)",
    )
    parser.add_argument(
        "--ingest-processes", type=int, default=3,
        help="processes of a second API pool that takes the uploads (deploy/nginx.conf's "
        "ingest pool; 0: one pool serves uploads and reads)",
    )
    parser.add_argument(
        "--ingest-nice", type=int, default=5,
        help="nice levels the ingest pool runs below the reads pool (afogait serve --nice)",
    )
    parser.add_argument("--raw-files", type=int, default=16)
    parser.add_argument("--raw-processes", type=int, default=os.cpu_count() or 2)
    parser.add_argument("--baseline", metavar="REV", help="git revision to measure beside")
    parser.add_argument(
        "--baseline-api-processes", type=int, default=3,
        help="the baseline's API processes (default 3, one pool: production before round 4)",
    )
    parser.add_argument(
        "--baseline-ingest-processes", type=int, default=0,
        help="the baseline's ingest pool (default 0: none), at --ingest-nice",
    )
    parser.add_argument(
        "--candidate",
        metavar="REV",
        help="git revision measured as 'current' (default: the work tree)",
    )
    parser.add_argument("--rounds", type=int, default=1, help="with --baseline: A B, B A, ...")
    parser.add_argument(
        "--worker-nice",
        type=int,
        default=None,
        help="AFOGAIT_WORKER_NICE of the two Celery workers (default: production's, 10)",
    )
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--raw-only", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--tree", type=Path, default=ROOT, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.raw_only:
        return raw_only(args)

    made: list[Path] = []  # temporary directories of this run, deleted at its end
    if args.session is None:
        made.append(Path(tempfile.mkdtemp(prefix="afogait-session-")))
        args.session = made[-1] / "s600.csv"
        make_session_file(args.session)
    body = args.session.read_bytes()

    # (label, tree, API processes, ingest processes)
    def short(rev: str) -> str:
        return subprocess.run(
            ["git", "rev-parse", "--short", rev], cwd=ROOT, check=True, capture_output=True,
            text=True,
        ).stdout.strip()  # fmt: skip

    current = ("current work tree", ROOT)
    if args.candidate:
        current = (f"current {short(args.candidate)}", export_tree(args.candidate))
        made.append(current[1])
    variants: list[tuple[str, Path, int, int]] = [
        (*current, args.api_processes, args.ingest_processes)
    ]
    if args.baseline:
        tree = export_tree(args.baseline)
        made.append(tree)
        variants.insert(
            0,
            (
                f"baseline {short(args.baseline)}", tree, args.baseline_api_processes,
                args.baseline_ingest_processes,
            ),
        )  # fmt: skip
    phases: list[tuple[str, Path, int, int]] = []
    for r in range(args.rounds if args.baseline else 1):
        phases += variants if r % 2 == 0 else variants[::-1]

    extra = {} if args.worker_nice is None else {"AFOGAIT_WORKER_NICE": str(args.worker_nice)}
    pg, rd, data, url, env = start_stack("load", **extra)
    workers = [Worker(env, "afogait-load", data / f"worker{i}.log") for i in range(2)]
    engine = sa.create_engine(url)

    def cycles_done() -> int:
        with engine.connect() as conn:
            return int(conn.execute(sa.text("SELECT count(*) FROM cycle_results")).scalar())

    api: subprocess.Popen[bytes] | None = None
    ingest_api: subprocess.Popen[bytes] | None = None
    clinics: dict[str, tuple[list[dict[str, str]], list[dict[str, str]], list[str]]] = {}
    results: list[dict[str, Any]] = []
    try:
        for w in workers:
            w.start()
        for w in workers:
            w.wait_ready()
        # the nice value the workers' pool processes run at (they set it themselves)
        worker_nice = sorted(
            {os.getpriority(os.PRIO_PROCESS, pid) for w in workers for pid in w.children()}
        )
        primed = False
        for k, (label, tree, processes, ingest_processes) in enumerate(phases):
            port = free_port()
            api = start_api(env, port, processes, data / f"api{k}.log", tree)
            base_url = ingest_url = f"http://127.0.0.1:{port}"
            if ingest_processes:
                # the two pools of deploy/nginx.conf, reached on loopback as the proxy routes
                # (uploads to the ingest pool, everything else to the reads pool), without a
                # proxy process in between
                iport = free_port()
                ingest_api = start_api(
                    env, iport, ingest_processes, data / f"ingest{k}.log", tree,
                    nice=args.ingest_nice,
                )  # fmt: skip
                ingest_url = f"http://127.0.0.1:{iport}"
            if label not in clinics:
                clinics[label] = make_clinic(
                    url, base_url, label.split()[0], args.readers, args.patients, args.devices
                )
            readers, devices, patient_ids = clinics[label]
            if not primed:  # the workers start analysing before anything is measured
                for i, h in enumerate(devices[:2]):
                    r = httpx.post(
                        f"{ingest_url}/api/v1/device/sessions",
                        content=variant(body, -1 - i),
                        headers={**h, "Content-Type": "text/csv"},
                        timeout=60,
                    )
                    assert r.status_code == 202, r.text
                primed = True
                time.sleep(5)
            load_before = load_avg()
            raw = raw_ingest_in(tree, args.session, args.raw_files, args.raw_processes)
            postmaster = int((pg.data / "postmaster.pid").read_text().split()[0])
            groups = {
                "API": [api.pid],
                **({"API ingest": [ingest_api.pid]} if ingest_api is not None else {}),
                "workers": [w.proc.pid for w in workers if w.proc is not None],
                "PostgreSQL": [postmaster],
                "Redis": [rd.proc.pid] if getattr(rd, "proc", None) else [],
            }
            c0, t0 = cycles_done(), time.monotonic()
            load_mid = load_avg()
            cpu0 = cpu_snapshot(groups)
            run = asyncio.run(
                run_load(
                    base_url, ingest_url, devices, readers, patient_ids, body, args.seconds,
                    args.concurrency, args.rate, args.read_rate,
                )
            )
            cpu1 = cpu_snapshot(groups)
            c1, t1 = cycles_done(), time.monotonic()
            load_after = load_avg()
            for proc in (api, ingest_api):
                if proc is not None:
                    proc.terminate()
                    proc.wait(timeout=30)
            api = ingest_api = None
            up = summary(run["uploads"], {202, 200}, run["wall_s"])
            rd_sum = summary(run["reads"], {200}, run["wall_s"])
            with engine.connect() as conn:
                backlog = conn.execute(
                    sa.text(
                        "SELECT count(*) FILTER (WHERE status IN ('queued','running')),"
                        " max(n_tasks), count(*) FROM analyses"
                    )
                ).one()
            cycles_per_s = (c1 - c0) / (t1 - t0)
            per_session = backlog[1] or 0
            drain_s = (
                (backlog[0] * per_session) / cycles_per_s if cycles_per_s > 0 else float("inf")
            )
            cpu = {k: (cpu1[k] - cpu0[k]) / (t1 - t0) for k in cpu0}  # cores busy
            cpu["others (not this bench)"] = cpu["machine"] - sum(
                v for k, v in cpu.items() if k != "machine"
            )
            n_ok = max(1, round(up["accepted_per_s"] * run["wall_s"]))
            api_cores = cpu["API"] + cpu.get("API ingest", 0.0)
            out = {
                "variant": label,
                "cpu_cores_busy": cpu,
                "api_cpu_ms_per_accepted_upload": 1000 * api_cores * (t1 - t0) / n_ok,
                "session_bytes": len(body),
                "api_processes": processes,
                "ingest_processes": ingest_processes,
                "ingest_nice": args.ingest_nice if ingest_processes else None,
                "devices": args.devices,
                "concurrency": args.concurrency,
                "offered_uploads_per_s": args.rate,
                "readers": args.readers,
                "offered_reads_per_s": args.read_rate,
                "worker_nice": "/".join(map(str, worker_nice)),
                "seconds": run["wall_s"],
                "load_avg_before_raw_during_after": [load_before, load_mid, load_after],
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
            results.append(out)
            if not args.json:
                print_phase(out, args.raw_processes)
        if args.json:
            print(json.dumps(results, indent=2))
        return 0
    finally:
        for proc in (api, ingest_api):
            if proc is not None:
                proc.terminate()
                proc.wait(timeout=30)
        for w in workers:
            w.kill_all()
        rd.stop()
        pg.destroy()
        shutil.rmtree(data, ignore_errors=True)  # the stored sessions: gigabytes per run
        for folder in made:  # exported trees, a synthesised session
            shutil.rmtree(folder, ignore_errors=True)


def print_phase(out: dict[str, Any], raw_processes: int) -> None:
    up, rd_sum = out["uploads"], out["reads"]
    print(
        f"== {out['variant']}: {out['session_bytes'] / 1e6:.2f} MB sessions, "
        f"{out['concurrency']} upload loops over {out['devices']} devices, {out['readers']} "
        f"readers, "
        + (
            f"API pools of {out['api_processes']} (reads) and {out['ingest_processes']} "
            f"(uploads, nice +{out['ingest_nice']}) processes"
            if out["ingest_processes"]
            else f"{out['api_processes']} API processes"
        )
        + ", 2 workers "
        f"(nice {out['worker_nice']}), {out['seconds']:.0f} s"
        + (
            f", paced at {out['offered_uploads_per_s']:g} uploads/s"
            if out["offered_uploads_per_s"]
            else ""
        )
        + (
            f", reads paced at {out['offered_reads_per_s']:g}/s"
            if out["offered_reads_per_s"]
            else ""
        )
        + "; load average (1/5/15 min) "
        + " -> ".join(out["load_avg_before_raw_during_after"])
    )
    print(
        f"raw ingest limit (hash+parse+write, {raw_processes} processes): "
        f"{out['raw_ingest_files_per_s']:.2f} files/s "
        f"(median {out['raw_ingest_median_s'] * 1000:.0f} ms)"
    )
    print(
        f"uploads: {up['accepted_per_s']:.2f}/s accepted, p50 {up['p50_ms']:.0f} ms, "
        f"p95 {up['p95_ms']:.0f} ms, p99 {up['p99_ms']:.0f} ms, "
        f"errors {100 * up['error_rate']:.1f} % {up['statuses']}"
    )
    print(f"ratio to raw ingest: {out['ratio_to_raw']:.2f}")
    print(
        "CPU (cores busy): "
        + ", ".join(f"{k} {v:.2f}" for k, v in out["cpu_cores_busy"].items())
        + f"; API {out['api_cpu_ms_per_accepted_upload']:.0f} ms CPU per accepted upload"
        " (reads included)"
    )
    print(
        f"reads: {rd_sum['n']}, p50 {rd_sum['p50_ms']:.0f} ms, "
        f"p95 {rd_sum['p95_ms']:.0f} ms, p99 {rd_sum['p99_ms']:.0f} ms, "
        f"errors {100 * rd_sum['error_rate']:.1f} % {rd_sum['statuses']}"
    )
    print(
        f"analysis: {out['analysis_cycles_per_s']:.3f} cycles/s on 2 workers, "
        f"{out['cycles_per_session']} cycles per session, {out['analyses_waiting']} analyses "
        f"waiting -> drain ~{out['queue_drain_s_estimated'] / 3600:.1f} h",
        flush=True,
    )


if __name__ == "__main__":
    raise SystemExit(main())
