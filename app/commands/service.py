"""Service subcommands: ``serve``, ``worker``, ``user create``, ``client create``,
``jobs purge``, ``db upgrade`` / ``db downgrade`` / ``db backfill-recorded-at``."""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
from typing import TypedDict

from app.commands.embedded_worker import EmbeddedWorker
from app.errors import InputError
from app.settings import Settings

log = logging.getLogger("afogait.serve")


def register(subparsers: argparse._SubParsersAction) -> None:
    serve = subparsers.add_parser(
        "serve",
        help="run the REST/FHIR service (and, by default, a Celery worker alongside)",
        description="Apply migrations, start a Celery worker process and serve the API and the "
        "dashboard. With no AFOGAIT_* settings everything lives in AFOGAIT_DATA_DIR (./var): "
        "SQLite, a filesystem broker, and the raw session files.",
    )
    serve.add_argument("--host", default="127.0.0.1")
    serve.add_argument(
        "--port", type=int, default=int(os.environ.get("AFOGAIT_PORT", "8000")),
        help="port (default: $AFOGAIT_PORT or 8000)",
    )
    serve.add_argument("--workers", type=int, default=1, help="API processes (uvicorn)")
    serve.add_argument(
        "--no-worker", action="store_true", help="do not start a Celery worker alongside"
    )
    serve.add_argument(
        "--no-migrate", action="store_true", help="do not apply migrations first"
    )
    serve.add_argument(
        "--worker-concurrency", type=int, default=None, help="processes of the embedded worker"
    )
    serve.add_argument(
        "--nice",
        type=int,
        default=0,
        choices=range(20),
        metavar="N",
        help="run the API processes N nice levels lower (0-19; they inherit it): the device "
        "ingest pool beside a reads pool on one host, so reads never wait behind uploads (in "
        "containers, give the ingest container a lower CPU weight instead; docker-compose.yml)",
    )
    serve.add_argument(
        "--forwarded-allow-ips",
        default=None,
        metavar="IPS",
        help="behind a reverse proxy: take the caller's address from X-Forwarded-For (and the "
        "scheme from X-Forwarded-Proto) when the connection comes from one of these addresses "
        "(comma-separated, or '*' when only the proxy can reach this port), so the audit log "
        "and the rate limits see the caller, not the proxy",
    )
    serve.set_defaults(func=run_serve)

    worker = subparsers.add_parser("worker", help="run a Celery worker for analyses")
    worker.add_argument("--concurrency", type=int, default=None, help="pool processes")
    worker.add_argument("--loglevel", default="INFO")
    worker.add_argument(
        "--exit-with-parent", type=int, default=None, metavar="PID",
        help="stop (SIGTERM) when process PID, which started this worker, dies; exit at once "
        "if it has died already (Linux; what `afogait serve` starts its embedded worker with)",
    )
    worker.set_defaults(func=run_worker)

    user = subparsers.add_parser("user", help="manage users")
    user_sub = user.add_subparsers(dest="user_command", metavar="ACTION", required=True)
    create = user_sub.add_parser("create", help="create a user (and its organisation if new)")
    create.add_argument("--email", required=True)
    create.add_argument("--role", choices=["clinician", "admin"], required=True)
    create.add_argument("--organisation", required=True, help="organisation (clinic) name")
    create.add_argument(
        "--password-stdin",
        action="store_true",
        required=True,
        help="read the password from the first line of stdin",
    )
    create.set_defaults(func=run_user_create)

    client = subparsers.add_parser("client", help="manage EHR clients (OAuth2 client credentials)")
    client_sub = client.add_subparsers(dest="client_command", metavar="ACTION", required=True)
    ccreate = client_sub.add_parser("create", help="create a read-only EHR client")
    ccreate.add_argument(
        "--organisation", required=True, help="an existing organisation's exact name"
    )
    ccreate.add_argument(
        "--create-organisation",
        action="store_true",
        help="create the organisation when no organisation has that name",
    )
    ccreate.add_argument("--name", required=True)
    ccreate.add_argument(
        "--scope",
        action="append",
        choices=["api.read", "fhir.read"],
        default=None,
        help="scopes granted (default both)",
    )
    ccreate.set_defaults(func=run_client_create)

    jobs = subparsers.add_parser("jobs", help="maintenance of background jobs")
    jobs_sub = jobs.add_subparsers(dest="jobs_command", metavar="ACTION", required=True)
    purge = jobs_sub.add_parser(
        "purge",
        help="delete finished simulation jobs older than AFOGAIT_SIMULATION_RETENTION_DAYS",
        description="Delete simulation jobs (POST /api/v1/simulate) that succeeded or failed "
        "more than AFOGAIT_SIMULATION_RETENTION_DAYS (default 7) ago, as each reaper round of "
        "the API does. Session and what-if analyses, sessions and patients are never touched.",
    )
    purge.set_defaults(func=run_jobs_purge)

    db = subparsers.add_parser("db", help="database migrations and maintenance")
    db_sub = db.add_subparsers(dest="db_command", metavar="ACTION", required=True)
    up = db_sub.add_parser("upgrade", help="apply migrations (default: to head)")
    up.add_argument("revision", nargs="?", default="head")
    up.set_defaults(func=run_db_upgrade)
    down = db_sub.add_parser("downgrade", help="revert migrations (e.g. to base)")
    down.add_argument("revision")
    down.set_defaults(func=run_db_downgrade)
    backfill = db_sub.add_parser(
        "backfill-recorded-at",
        help="give sessions stored without a recording time the start_time of their file",
        description="For each session whose recorded_at is unknown (uploaded before the file's "
        "start_time was read), read its stored file as an upload does and store the start "
        "time in UTC. Prints a JSON document: the sessions filled, and those it cannot fill "
        "with the reason (no start_time in the file, file missing or unreadable, not a "
        "session). Safe to run again: it only looks at sessions still without recorded_at. "
        "Exit code 0 also when some cannot be filled; non-zero on an error (e.g. the database "
        "unavailable).",
    )
    backfill.add_argument(
        "--dry-run", action="store_true", help="list what would be filled, write nothing"
    )
    backfill.set_defaults(func=run_db_backfill_recorded_at)


