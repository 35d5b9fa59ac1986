# nashlab as a service: PostgreSQL (two databases: Optuna studies, MLflow backend store), the MLflow server
# (artifacts served through it, GenAI job runner off), the HTTP API, its monitor, and N workers.
# The commands are those of the README's scale-out recipe (tested on one machine, see "The service").
#
#   cp docker/env.example docker/.env && edit docker/.env   # credentials: never committed (.gitignore)
#   docker compose -f docker/compose.yaml up --build --scale worker=2
#
# Ports are published on 127.0.0.1 only. Submit with the token from docker/.env:
#   curl -H "Authorization: Bearer $NASHLAB_API_TOKEN" -H 'content-type: application/yaml' \
#        --data-binary @sweeps/specs/compare-default.yaml http://127.0.0.1:8000/comparisons
# the workers (--all --wait) take it up as soon as the monitor has prepared its ground truth.
# Build arguments, from the environment (unset: the Dockerfiles' defaults, python:3.11-slim and PyTorch's CPU index):
#   BASE_IMAGE=... TORCH_INDEX_URL=... docker compose -f docker/compose.yaml build
# Built and run with podman by bench/containers.sh (a local base image, no registry): docs/service.md.

name: nashlab

x-trainer: &trainer
  image: nashlab-trainer:0.1.0
  build: {context: .., dockerfile: docker/trainer.Dockerfile, args: [BASE_IMAGE, TORCH_INDEX_URL]}
  env_file: .env
  volumes: ["work:/work"]
  depends_on:
    postgres: {condition: service_healthy}
    mlflow: {condition: service_healthy}  # a worker exits 2 when no MLflow server answers at start

services:
  postgres:
    image: postgres:17.6
    env_file: .env
    environment:
      POSTGRES_DB: optuna
    volumes:
      - pgdata:/var/lib/postgresql/data
      - ./postgres-init.sql:/docker-entrypoint-initdb.d/10-mlflow.sql:ro
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U $${POSTGRES_USER} -d optuna"]
      interval: 5s
      retries: 20

  mlflow:
    image: nashlab-service:0.1.0
    build: {context: .., dockerfile: docker/service.Dockerfile, args: [BASE_IMAGE]}
    env_file: .env
    environment:
      MLFLOW_SERVER_ENABLE_JOB_EXECUTION: "false"
    entrypoint: ["mlflow"]
    command: ["server", "--backend-store-uri",
              "postgresql+psycopg://${POSTGRES_USER}:${POSTGRES_PASSWORD}@postgres:5432/mlflow",
              "--serve-artifacts", "--artifacts-destination", "/artifacts",
              "--host", "0.0.0.0", "--port", "5000",
              "--allowed-hosts", "mlflow:*,localhost:*,127.0.0.1:*"]
    volumes: ["artifacts:/artifacts"]
    ports: ["127.0.0.1:5000:5000"]
    # the image has no curl: Python's urllib; the server answers /health once its store is migrated
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:5000/health', timeout=5)"]
      interval: 5s
      timeout: 10s
      retries: 30
      start_period: 30s
    depends_on:
      postgres: {condition: service_healthy}
    # it exits when PostgreSQL does not answer yet (an engine that does not wait for service_healthy)
    restart: on-failure

  api:
    image: nashlab-service:0.1.0
    env_file: .env
    command: ["serve", "--host", "0.0.0.0", "--port", "8000",
              "--storage", "postgresql+psycopg://${POSTGRES_USER}:${POSTGRES_PASSWORD}@postgres:5432/optuna",
              "--tracking-uri", "http://mlflow:5000", "--workdir", "/work", "--monitor-seconds", "0"]
    volumes: ["work:/work"]
    ports: ["127.0.0.1:8000:8000"]
    healthcheck:  # /health needs no token
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=5)"]
      interval: 5s
      timeout: 10s
      retries: 30
      start_period: 30s
    depends_on:
      postgres: {condition: service_healthy}
      mlflow: {condition: service_healthy}
    restart: on-failure

  # prepares submitted studies' ground truth and writes finished comparisons' Table I (needs torch)
  monitor:
    <<: *trainer
    command: ["serve", "--monitor-only",
              "--storage", "postgresql+psycopg://${POSTGRES_USER}:${POSTGRES_PASSWORD}@postgres:5432/optuna",
              "--tracking-uri", "http://mlflow:5000", "--workdir", "/work"]
    restart: on-failure

  worker:
    <<: *trainer
    command: ["worker", "--storage", "postgresql+psycopg://${POSTGRES_USER}:${POSTGRES_PASSWORD}@postgres:5432/optuna",
              "--all", "--wait", "--tracking-uri", "http://mlflow:5000", "--workdir", "/work", "--threads", "1"]
    # every submitted study, as it is prepared; it waits for new ones, rides out a PostgreSQL restart and
    # gives up only after --patience seconds (600) without the database: then compose restarts it
    restart: unless-stopped

volumes:
  pgdata:
  artifacts:
  work:
