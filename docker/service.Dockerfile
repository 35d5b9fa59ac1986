# nashlab service image: the HTTP API (`nashlab serve`) and the MLflow server, without torch.
# docker/requirements-service.txt pins the same versions as requirements.lock, less torch, the packages only
# torch and Lightning need, and what neither the API nor `mlflow server` imports (tests/service/test_docker.py
# checks the list). Build from the repository root:
#   docker build -f docker/service.Dockerfile -t nashlab-service .
# BASE_IMAGE: a Python 3.11 image with `python` and `pip` on PATH (default the public python:3.11-slim;
# bench/containers.sh builds from a local Debian bookworm base).
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}

ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MLFLOW_DISABLE_TELEMETRY=true
WORKDIR /opt/nashlab

COPY docker/requirements-service.txt .
# --no-deps: the list is the whole environment. mlflow declares matplotlib, scikit-learn, skops, docker, huey and
# gunicorn, which only its plotting, model flavours, projects, job runner (off) and gunicorn mode use: left out
RUN pip install --no-deps -r requirements-service.txt

COPY pyproject.toml README.md ./
COPY games games
COPY configs configs
COPY sweeps sweeps
COPY service service
# no dependencies: torch is deliberately absent (the API never imports it)
RUN pip install --no-deps -e . \
 && python -c "import service.cli, service.serve_cmd, service.api, service.api_views, mlflow.server.fastapi_app"

RUN useradd --create-home nashlab && mkdir /work && chown nashlab /work
USER nashlab
ENV NASHLAB_WORKDIR=/work
ENTRYPOINT ["nashlab"]
CMD ["serve", "--help"]
