"""CPU of the stages of one upload outside the service: ``load_session`` (CSV parse and
validation), sha256 and the storage write, for the work tree and optionally another git
revision (exported with ``git archive``), each in a fresh process, side by side.

    .venv/bin/python bench/profile_upload.py --session /tmp/s600.csv --baseline 10bde2f

Medians of ``time.process_time`` over ``--repeat`` runs; the load average is printed, since the
machine is shared.

``--service N`` measures the whole upload inside the service instead, on a throwaway
PostgreSQL (durable) and Redis (``bench/load_uploads.py``'s ``start_stack``; no worker runs,
messages wait in Redis):

1. in-process (the app called through ``httpx.ASGITransport``): the database statements,
   commits and connection checkouts of one upload, counted with SQLAlchemy events;
2. one uvicorn process on loopback, ``N`` sequential uploads: its CPU per upload, and with
   ``--py-spy FILE`` a py-spy profile of it (collapsed stacks in FILE; the frames with the most
   inclusive and self samples are printed), or with ``--perf FILE`` a ``perf record -g`` of it
   (``perf report -i FILE``: the kernel's share too). Its CPU is printed as user + system.

    .venv/bin/python bench/profile_upload.py --session /tmp/s600.csv --service 40 \\
        --py-spy /tmp/p.txt
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def stages(tree: Path, session: Path, repeat: int) -> dict[str, float]:
    sys.path.insert(0, str(tree))
    import app.imu.io as io

    assert Path(io.__file__).resolve().is_relative_to(tree.resolve())
    raw = session.read_bytes()
    text = raw.decode("utf-8-sig")

    def cpu_ms(f) -> float:
        f()
        times = []
        for _ in range(repeat):
            t0 = time.process_time()
            f()
            times.append(time.process_time() - t0)
        return 1000 * sorted(times)[len(times) // 2]

    def parse():
        if "raw" in io._parse_csv.__code__.co_varnames:
            return io._parse_csv(text, "s.csv", raw=raw)
        return io._parse_csv(text, "s.csv")

    table = parse()
    folder = tempfile.mkdtemp(prefix="afogait-profile-")

    def put() -> None:
        fd, path = tempfile.mkstemp(dir=folder)
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
            fh.flush()
            os.fsync(fh.fileno())
        os.unlink(path)

    stages = {
        "load_session": cpu_ms(lambda: io.load_session(raw, source_name="s.csv")),
        "of it: CSV parse": cpu_ms(parse),
        "of it: validation": cpu_ms(lambda: io._validate(table, "s.csv", io.DEFAULT_LIMITS)),
        "sha256": cpu_ms(lambda: hashlib.sha256(raw).hexdigest()),
        "storage write + fsync": cpu_ms(put),
    }
    shutil.rmtree(folder, ignore_errors=True)
    return stages


def _count_statements(env: dict[str, str], body: bytes, n: int) -> dict[str, float]:
    """Statements, commits and pool checkouts per upload, the app in this process."""
    import asyncio

    import httpx
    from sqlalchemy import event

    sys.path.insert(0, str(ROOT / "bench"))
    from load_uploads import make_clinic, variant

    os.environ.update(env)
    from app.db.engine import engine_for
    from app.main import create_app
    from app.settings import Settings

    settings = Settings()
    app = create_app(settings, frontend_dir=None)
    engine = engine_for(settings.effective_database_url)
    counts = {"statements": 0, "commits": 0, "checkouts": 0}
    seen: list[str] = []

    def on_execute(*args: object) -> None:
        counts["statements"] += 1
        seen.append(str(args[2]).split("\n")[0][:90])

    def on_commit(*_: object) -> None:
        counts["commits"] += 1

    def on_checkout(*_: object) -> None:
        counts["checkouts"] += 1

    async def run() -> None:
        transport = httpx.ASGITransport(app=app, client=("127.0.0.1", 5000))
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as client:
            for i in range(n + 1):
                if i == 1:  # the first upload warms caches; count the others
                    event.listen(engine, "before_cursor_execute", on_execute)
                    event.listen(engine, "commit", on_commit)
                    event.listen(engine.pool, "checkout", on_checkout)
                    seen.clear()
                r = await client.post(
                    "/api/v1/device/sessions",
                    content=variant(body, 50_000 + i),
                    headers={**devices[i % len(devices)], "Content-Type": "text/csv"},
                )
                assert r.status_code == 202, r.text

    from fastapi.testclient import TestClient

    with TestClient(app) as tc:
        _, devices, _ = make_clinic(
            settings.effective_database_url, "", "count", 1, 1, 2, client=tc
        )
    asyncio.run(run())
    print("statements of one upload:")
    for line in seen[: len(seen) // n]:
        print("   ", line)
    return {k: v / n for k, v in counts.items()}


def service(args: argparse.Namespace) -> int:
    import httpx

    sys.path.insert(0, str(ROOT / "bench"))
    from load_uploads import make_clinic, start_api, start_stack, tree_cpu_s, variant

    from tests.integration.throwaway import free_port

    body = args.session.read_bytes()
    pg, rd, data, url, env = start_stack("profile")
    api = None
    try:
        counted = subprocess.run(
            [sys.executable, __file__, "--session", str(args.session), "--count-only",
             str(min(args.service, 10))],
            env={**env, "PYTHONPATH": str(ROOT)}, check=True, capture_output=True, text=True,
            cwd=ROOT,
        ).stdout  # fmt: skip
        print(counted.rstrip())
        port = free_port()
        api = start_api(env, port, 1, data / "api.log")
        base = f"http://127.0.0.1:{port}"
        _, devices, _ = make_clinic(url, base, "svc", 1, 2, 8)
        spy = None
        with httpx.Client(base_url=base, timeout=60) as client:

            def upload(i: int) -> float:
                t0 = time.perf_counter()
                r = client.post(
                    "/api/v1/device/sessions",
                    content=variant(body, i),
                    headers={**devices[i % len(devices)], "Content-Type": "text/csv"},
                )
                assert r.status_code == 202, r.text
                return time.perf_counter() - t0

            for i in range(3):
                upload(i)
            if args.py_spy and not args.perf:
                spy = subprocess.Popen(
                    [str(Path(sys.executable).parent / "py-spy"), "record", "-p",
                     str(api.pid), "-r", "250", "--format", "raw", "-o", str(args.py_spy),
                     "--nonblocking"],
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                )  # fmt: skip
                time.sleep(1.0)
            if args.perf:
                spy = subprocess.Popen(
                    ["perf", "record", "-q", "-g", "-p", str(api.pid), "-o", str(args.perf)],
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                )  # fmt: skip
                time.sleep(1.0)
            cpu0, us0 = tree_cpu_s(api.pid), _user_system_s(api.pid)
            walls = [upload(100 + i) for i in range(args.service)]
            cpu1, us1 = tree_cpu_s(api.pid), _user_system_s(api.pid)
        if spy is not None:
            spy.send_signal(2)
            spy.wait(timeout=30)
        print(
            f"uvicorn (1 process), {args.service} sequential uploads of "
            f"{len(body) / 1e6:.2f} MB: {1000 * (cpu1 - cpu0) / args.service:.1f} ms CPU per "
            f"upload (user {1000 * (us1[0] - us0[0]) / args.service:.1f}, system "
            f"{1000 * (us1[1] - us0[1]) / args.service:.1f}), wall median "
            f"{1000 * sorted(walls)[len(walls) // 2]:.0f} ms; load average "
            + "/".join(f"{x:.2f}" for x in os.getloadavg())
        )
        if args.py_spy and args.py_spy.exists():
            _summarise_stacks(args.py_spy)
    finally:
        if api is not None:
            api.terminate()
            api.wait(timeout=30)
        rd.stop()
        pg.destroy()
        shutil.rmtree(data, ignore_errors=True)
    return 0


def _user_system_s(pid: int) -> tuple[float, float]:
    """User and system CPU seconds of one process (all its threads)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    tick = os.sysconf("SC_CLK_TCK")
    return int(fields[11]) / tick, int(fields[12]) / tick


