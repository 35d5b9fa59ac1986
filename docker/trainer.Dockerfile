# nashlab trainer/worker image: the whole pinned environment, torch 2.13.0 CPU build.
# Runs `nashlab worker` (training and evaluation) and `nashlab serve --monitor-only` (preparing ground truth,
# writing a finished comparison's Table I). Build from the repository root:
#   docker build -f docker/trainer.Dockerfile -t nashlab-trainer .
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MLFLOW_DISABLE_TELEMETRY=true MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR=false
WORKDIR /opt/nashlab

COPY requirements.lock .
# torch's CPU build first (the lock's torch==2.13.0+cpu, installed, is not fetched again), then the lock as it is
# (hashes: pip checks every file it downloads)
RUN pip install --index-url https://download.pytorch.org/whl/cpu torch==2.13.0+cpu \
 && pip install -r requirements.lock

COPY pyproject.toml README.md ./
COPY games games
COPY configs configs
COPY datamodules datamodules
COPY modules modules
COPY evaluation evaluation
COPY sweeps sweeps
COPY service service
# editable, so that the shipped sweep specs under sweeps/specs are found beside the code
RUN pip install --no-deps -e .

RUN useradd --create-home nashlab && mkdir /work && chown nashlab /work
USER nashlab
ENV NASHLAB_WORKDIR=/work
ENTRYPOINT ["nashlab"]
CMD ["--help"]
