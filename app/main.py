"""The FastAPI application: ``create_app(settings)``."""

from __future__ import annotations

import sys
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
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

def create_app(
    settings: Settings | None = None, *, frontend_dir: Path | None = FRONTEND_DIR
) -> FastAPI:
    settings = settings or get_settings()
    settings.ensure_dirs()
    # the process serves many requests on threads: a waiting thread gets the GIL within this
    sys.setswitchinterval(settings.gil_switch_interval_ms / 1000)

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
        "Errors are RFC 9457 problem details (application/problem+json).",
        lifespan=lifespan,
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
