"""Service settings from ``AFOGAIT_*`` environment variables (pydantic-settings).

With nothing set, everything lives under ``AFOGAIT_DATA_DIR`` (default ``./var``): a SQLite
database, kombu's ``filesystem://`` broker, a ``db+sqlite://`` Celery result backend and the raw
session files. Production sets ``AFOGAIT_DATABASE_URL`` (PostgreSQL), ``AFOGAIT_BROKER_URL``
(Redis) and a real ``AFOGAIT_SECRET_KEY``; the placeholder secret is refused outside development.
"""

from __future__ import annotations

import os
import secrets
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

PLACEHOLDER_SECRET = "change-me-development-only"
"""Refused in production; elsewhere replaced by a generated key (:attr:`Settings.signing_key`)."""


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="AFOGAIT_", extra="ignore")

    environment: Literal["development", "test", "production"] = "development"
    data_dir: Path = Path("var")
    database_url: str | None = Field(default=None, repr=False)  # may hold a password
    broker_url: str | None = Field(default=None, repr=False)
    result_backend: str | None = Field(default=None, repr=False)
    queue: str = "afogait"
    secret_key: str = Field(default=PLACEHOLDER_SECRET, repr=False)  # never printed/logged
    access_token_ttl_s: int = Field(default=3600, gt=0)
    storage_dir: Path | None = None

    max_upload_bytes: int = Field(default=32 * 1024 * 1024, gt=0)
    max_body_bytes: int = Field(default=1024 * 1024, gt=0)
    """A JSON request body (or the token form) larger than this is refused with 413 before it
    is parsed; uploads have ``max_upload_bytes``. The largest a client sends, a what-if with 100
    stiffnesses or a simulation with its parameters and initial state, is a few kB."""
    analysis_lease_s: int = Field(default=900, gt=0)
    analysis_max_attempts: int = Field(default=3, gt=0)
    analysis_backlog_wait_s: int = Field(default=6 * 3600, ge=0)
    """While the broker's queues hold messages ahead of an analysis (a backlog), the reaper
    renews a lease that ran out instead of re-sending the analysis or counting an attempt, for
    at most this long after the analysis was created (0: never; :func:`app.api.jobs.reap_stale`)."""
    task_time_limit_s: int = Field(default=1800, gt=0)
    reaper_interval_s: float = Field(default=30.0, ge=0)
    simulation_retention_days: float = Field(default=7.0, gt=0)
    """Finished (succeeded or failed) simulation jobs (``POST /api/v1/simulate``) older than
    this, counted from ``finished_at``, are deleted by each reaper round (and by
    ``afogait jobs purge``). Session and what-if analyses are never deleted by it."""
    embedded_worker_concurrency: int = Field(default=1, gt=0)
    worker_nice: int | None = Field(default=None, ge=0, le=19)
    """Nice value (process and autogroup) a Celery worker lowers itself to, so that the
    analysis (batch work) takes the CPU uploads and reads leave; 0 = the API's weight.
    Default: 10 in production, 0 otherwise (tests and development)."""
    gil_switch_interval_ms: float = Field(default=0.5, gt=0, le=100)
    """How long an API thread may hold the GIL while another waits for it
    (``sys.setswitchinterval``; Python's default is 5 ms). Reads, the event loop and each
    database round trip wait for it behind the CPU-bound part of an upload."""
    upload_nice: int = Field(default=5, ge=0, le=19)
    """Nice levels an API process's upload threads (hash, parse, validate, store) run below its
    other threads, so that reads and the event loop get the CPU first."""
    upload_threads: int = Field(default=4, gt=0, le=64)
    """Uploads one API process parses and stores at once (more wait for a thread)."""
    malloc_keep_mb: int = Field(default=256, ge=0)
    """glibc only: an API process keeps up to this much freed memory mapped for reuse (and
    serves buffers under 32 MB from its heap), so an upload's 4-6 MB buffers are not mapped,
    faulted in page by page and unmapped again on every request; 0 = glibc's defaults."""
    retry_after_s: int = Field(default=5, gt=0)
    cors_origins: list[str] = Field(default_factory=list)
    rate_limit_storage: str | None = Field(default=None, repr=False)
    """``limits`` storage URL; default: the broker's Redis, else ``memory://`` (per process)."""
    login_rate_limit: str = "20/minute"
    """Token requests per (client address, account)."""
    login_ip_rate_limit: str = "100/minute"
    """Token requests per client address."""
    upload_rate_limit: str = "120/minute"
    """Uploads per device."""
    simulate_rate_limit: str = "20/minute"
    """Simulation requests per user (POST /api/v1/simulate)."""

    @model_validator(mode="after")
    def _refuse_placeholder_secret(self) -> Settings:
        if self.environment == "production" and self.secret_key == PLACEHOLDER_SECRET:
            raise ValueError("AFOGAIT_SECRET_KEY must be set in production")
        if self.environment == "production" and len(self.secret_key) < 32:
            raise ValueError("AFOGAIT_SECRET_KEY must be at least 32 characters in production")
        if any(not o.startswith(("https://", "http://")) for o in self.cors_origins):
            raise ValueError("AFOGAIT_CORS_ORIGINS lists exact origins (https://host:port), no '*'")
        return self

    # ------------------------------------------------------------------ derived values
    @property
    def data_path(self) -> Path:
        return self.data_dir.resolve()

    @property
    def effective_database_url(self) -> str:
        return self.database_url or f"sqlite:///{self.data_path / 'afogait.sqlite3'}"

    @property
    def effective_worker_nice(self) -> int:
        if self.worker_nice is not None:
            return self.worker_nice
        return 10 if self.environment == "production" else 0

    @property
    def effective_broker_url(self) -> str:
        return self.broker_url or "filesystem://"

    @property
    def broker_is_filesystem(self) -> bool:
        return self.effective_broker_url.startswith("filesystem://")

    @property
    def broker_folder(self) -> Path:
        return self.data_path / "broker"

    @property
    def effective_result_backend(self) -> str:
        if self.result_backend:
            return self.result_backend
        if self.effective_broker_url.startswith(("redis://", "rediss://")):
            return self.effective_broker_url
        return f"db+sqlite:///{self.data_path / 'celery-results.sqlite3'}"

    @property
    def effective_storage_dir(self) -> Path:
        return (self.storage_dir or self.data_path / "sessions").resolve()

    @property
    def signing_key(self) -> str:
        """The key that signs access tokens. Outside production, with the placeholder secret,
        a random key is generated once and kept in ``AFOGAIT_DATA_DIR/secret.key`` (shared by
        every process using that directory)."""
        if self.secret_key != PLACEHOLDER_SECRET:
            return self.secret_key
        path = self.data_path / "secret.key"
        if not path.exists():
            self.data_path.mkdir(parents=True, exist_ok=True)
            fd = os.open(path.with_suffix(".tmp"), os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "w") as fh:
                fh.write(secrets.token_urlsafe(48))
            os.replace(path.with_suffix(".tmp"), path)
        return path.read_text().strip()

    def ensure_dirs(self) -> None:
        self.data_path.mkdir(parents=True, exist_ok=True)
        self.effective_storage_dir.mkdir(parents=True, exist_ok=True)
        if self.broker_is_filesystem:
            for sub in ("in", "processed", "control"):
                (self.broker_folder / sub).mkdir(parents=True, exist_ok=True)


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    return Settings()