def _summarise_stacks(path: Path, top: int = 45) -> None:
    """Inclusive and self sample shares per frame (function and file) of collapsed stacks."""
    inclusive: dict[str, int] = {}
    own: dict[str, int] = {}
    total = 0
    for line in path.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        if not count.isdigit():
            continue
        n = int(count)
        frames = [f.split(" (")[0] + " " + f.rsplit("/", 1)[-1].split(":")[0].rstrip(")")
                  for f in stack.split(";")[1:]]  # fmt: skip
        total += n
        for f in set(frames):
            inclusive[f] = inclusive.get(f, 0) + n
        if frames:
            own[frames[-1]] = own.get(frames[-1], 0) + n
    print(f"py-spy: {total} samples (all threads, idle included)")
    print("  inclusive:")
    for f, n in sorted(inclusive.items(), key=lambda kv: -kv[1])[:top]:
        print(f"    {100 * n / total:5.1f} %  {f}")
    print("  self:")
    for f, n in sorted(own.items(), key=lambda kv: -kv[1])[:top]:
        print(f"    {100 * n / total:5.1f} %  {f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--session", type=Path, required=True, help="a session CSV")
    parser.add_argument("--service", type=int, metavar="N", help="N uploads to the service")
    parser.add_argument("--py-spy", type=Path, metavar="FILE", help="with --service")
    parser.add_argument(
        "--perf", type=Path, metavar="FILE", help="with --service: perf record -g of the process"
    )
    parser.add_argument("--count-only", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--baseline", metavar="REV", help="git revision to measure beside")
    parser.add_argument("--repeat", type=int, default=11)
    parser.add_argument("--tree", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.count_only:
        counts = _count_statements(dict(os.environ), args.session.read_bytes(), args.count_only)
        print("per upload: " + ", ".join(f"{v:.1f} {k}" for k, v in counts.items()))
        return 0
    if args.service:
        return service(args)
    if args.tree is not None:  # child: one tree
        print(json.dumps(stages(args.tree, args.session, args.repeat)))
        return 0
    trees = {"work tree": ROOT}
    if args.baseline:
        base = Path(tempfile.mkdtemp(prefix="afogait-base-"))
        archive = subprocess.run(
            ["git", "archive", "--format=tar", args.baseline], cwd=ROOT, check=True,
            capture_output=True,
        ).stdout  # fmt: skip
        subprocess.run(["tar", "-x", "-C", str(base)], input=archive, check=True)
        trees = {f"baseline {args.baseline}": base, **trees}
    print(f"{args.session} ({args.session.stat().st_size / 1e6:.2f} MB), load average "
          + "/".join(f"{x:.2f}" for x in os.getloadavg()))  # fmt: skip
    results = {}
    for label, tree in trees.items():
        out = subprocess.run(
            [sys.executable, __file__, "--session", str(args.session), "--tree", str(tree),
             "--repeat", str(args.repeat)],
            check=True, capture_output=True, text=True, cwd=tree,
        ).stdout  # fmt: skip
        results[label] = json.loads(out.strip().splitlines()[-1])
    labels = list(results)
    print(f"{'stage (ms CPU, median)':28s}" + "".join(f"{lab:>22s}" for lab in labels))
    for stage in results[labels[0]]:
        print(f"{stage:28s}" + "".join(f"{results[lab][stage]:22.1f}" for lab in labels))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
