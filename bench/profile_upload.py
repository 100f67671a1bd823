"""CPU of the stages of one upload outside the service: ``load_session`` (CSV parse and
validation), sha256 and the storage write, for the work tree and optionally another git
revision (exported with ``git archive``), each in a fresh process, side by side.

    .venv/bin/python bench/profile_upload.py --session /tmp/s600.csv --baseline 10bde2f

Medians of ``time.process_time`` over ``--repeat`` runs; the load average is printed, since the
machine is shared.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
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

    return {
        "load_session": cpu_ms(lambda: io.load_session(raw, source_name="s.csv")),
        "of it: CSV parse": cpu_ms(parse),
        "of it: validation": cpu_ms(lambda: io._validate(table, "s.csv", io.DEFAULT_LIMITS)),
        "sha256": cpu_ms(lambda: hashlib.sha256(raw).hexdigest()),
        "storage write + fsync": cpu_ms(put),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--session", type=Path, required=True, help="a session CSV")
    parser.add_argument("--baseline", metavar="REV", help="git revision to measure beside")
    parser.add_argument("--repeat", type=int, default=11)
    parser.add_argument("--tree", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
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
