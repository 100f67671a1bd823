"""The deployment with two API pools: the proxy (deploy/nginx.conf) sends every upload route to
the ingest pool and every other route to the reads pool, docker-compose.yml runs the pools the
proxy names, and ``afogait serve`` lowers a pool's CPU weight (``--nice``) and, behind the
proxy, takes the caller's address from X-Forwarded-For (``--forwarded-allow-ips``)."""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[3]
NGINX = ROOT / "deploy" / "nginx.conf"
COMPOSE = ROOT / "docker-compose.yml"


def nginx_conf() -> str:
    """deploy/nginx.conf without its comments."""
    return re.sub(r"#[^\n]*", "", NGINX.read_text())


def _locations(conf: str) -> list[tuple[str, str, str]]:
    """(modifier, pattern, upstream) of each ``location`` block with a ``proxy_pass``."""
    found = re.findall(
        r"location\s+(?:(~\*?|\^~|=)\s+)?(\S+)\s*\{\s*proxy_pass\s+http://(\w+);", conf
    )
    return [(mod, pattern, upstream) for mod, pattern, upstream in found]


def route(conf: str, path: str) -> str:
    """The upstream nginx picks for ``path``: an exact match, else the longest prefix unless
    a regex (in file order) matches and the prefix is not ``^~``."""
    locations = _locations(conf)
    for mod, pattern, upstream in locations:
        if mod == "=" and path == pattern:
            return upstream
    prefixes = [(p, m, u) for m, p, u in locations if m in ("", "^~") and path.startswith(p)]
    best = max(prefixes, key=lambda x: len(x[0]), default=None)
    if best is None or best[1] != "^~":
        for mod, pattern, upstream in locations:
            flags = re.IGNORECASE if mod == "~*" else 0
            if mod.startswith("~") and re.search(pattern, path, flags):
                return upstream
    assert best is not None, f"no location for {path}"
    return best[2]


def _concrete(path: str) -> str:
    return re.sub(r"\{[^}]+\}", "0b8f8a4e-1f0e-4c39-9f55-0d4f4ad6c2f1", path)


def test_the_proxy_sends_uploads_to_ingest_and_everything_else_to_reads(tmp_path) -> None:
    from app.main import create_app
    from app.settings import Settings

    conf = nginx_conf()
    app = create_app(
        Settings(data_dir=tmp_path, environment="test", reaper_interval_s=0), frontend_dir=None
    )
    uploads, others = [], []
    for path, operations in app.openapi()["paths"].items():
        is_upload = "post" in operations and re.fullmatch(
            r"/api/v1/(device|devices/\{[^}]+\})/sessions", path
        )
        (uploads if is_upload else others).append(path)
    assert sorted(uploads) == ["/api/v1/device/sessions", "/api/v1/devices/{device_id}/sessions"]
    for path in uploads:
        assert route(conf, _concrete(path)) == "afogait_ingest", path
    assert len(others) > 20  # every other route of the API and FHIR
    for path in [*others, "/", "/index.html", "/openapi.json"]:
        assert route(conf, _concrete(path)) == "afogait_reads", path
    # the upstreams are the compose services of the two pools
    servers = dict(re.findall(r"upstream\s+(\w+)\s*\{\s*server\s+([\w.-]+):8000;", conf))
    assert servers == {"afogait_reads": "api", "afogait_ingest": "ingest"}


def test_compose_runs_both_pools_behind_the_proxy_only() -> None:
    services = yaml.safe_load(COMPOSE.read_text())["services"]
    assert services["proxy"]["ports"] == ["8000:8080"]
    assert re.search(r"\blisten\s+8080;", nginx_conf())
    for name in ("api", "ingest"):
        command = services[name]["command"]
        assert command[:2] == ["afogait", "serve"], name
        assert "ports" not in services[name], name  # reached through the proxy only
        assert command[command.index("--forwarded-allow-ips") + 1] == "*", name
        assert "--no-worker" in command and "--no-migrate" in command, name
    # trusting the header from anyone is safe only if the proxy overwrites it with the peer's
    # address: an appended client-supplied value would reach the audit log and the login limit
    assert re.search(r"proxy_set_header\s+X-Forwarded-For\s+\$remote_addr;", nginx_conf())
    assert "proxy_add_x_forwarded_for" not in nginx_conf()
    # the ingest pool and the workers weigh less than the reads pool (default 1024)
    assert "cpu_shares" not in services["api"]
    assert services["worker"]["cpu_shares"] < services["ingest"]["cpu_shares"] < 1024


@pytest.fixture
def serve(monkeypatch, tmp_path):
    """``afogait serve`` with uvicorn.run and os.nice recorded instead of run."""
    import uvicorn

    from app.commands import service
    from app.settings import get_settings

    monkeypatch.setenv("AFOGAIT_DATA_DIR", str(tmp_path))
    get_settings.cache_clear()
    calls: dict[str, Any] = {"nice": []}
    monkeypatch.setattr(uvicorn, "run", lambda app, **kw: calls.update(app=app, **kw))
    monkeypatch.setattr(service.os, "nice", lambda n: calls["nice"].append(n))
    parser = argparse.ArgumentParser()
    service.register(parser.add_subparsers())

    def run(*argv: str) -> dict[str, Any]:
        calls.clear()
        calls["nice"] = []
        args = parser.parse_args(["serve", "--no-worker", "--no-migrate", *argv])
        assert args.func(args) == 0
        return dict(calls)

    yield run
    get_settings.cache_clear()


def test_serve_lowers_the_pool_and_trusts_only_the_named_proxy(serve) -> None:
    pool = serve("--workers", "3", "--nice", "5", "--forwarded-allow-ips", "10.0.0.2")
    assert pool["nice"] == [5]
    assert pool["workers"] == 3 and pool["app"] == "app.main:create_app"
    assert (pool["proxy_headers"], pool["forwarded_allow_ips"]) == (True, "10.0.0.2")
    plain = serve("--workers", "3")
    assert plain["nice"] == [] and plain["proxy_headers"] is False
    assert "forwarded_allow_ips" not in plain
    single = serve("--forwarded-allow-ips", "*")  # one process: the app object itself
    assert single["forwarded_allow_ips"] == "*" and single["proxy_headers"] is True
    assert not isinstance(single["app"], str)
    # one process without the option: no forwarded header is trusted, not even from 127.0.0.1
    alone = serve()
    assert alone["proxy_headers"] is False and "forwarded_allow_ips" not in alone


def test_serve_refuses_a_nice_value_out_of_range(serve) -> None:
    with pytest.raises(SystemExit):
        serve("--nice", "20")
