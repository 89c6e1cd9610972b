# The team stack: PostgreSQL, a Prefect server, an MLflow tracking server and a process worker.
#
#   cp .env.example .env                 # then set every password and secret in it
#   docker compose up -d --build         # postgres, prefect-server, mlflow, worker
#   docker compose run --rm worker prefect work-pool create rlformulate --type process
#   docker compose run --rm worker prefect --no-prompt deploy --all
#   docker compose --profile dask up -d  # adds a Dask scheduler and two Dask workers
#
# Ports are bound to 127.0.0.1. Artifacts (policies, plots, result.json) go through the MLflow
# server (--serve-artifacts), so the worker needs no disk shared with anyone. The variables with
# defaults below (hosts, ports, the artifact path) are what the native stack test
# (tests/flows/test_stack.py) sets to run these same commands on loopback without Docker.
#
# Both servers ask for credentials from .env. MLflow runs its basic-auth app: on first start it creates
# the admin user MLFLOW_TRACKING_USERNAME with MLFLOW_TRACKING_PASSWORD (MLflow 3.18 ships no default
# password and refuses the old one, password1234); its user store is basic_auth.db in the mlflow-auth
# volume. Prefect checks PREFECT_SERVER_API_AUTH_STRING ("user:password"); every client sends it as
# PREFECT_API_AUTH_STRING. Only the health checks (/health, /api/health) answer without them.
name: rlformulate

