"""The FastAPI application: ``create_app(settings)``."""

from __future__ import annotations

import ctypes
import platform
import sys
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import Depends, FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.staticfiles import StaticFiles

from app import __version__
from app.api import problems
from app.api.jobs import Dispatcher, Reaper
from app.api.middleware import SecurityHeadersMiddleware
from app.api.routes import analyses, auth, health, patients, uploads
from app.api.routes.uploads import upload_executor
from app.db.engine import engine_for, sessionmaker_for
from app.fhir import router as fhir_router
from app.security.ratelimit import RateLimiter
from app.settings import Settings, get_settings
from app.storage import storage_from_settings

FRONTEND_DIR = Path(__file__).resolve().parent.parent / "frontend"

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters
MMAP_THRESHOLD_MAX = 32 * 1024 * 1024  # glibc's largest on 64-bit


def keep_freed_memory(keep_mb: int) -> bool:
    """glibc: serve allocations under 32 MB from the heap and keep up to ``keep_mb`` of freed
    memory mapped (``mallopt``). By default glibc maps each buffer of a few MB (an upload's
    body, its decoded text, its columns) afresh and unmaps it when freed, and every page of it
    is faulted in again on the next request: 4 ms of system CPU per 4.7 MB upload measured
    (``bench/profile_upload.py --service``). True when set."""
    if keep_mb <= 0 or platform.libc_ver()[0] != "glibc":
        return False
    libc = ctypes.CDLL(None)
    mmap_ok = libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_MAX)
    trim_ok = libc.mallopt(M_TRIM_THRESHOLD, keep_mb * 1024 * 1024)
    return bool(mmap_ok and trim_ok)


def create_app(
    settings: Settings | None = None, *, frontend_dir: Path | None = FRONTEND_DIR
) -> FastAPI:
    settings = settings or get_settings()
    settings.ensure_dirs()
    # the process serves many requests on threads: a waiting thread gets the GIL within this
    sys.setswitchinterval(settings.gil_switch_interval_ms / 1000)
    keep_freed_memory(settings.malloc_keep_mb)

    from worker.celery_app import make_celery

    engine = engine_for(settings.effective_database_url)
    sessions = sessionmaker_for(settings.effective_database_url)
    celery = make_celery(settings)
    dispatcher = Dispatcher(celery=celery, sessions=sessions, settings=settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        reaper = None
        if settings.reaper_interval_s > 0:
            reaper = Reaper(dispatcher=dispatcher, interval_s=settings.reaper_interval_s)
            reaper.start()
        try:
            yield
        finally:
            if reaper is not None:
                reaper.stop()

    app = FastAPI(
        title="afogait",
        version=__version__,
        description="Gait analysis for ankle-foot-orthosis wearers: REST and FHIR R4. "
        "Errors are RFC 9457 problem details (application/problem+json) under /api/, and "
        "FHIR OperationOutcome resources (application/fhir+json) under /fhir/.",
        lifespan=lifespan,
        # a JSON body naming a key twice is refused on every route that takes one
        dependencies=[Depends(problems.refuse_duplicate_keys)],
    )
    app.state.settings = settings
    app.state.engine = engine
    app.state.sessionmaker = sessions
    app.state.celery = celery
    app.state.dispatcher = dispatcher
    app.state.storage = storage_from_settings(settings)
    app.state.rate_limiter = RateLimiter(settings)
    app.state.upload_executor = upload_executor(settings)

    problems.install(app, retry_after_s=settings.retry_after_s)
    app.add_middleware(problems.BodyLimitMiddleware, max_bytes=settings.max_body_bytes)

    app.add_middleware(SecurityHeadersMiddleware)  # plain ASGI: no body-stream wrapping

    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST", "PATCH"],
            allow_headers=["Authorization", "Content-Type", "Idempotency-Key"],
        )

    for router in (
        health.router,
        auth.router,
        patients.router,
        uploads.router,
        analyses.router,
        fhir_router,
    ):
        app.include_router(router)

    if frontend_dir is not None and frontend_dir.is_dir():
        app.mount("/", StaticFiles(directory=frontend_dir, html=True), name="frontend")
    return app