def _settings() -> Settings:
    from app.settings import get_settings

    settings = get_settings()
    settings.ensure_dirs()
    return settings


def run_db_upgrade(args: argparse.Namespace) -> int:
    from app.db.migrate import upgrade

    upgrade(_settings().effective_database_url, args.revision)
    return 0


def run_db_downgrade(args: argparse.Namespace) -> int:
    from app.db.migrate import downgrade

    downgrade(_settings().effective_database_url, args.revision)
    return 0


def run_db_backfill_recorded_at(args: argparse.Namespace) -> int:
    import sqlalchemy.exc

    from app.api.service import backfill_recorded_at
    from app.db.engine import session_scope
    from app.storage import storage_from_settings

    settings = _settings()
    try:
        with session_scope(settings.effective_database_url) as db:
            done = backfill_recorded_at(
                db=db,
                storage=storage_from_settings(settings),
                settings=settings,
                dry_run=args.dry_run,
            )
    except (sqlalchemy.exc.OperationalError, sqlalchemy.exc.InterfaceError) as exc:
        print(
            f"afogait db backfill-recorded-at: error: the database is unavailable "
            f"({type(exc.orig or exc).__name__}); nothing more was filled",
            file=sys.stderr,
        )
        return 1
    doc = {
        "dry_run": args.dry_run,
        "filled": [
            {"session_id": str(sid), "recorded_at": at.isoformat().replace("+00:00", "Z")}
            for sid, at in done.filled
        ],
        "unfilled": [
            {"session_id": str(sid), "source_name": name, "reason": reason}
            for sid, name, reason in done.unfilled
        ],
    }
    print(json.dumps(doc))
    return 0


def run_jobs_purge(args: argparse.Namespace) -> int:
    from app.api.jobs import purge_finished_simulations
    from app.db.engine import sessionmaker_for

    settings = _settings()
    deleted = purge_finished_simulations(
        sessions=sessionmaker_for(settings.effective_database_url), settings=settings
    )
    print(json.dumps({"deleted": deleted, "retention_days": settings.simulation_retention_days}))
    return 0


def run_user_create(args: argparse.Namespace) -> int:
    from app.api.service import create_user
    from app.db.engine import session_scope

    password = sys.stdin.readline().rstrip("\r\n")
    if not password:
        raise InputError("no password on stdin", field="password")
    settings = _settings()
    with session_scope(settings.effective_database_url) as db:
        user = create_user(
            db=db,
            email=args.email,
            password=password,
            role=args.role,
            organisation=args.organisation,
        )
        db.commit()
        doc = {
            "id": str(user.id),
            "email": user.email,
            "role": user.role,
            "organisation_id": str(user.organisation_id),
        }
    print(json.dumps(doc))
    return 0


def run_client_create(args: argparse.Namespace) -> int:
    from app.api.service import create_client
    from app.db.engine import session_scope
    from app.security.principal import CLIENT_SCOPES

    settings = _settings()
    scopes = frozenset(args.scope) if args.scope else CLIENT_SCOPES
    with session_scope(settings.effective_database_url) as db:
        client, secret = create_client(
            db=db,
            organisation=args.organisation,
            name=args.name,
            scopes=scopes,
            create_organisation=args.create_organisation,
        )
        db.commit()
        doc = {
            "client_id": client.client_id,
            "client_secret": secret,
            "scopes": client.scopes.split(),
            "organisation_id": str(client.organisation_id),
        }
    print(json.dumps(doc))
    return 0


def worker_command(*, concurrency: int, loglevel: str = "INFO", queue: str) -> list[str]:
    from worker.queues import consumed_queues

    return [
        sys.executable,
        "-m",
        "celery",
        "-A",
        "worker.celery_app:celery_app",
        "worker",
        f"--loglevel={loglevel}",
        f"--concurrency={concurrency}",
        "--pool=prefork",
        "-Q",
        ",".join(consumed_queues(queue)),  # every queue, most urgent first (worker/queues.py)
        "--without-gossip",
        "--without-mingle",
        "--without-heartbeat",
    ]


