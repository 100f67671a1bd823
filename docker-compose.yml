# Production-shaped deployment: PostgreSQL, Redis, a one-shot migration job, the API and the
# Celery workers (scale with `docker compose up --scale worker=N`). Raw session files live on
# the shared `sessions` volume (an S3-compatible store can replace it, see app/storage.py).
# Set AFOGAIT_SECRET_KEY (>= 32 characters) and POSTGRES_PASSWORD in the environment or .env.

x-afogait-env: &afogait-env
  AFOGAIT_ENVIRONMENT: production
  AFOGAIT_DATABASE_URL: postgresql+psycopg://afogait:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}@postgres:5432/afogait
  AFOGAIT_BROKER_URL: redis://redis:6379/0
  AFOGAIT_SECRET_KEY: ${AFOGAIT_SECRET_KEY:?set AFOGAIT_SECRET_KEY}
  AFOGAIT_DATA_DIR: /data
  AFOGAIT_REAPER_INTERVAL_S: "30"

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: afogait
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}
      POSTGRES_DB: afogait
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U afogait -d afogait"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  redis:
    image: redis:7
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec"]
    volumes:
      - redisdata:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  migrate:
    build: .
    command: ["afogait", "db", "upgrade"]
    environment: *afogait-env
    volumes:
      - sessions:/data
    depends_on:
      postgres:
        condition: service_healthy
    restart: "no"

  api:
    build: .
    command: ["afogait", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "2",
              "--no-worker", "--no-migrate"]
    environment: *afogait-env
    volumes:
      - sessions:/data
    ports:
      - "8000:8000"
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 10
    restart: unless-stopped

  # `afogait worker` consumes every queue (AFOGAIT_QUEUE.cycles, .simulate, .whatif, .prepare and
  # the default queue, in that order: worker/queues.py), so each replica finishes the analyses
  # already started before it takes a new session's prepare task
  worker:
    build: .
    command: ["afogait", "worker", "--concurrency", "2"]
    environment: *afogait-env
    volumes:
      - sessions:/data
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD-SHELL", "celery -A worker.celery_app:celery_app inspect ping -d celery@$$HOSTNAME --timeout 5"]
      interval: 30s
      timeout: 10s
      retries: 5
    stop_grace_period: 60s
    restart: unless-stopped

volumes:
  pgdata:
  redisdata:
  sessions:
