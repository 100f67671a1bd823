# Production-shaped deployment: PostgreSQL, Redis, a one-shot migration job, a reverse proxy
# (nginx, deploy/nginx.conf: the only published port, 8000) in front of two API pools of the
# same image, and the Celery workers (scale with `docker compose up --scale worker=N`). The
# proxy routes uploads (/api/v1/device/..., POST /api/v1/devices/{id}/sessions) to `ingest` and
# everything else to `api`, so clinicians' reads never share a process with an upload; the
# ingest pool and the workers run at a lower CPU weight (cpu_shares; nice does not reach across
# containers). Raw session files live on the shared `sessions` volume (an S3-compatible store
# can replace it, see app/storage.py).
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

  proxy:
    image: nginx:1.27
    volumes:
      - ./deploy/nginx.conf:/etc/nginx/nginx.conf:ro
    ports:
      - "8000:8080"
    depends_on:
      api:
        condition: service_healthy
      ingest:
        condition: service_healthy
    restart: unless-stopped

  # the reads pool: clinicians, the dashboard, EHR clients, logins (reached through the proxy
  # only, which sets X-Forwarded-For: the audit log records the caller's address)
  api:
    build: .
    command: ["afogait", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "2",
              "--no-worker", "--no-migrate", "--forwarded-allow-ips", "*"]
    environment: *afogait-env
    volumes:
      - sessions:/data
    expose:
      - "8000"
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    healthcheck: &api-health
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 10
    restart: unless-stopped

  # the ingest pool: device uploads (hash, parse, validate, store, queue), at a third of the
  # reads pool's CPU weight (about 5 nice levels: 335 against 1024)
  ingest:
    build: .
    command: ["afogait", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "3",
              "--no-worker", "--no-migrate", "--forwarded-allow-ips", "*"]
    cpu_shares: 335
    environment: *afogait-env
    volumes:
      - sessions:/data
    expose:
      - "8000"
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    healthcheck: *api-health
    restart: unless-stopped

  # `afogait worker` consumes every queue (AFOGAIT_QUEUE.cycles, .simulate, .whatif, .prepare and
  # the default queue, in that order: worker/queues.py), so each replica finishes the analyses
  # already started before it takes a new session's prepare task
  worker:
    build: .
    command: ["afogait", "worker", "--concurrency", "2"]
    # batch work takes the CPU the API leaves: the weight of nice 10 (AFOGAIT_WORKER_NICE,
    # which inside a container only ranks the worker's own processes)
    cpu_shares: 110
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
