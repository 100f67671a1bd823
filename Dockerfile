# afogait: one image for the API, the workers and the migration job (see docker-compose.yml).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 \
    AFOGAIT_DATA_DIR=/data NUMBA_CACHE_DIR=/tmp/numba-cache
WORKDIR /srv/afogait

COPY pyproject.toml README.md alembic.ini ./
COPY app ./app
COPY worker ./worker
COPY migrations ./migrations
COPY frontend ./frontend
RUN pip install -e . \
    && useradd --system --uid 10001 --home-dir /srv/afogait afogait \
    && mkdir -p /data && chown afogait /data

USER afogait
VOLUME ["/data"]
EXPOSE 8000
CMD ["afogait", "serve", "--host", "0.0.0.0", "--port", "8000"]
