# nashlab service image: the HTTP API (`nashlab serve`) and the MLflow server, without torch.
# docker/requirements-service.txt pins the same versions as requirements.lock, less torch and the packages
# only torch and Lightning need (tests/service/test_docker.py checks both). Build from the repository root:
#   docker build -f docker/service.Dockerfile -t nashlab-service .
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MLFLOW_DISABLE_TELEMETRY=true
WORKDIR /opt/nashlab

COPY docker/requirements-service.txt .
RUN pip install -r requirements-service.txt

COPY pyproject.toml README.md ./
COPY games games
COPY configs configs
COPY sweeps sweeps
COPY service service
# no dependencies: torch is deliberately absent (the API never imports it)
RUN pip install --no-deps -e .

RUN useradd --create-home nashlab && mkdir /work && chown nashlab /work
USER nashlab
ENV NASHLAB_WORKDIR=/work
ENTRYPOINT ["nashlab"]
CMD ["serve", "--help"]
