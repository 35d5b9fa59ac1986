# nashlab trainer/worker image: the whole pinned environment, torch 2.13.0 CPU build.
# Runs `nashlab worker` (training and evaluation) and `nashlab serve --monitor-only` (preparing ground truth,
# writing a finished comparison's Table I). Build from the repository root:
#   docker build -f docker/trainer.Dockerfile -t nashlab-trainer .
# Build arguments (bench/containers.sh sets both to build without a registry or download.pytorch.org):
#   BASE_IMAGE       a Python 3.11 image with `python` and `pip` on PATH (default the public python:3.11-slim)
#   TORCH_INDEX_URL  a package index serving the lock's torch==2.13.0+cpu wheel (default PyTorch's CPU index);
#                    PyPI's torch is a CUDA build of several GB, so torch never comes from PyPI here
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}
ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu

ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MLFLOW_DISABLE_TELEMETRY=true MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR=false
WORKDIR /opt/nashlab

COPY requirements.lock .
# torch first: the lock's own torch line and its hash, from TORCH_INDEX_URL only, without dependencies; then the
# lock as it is (hashes: pip checks every file it downloads; the installed torch==2.13.0+cpu is not fetched again)
RUN awk '/^torch==/ {p = 1; print; next} p && /^ +--hash=/ {print; next} {p = 0}' requirements.lock > torch.txt \
 && pip install --no-deps --require-hashes --index-url "${TORCH_INDEX_URL}" -r torch.txt \
 && pip install -r requirements.lock \
 && rm torch.txt

COPY pyproject.toml README.md ./
COPY games games
COPY configs configs
COPY datamodules datamodules
COPY modules modules
COPY evaluation evaluation
COPY training training
COPY sweeps sweeps
COPY service service
# editable, so that the shipped sweep specs under sweeps/specs are found beside the code
RUN pip install --no-deps -e .

RUN useradd --create-home nashlab && mkdir /work && chown nashlab /work
USER nashlab
ENV NASHLAB_WORKDIR=/work
ENTRYPOINT ["nashlab"]
CMD ["--help"]
