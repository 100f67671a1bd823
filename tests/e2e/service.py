"""The real afogait service for browser tests and the dashboard benchmark: ``afogait serve`` on a
free localhost port with a temporary AFOGAIT_DATA_DIR (SQLite, filesystem broker, a real Celery
worker), a clinician user, and a small REST client for seeding."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.parse
import urllib.request
from contextlib import contextmanager, suppress
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
AFOGAIT = [sys.executable, "-m", "app.cli"]
EMAIL = "clinician@example.org"
PASSWORD = "correct horse battery"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run(args: list[str], env: dict, stdin: str | None = None) -> str:
    done = subprocess.run([*AFOGAIT, *args], input=stdin, capture_output=True, text=True,
                          env=env, cwd=REPO, timeout=300)
    if done.returncode != 0:
        raise RuntimeError(f"afogait {' '.join(args)} failed: {done.stderr[-2000:]}")
    return done.stdout


class Client:
    """Minimal JSON client of the REST API (stdlib only)."""

    def __init__(self, base: str) -> None:
        self.base = base
        self.token: str | None = None

    def request(self, method: str, path: str, body=None, *, headers=None, raw: bytes | None = None):
        data = raw
        hdrs = {"Accept": "application/json", **(headers or {})}
        if body is not None:
            data = json.dumps(body).encode()
            hdrs["Content-Type"] = "application/json"
        if self.token and "Authorization" not in hdrs:
            hdrs["Authorization"] = f"Bearer {self.token}"
        req = urllib.request.Request(self.base + path, data=data, method=method, headers=hdrs)
        try:
            with urllib.request.urlopen(req, timeout=60) as response:
                text = response.read().decode()
        except urllib.error.HTTPError as exc:
            raise RuntimeError(f"{method} {path}: {exc.code} {exc.read().decode()[:500]}") from None
        return json.loads(text) if text else None

    def login(self, email: str = EMAIL, password: str = PASSWORD) -> None:
        form = urllib.parse.urlencode({"grant_type": "password", "username": email,
                                       "password": password}).encode()
        answer = self.request("POST", "/api/v1/auth/token", raw=form,
                              headers={"Content-Type": "application/x-www-form-urlencoded"})
        self.token = answer["access_token"]

    def upload(self, device_token: str, raw: bytes, content_type: str = "text/csv") -> dict:
        return self.request("POST", "/api/v1/device/sessions", raw=raw, headers={
            "Authorization": f"Bearer {device_token}", "Content-Type": content_type})

    def wait_analysis(self, analysis_id: str, timeout_s: float = 600) -> dict:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            analysis = self.request("GET", f"/api/v1/analyses/{analysis_id}")
            if analysis["status"] in {"succeeded", "failed"}:
                return analysis
            time.sleep(0.5)
        raise TimeoutError(f"analysis {analysis_id} still running after {timeout_s} s")


@contextmanager
def running_service(data_dir: Path, *, worker_concurrency: int = 2):
    """Start ``afogait serve`` (API + embedded worker) and yield its base URL; stop the whole
    process group afterwards."""
    env = {**os.environ, "AFOGAIT_DATA_DIR": str(data_dir)}
    env = {k: v for k, v in env.items() if not k.startswith("AFOGAIT_") or k == "AFOGAIT_DATA_DIR"}
    _run(["db", "upgrade"], env)
    _run(["user", "create", "--email", EMAIL, "--role", "clinician", "--organisation",
          "Test clinic", "--password-stdin"], env, stdin=PASSWORD + "\n")
    port = free_port()
    log = open(data_dir / "serve.log", "w")  # noqa: SIM115 - closed below
    process = subprocess.Popen(
        [*AFOGAIT, "serve", "--host", "127.0.0.1", "--port", str(port),
         "--worker-concurrency", str(worker_concurrency)],
        env=env, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                with urllib.request.urlopen(base + "/healthz", timeout=2):
                    break
            except OSError:
                if process.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError("afogait serve did not start: " +
                                       (data_dir / "serve.log").read_text()[-3000:]) from None
                time.sleep(0.3)
        yield base
    finally:
        with suppress(ProcessLookupError):  # a test may have killed serve itself
            os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
        with suppress(ProcessLookupError):  # the embedded worker shares the group
            os.killpg(process.pid, signal.SIGKILL)
        log.close()