def _terminate_with_parent() -> bool:
    """In the embedded worker's process: SIGTERM it when `afogait serve` dies; whether the
    kernel was asked to (Linux only: a no-op elsewhere).

    Linux's PR_SET_PDEATHSIG (kept across the exec into Celery), so a serve process that is
    killed (not only one that exits through its ``finally``) leaves no orphaned Celery worker
    behind.
    """
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    pr_set_pdeathsig = 1
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(pr_set_pdeathsig, signal.SIGTERM, 0, 0, 0)
    return True


def run_worker(args: argparse.Namespace) -> int:
    # the parent may have died while this interpreter started, before the kernel was asked to
    # signal its death: then nobody would stop this worker
    if (args.exit_with_parent is not None and _terminate_with_parent()
            and os.getppid() != args.exit_with_parent):
        print(f"afogait worker: process {args.exit_with_parent}, which started it, has "
              "exited; not starting", file=sys.stderr)
        return 0
    settings = _settings()
    concurrency = args.concurrency or settings.embedded_worker_concurrency
    cmd = worker_command(concurrency=concurrency, loglevel=args.loglevel, queue=settings.queue)
    os.execv(cmd[0], cmd)  # replaces this process: signals reach Celery directly
    return 0  # pragma: no cover


class _ProxyOptions(TypedDict, total=False):
    """uvicorn.run's proxy settings that ``serve`` passes."""

    proxy_headers: bool
    forwarded_allow_ips: str


def run_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from app.db.migrate import upgrade

    settings = _settings()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if not args.no_migrate:
        upgrade(settings.effective_database_url)
    env = {**os.environ, "AFOGAIT_DATA_DIR": str(settings.data_path)}
    worker: EmbeddedWorker | None = None
    if not args.no_worker:
        concurrency = args.worker_concurrency or settings.embedded_worker_concurrency
        # `afogait worker` in a session of its own: a Ctrl-C or a SIGTERM to serve's process
        # group does not stop it behind serve's back (the supervisor would take that for a
        # crash during the shutdown); serve stops it on the way out, and the kernel (exit with
        # parent) when serve is killed
        worker = EmbeddedWorker(
            [sys.executable, "-m", "app.cli", "worker", f"--concurrency={concurrency}",
             f"--exit-with-parent={os.getpid()}"],
            popen_kwargs={"env": env, "start_new_session": True},
        )
        worker.start()  # and restarted should it exit while the service runs
    if args.nice:
        os.nice(args.nice)  # after the embedded worker started (it sets its own nice value)
    # X-Forwarded-For only from the proxies named: uvicorn's own default would trust it from
    # 127.0.0.1, so any local process could write another caller's address into the audit log
    proxy: _ProxyOptions = {"proxy_headers": False}
    if args.forwarded_allow_ips is not None:
        proxy = {"proxy_headers": True, "forwarded_allow_ips": args.forwarded_allow_ips}
    # uvicorn (0.29 on) shuts down on SIGTERM, puts back the handler it found and raises the
    # signal again: the default action would end serve there, before the `finally` stops the
    # worker (the kernel then did, with a SIGTERM per thread of serve the worker passed to as
    # they ended). A SystemExit instead runs it.
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
    try:
        if args.workers > 1:
            os.environ["AFOGAIT_DATA_DIR"] = str(settings.data_path)
            uvicorn.run(
                "app.main:create_app",
                factory=True,
                host=args.host,
                port=args.port,
                workers=args.workers,
                **proxy,
            )
        else:
            from app.main import create_app

            uvicorn.run(create_app(settings), host=args.host, port=args.port, **proxy)
    finally:
        if worker is not None:
            stop_embedded_worker(worker)
    return 0


def stop_embedded_worker(worker: EmbeddedWorker, timeout_s: float = 60.0) -> None:
    """serve's way out: stop the embedded worker (SIGTERM, killed after ``timeout_s``), with
    SIGTERM and SIGINT ignored meanwhile and the handlers found put back afterwards.

    Stopping already, a repeated SIGTERM or Ctrl-C is not to cut the wait short: uvicorn has
    put Python's SIGINT handler back, and a KeyboardInterrupt raised inside the bounded wait
    skipped the kill after the timeout, the thread's join then waited without bound, and a
    third Ctrl-C left the worker running without serve. A handler, not SIG_IGN, which a
    worker restarted meanwhile would inherit through exec."""
    found = {s: signal.signal(s, _ignore_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        worker.stop(signal.SIGTERM, timeout_s)
    finally:
        for signum, handler in found.items():
            signal.signal(signum, handler)


def _exit_on_sigterm(signum: int, frame: object) -> None:
    raise SystemExit(0)


def _ignore_signal(signum: int, frame: object) -> None:
    pass