x-project: &project
  image: rlformulate:latest
  build:
    context: .
    dockerfile: Dockerfile
  restart: unless-stopped

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: ${POSTGRES_USER:-rlformulate}
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env (see .env.example)}
      POSTGRES_DB: prefect
    volumes:
      - postgres-data:/var/lib/postgresql/data
      - ./docker/postgres-init.sql:/docker-entrypoint-initdb.d/10-mlflow.sql:ro
    ports:
      - "127.0.0.1:${POSTGRES_PORT:-5432}:5432"
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U $${POSTGRES_USER} -d prefect"]
      interval: 5s
      timeout: 5s
      retries: 20
    restart: unless-stopped

  prefect-server:
    <<: *project
    command: ["prefect", "server", "start", "--host", "${BIND_HOST:-0.0.0.0}", "--port", "${PREFECT_PORT:-4200}",
              "--analytics-off"]
    environment:
      PREFECT_SERVER_DATABASE_CONNECTION_URL: "postgresql+asyncpg://${POSTGRES_USER:-rlformulate}:${POSTGRES_PASSWORD}@${POSTGRES_HOST:-postgres}:${DB_PORT:-5432}/prefect"
      PREFECT_UI_API_URL: "http://127.0.0.1:${PREFECT_PORT:-4200}/api"
      PREFECT_SERVER_API_AUTH_STRING: "${PREFECT_API_AUTH_STRING:?set PREFECT_API_AUTH_STRING (user:password) in .env}"
    ports:
      - "127.0.0.1:${PREFECT_PORT:-4200}:${PREFECT_PORT:-4200}"
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request as u; u.urlopen('http://127.0.0.1:${PREFECT_PORT:-4200}/api/health', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 30

  mlflow:
    <<: *project
    command: ["mlflow", "server", "--app-name", "basic-auth",
              "--backend-store-uri", "postgresql://${POSTGRES_USER:-rlformulate}:${POSTGRES_PASSWORD}@${POSTGRES_HOST:-postgres}:${DB_PORT:-5432}/mlflow",
              "--serve-artifacts", "--artifacts-destination", "${MLFLOW_ARTIFACTS:-/mlartifacts}",
              "--host", "${BIND_HOST:-0.0.0.0}", "--port", "${MLFLOW_PORT:-5000}", "--workers", "${MLFLOW_WORKERS:-4}",
              "--allowed-hosts", "mlflow:${MLFLOW_PORT:-5000},localhost:${MLFLOW_PORT:-5000},127.0.0.1:${MLFLOW_PORT:-5000}"]
    environment:
      MLFLOW_FLASK_SERVER_SECRET_KEY: "${MLFLOW_FLASK_SERVER_SECRET_KEY:?set MLFLOW_FLASK_SERVER_SECRET_KEY in .env}"
      MLFLOW_AUTH_ADMIN_USERNAME: "${MLFLOW_TRACKING_USERNAME:-admin}"
      MLFLOW_AUTH_ADMIN_PASSWORD: "${MLFLOW_TRACKING_PASSWORD:?set MLFLOW_TRACKING_PASSWORD in .env}"
      MLFLOW_AUTH_CONFIG_PATH: "${MLFLOW_AUTH_CONFIG:-/etc/mlflow/auth.ini}"  # caches credential checks (see the file)
      # no job runner: it and its eight huey consumers (GenAI scorers, trace archival; nothing rlformulate
      # uses) are nine more processes; without them the server's peak PSS under load fell from 2.1 to 0.45 GiB
      MLFLOW_SERVER_ENABLE_JOB_EXECUTION: "false"
    working_dir: ${MLFLOW_AUTH_DIR:-/mlflow-auth}  # basic-auth's user store: sqlite:///basic_auth.db, relative
    volumes:
      - mlflow-artifacts:/mlartifacts
      - mlflow-auth:/mlflow-auth
      - ./docker/mlflow-auth.ini:/etc/mlflow/auth.ini:ro
    user: root  # the named volumes are created root-owned
    ports:
      - "127.0.0.1:${MLFLOW_PORT:-5000}:${MLFLOW_PORT:-5000}"
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request as u; u.urlopen('http://127.0.0.1:${MLFLOW_PORT:-5000}/health', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 30

  worker:
    <<: *project
    command: ["prefect", "worker", "start", "--pool", "rlformulate", "--type", "process"]
    environment:
      PREFECT_API_URL: "http://${PREFECT_HOST:-prefect-server}:${PREFECT_PORT:-4200}/api"
      PREFECT_API_AUTH_STRING: "${PREFECT_API_AUTH_STRING:?set PREFECT_API_AUTH_STRING (user:password) in .env}"
      MLFLOW_TRACKING_URI: "http://${MLFLOW_HOST:-mlflow}:${MLFLOW_PORT:-5000}"
      MLFLOW_TRACKING_USERNAME: "${MLFLOW_TRACKING_USERNAME:-admin}"
      MLFLOW_TRACKING_PASSWORD: "${MLFLOW_TRACKING_PASSWORD:?set MLFLOW_TRACKING_PASSWORD in .env}"
      # the clients' own retries, so a study waits out a server restart (docs/guides/scheduling.md):
      # MLflow's backoff waits about 4, 8, 16, 32, 64, 120 s; Prefect's 2, 4, ... 128 s
      MLFLOW_HTTP_REQUEST_MAX_RETRIES: "7"
      MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR: "2"
      PREFECT_CLIENT_MAX_RETRIES: "7"
    volumes:
      - outputs:/app/outputs  # collected datasets, run.json and Prefect's persisted results
    depends_on:
      prefect-server:
        condition: service_healthy
      mlflow:
        condition: service_healthy

  dask-scheduler:
    <<: *project
    profiles: [dask]
    command: ["dask", "scheduler", "--host", "${BIND_HOST:-0.0.0.0}", "--port", "8786", "--dashboard-address", ":8787"]
    ports:
      - "127.0.0.1:8786:8786"
      - "127.0.0.1:8787:8787"

  dask-worker:
    <<: *project
    profiles: [dask]
    command: ["dask", "worker", "tcp://dask-scheduler:8786", "--nworkers", "1", "--nthreads", "1"]
    environment:
      MLFLOW_TRACKING_URI: "http://${MLFLOW_HOST:-mlflow}:${MLFLOW_PORT:-5000}"
      MLFLOW_TRACKING_USERNAME: "${MLFLOW_TRACKING_USERNAME:-admin}"
      MLFLOW_TRACKING_PASSWORD: "${MLFLOW_TRACKING_PASSWORD:?set MLFLOW_TRACKING_PASSWORD in .env}"
      PREFECT_API_AUTH_STRING: "${PREFECT_API_AUTH_STRING:?set PREFECT_API_AUTH_STRING (user:password) in .env}"
      OMP_NUM_THREADS: "1"
    deploy:
      replicas: 2
    depends_on:
      - dask-scheduler

volumes:
  postgres-data:
  mlflow-artifacts:
  mlflow-auth:
  outputs:
