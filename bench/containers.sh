#!/usr/bin/env bash
# docker/ built and run for real, with podman, on a machine that reaches no image registry (not CI: it needs
# root and about 10 minutes on 2 cores). What it does, each step logged with a timestamp:
#
#   1. installs what it needs: Debian's podman, runc and debootstrap (apt), podman-compose from PyPI in its own
#      virtual environment (/opt/podman-compose-venv; not the project's environment, not the lock);
#   2. makes a base image without a registry: a `debootstrap --variant=minbase bookworm` root with Debian's
#      python3 (3.11) and a virtual environment at /opt/venv on PATH (so `python` and `pip` are what the
#      Dockerfiles expect of python:3.11-slim), the host's extra CA certificates (a TLS-inspecting egress proxy)
#      and PIP_CERT, imported with `podman import`; and a PostgreSQL 15 image from it (Debian's postgresql-15, an
#      entrypoint doing what the official image's does with POSTGRES_USER/PASSWORD/DB and initdb.d);
#   3. builds docker/service.Dockerfile and docker/trainer.Dockerfile with BASE_IMAGE=that base and
#      TORCH_INDEX_URL=a loopback index serving the lock's torch 2.13.0+cpu wheel from this disk (found in pip's
#      find-links, or TORCH_WHEEL=PATH); builds run with --network host;
#   4. starts docker/compose.yaml unchanged with podman-compose (--in-pod false, -p nashlab-bench, 2 workers),
#      an override file naming the local PostgreSQL image and nothing else, the env file generated here;
#   5. submits a small comparison (SL and SSL, two seeds: 4 cells) over HTTP with the bearer token, waits for a
#      trial training (its MLflow run RUNNING), `podman kill`s the worker container that owns it;
#   6. waits for the comparison to be done and checks, through the API and the MLflow server's REST API, that
#      there is exactly one COMPLETE trial per cell, the killed trial FAILED, every run of the study FINISHED but
#      the killed one (FAILED, with nashlab.failed_reason), the parent run's artifacts (table1.md) and a cell's
#      downloadable through the MLflow server (mlflow-artifacts:), and that the compose healthchecks pass.
#
# Containers are run with `--runtime runc --cgroup-manager cgroupfs` and explicit ulimits (crun refuses this
# host's hybrid cgroups; podman's default ulimits are refused), set for every podman call, podman-compose's too,
# through a generated containers.conf ($CONTAINERS_CONF). Exit status nonzero on any failure; containers,
# volumes, the network and the loopback index are removed on exit (the images are kept: nashlab-service,
# nashlab-trainer, nashlab-base and nashlab-postgres; NASHLAB_REMOVE_IMAGES=1 removes the last two as well).
#
#   sudo bash bench/containers.sh 2>&1 | tee docs/results/containers/containers.log
#
# Environment: NASHLAB_REBUILD_BASE=1 (debootstrap again even if the base image exists), TORCH_WHEEL=PATH,
# STEPS (each cell's training steps, 400), PG_VERSION (15).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
WORK=$(mktemp -d /tmp/nashlab-containers.XXXXXX)
PROJECT=nashlab-bench
BASE=localhost/nashlab-base:bookworm
PG_VERSION=${PG_VERSION:-15}
PG_IMAGE=localhost/nashlab-postgres:$PG_VERSION
SERVICE=localhost/nashlab-service:0.1.0
TRAINER=localhost/nashlab-trainer:0.1.0
COMPOSE_VENV=/opt/podman-compose-venv
COMPOSE_VERSION=1.6.0
STEPS=${STEPS:-400}
STUDY=containers-check
API=http://127.0.0.1:8000
MLFLOW=http://127.0.0.1:5000
INDEX_PID=

T0=$(date +%s)
PHASE= PHASE_T0=$T0
declare -a PHASES=()
log() { printf '%s [%4ds] %s\n' "$(date -u +%H:%M:%S)" "$(($(date +%s) - T0))" "$*"; }
phase() {  # phase NAME: ends the current phase (its wall time logged and kept for the summary), starts NAME
  local now
  now=$(date +%s)
  if [ -n "$PHASE" ]; then
    PHASES+=("$PHASE: $((now - PHASE_T0)) s")
    log "-- $PHASE done in $((now - PHASE_T0)) s"
  fi
  PHASE=$1 PHASE_T0=$now
  [ "$PHASE" = end ] || log "== $PHASE"
}
die() { log "FAILED: $*"; exit 1; }

cname() {  # the containers of one compose service
  podman ps -a --filter "label=io.podman.compose.project=$PROJECT" --filter "label=io.podman.compose.service=$1" \
    --format '{{.Names}}' | sort
}
compose() {
  (cd "$WORK/stack" && "$COMPOSE_VENV/bin/podman-compose" --in-pod false -p "$PROJECT" \
     -f compose.yaml -f override.yaml "$@")
}

cleanup() {
  local rc=$?
  set +e
  trap - EXIT
  if [ -n "$PHASE" ] && [ "$PHASE" != end ]; then log "cleaning up after a failure in phase '$PHASE' (rc $rc)"; fi
  if [ -f "$WORK/stack/compose.yaml" ] && command -v podman >/dev/null; then
    if [ "$rc" != 0 ]; then
      for c in $(podman ps -a --filter "label=io.podman.compose.project=$PROJECT" --format '{{.Names}}'); do
        log "last lines of $c's log:"; podman logs --tail 40 "$c" 2>&1 | sed "s/^/    $c | /"
      done
    fi
    log "podman-compose down -v"
    compose down -v -t 5 >"$WORK/compose-down.log" 2>&1 || tail -5 "$WORK/compose-down.log"
    left=$(podman ps -a --filter "label=io.podman.compose.project=$PROJECT" -q)
    [ -z "$left" ] || podman rm -f -v --depend $left >/dev/null 2>>"$WORK/cleanup.log"
    podman volume ls -q | grep "^${PROJECT}_" | xargs -r podman volume rm -f >/dev/null 2>>"$WORK/cleanup.log"
    podman network ls -q | grep "^${PROJECT}_" | xargs -r podman network rm -f >/dev/null 2>>"$WORK/cleanup.log"
  fi
  [ -z "$INDEX_PID" ] || kill "$INDEX_PID" 2>/dev/null
  if command -v podman >/dev/null; then
    if [ "${NASHLAB_REMOVE_IMAGES:-0}" = 1 ]; then podman rmi -f "$PG_IMAGE" "$BASE" >/dev/null 2>&1; fi
    podman image prune -f >/dev/null 2>&1  # dangling layers of rebuilt images
    log "left: $(podman ps -a -q | wc -l) containers, $(podman volume ls -q | wc -l) volumes; images: $(podman images --format '{{.Repository}}:{{.Tag}} {{.Size}}' | paste -sd, - | sed 's/,/, /g')"
  fi
  rm -rf "$WORK"
  if [ "$rc" = 0 ]; then log "PASSED in $(($(date +%s) - T0)) s"; else log "FAILED (rc $rc)"; fi
  exit "$rc"
}
trap cleanup EXIT

[ "$(id -u)" = 0 ] || die "needs root (podman with runc and cgroupfs, apt-get): sudo bash $0"
git_() { git -c safe.directory="$ROOT" -C "$ROOT" "$@"; }
COMMIT=$(git_ rev-parse --short HEAD)
log "bench/containers.sh at commit $COMMIT, $(nproc) cores, $(awk '/MemTotal/ {printf "%.0f GiB", $2 / 1048576}' /proc/meminfo), $(. /etc/os-release && echo "$PRETTY_NAME"), work dir $WORK"
# what is built: HEAD as committed (so the log's commit is what ran), or the working tree with NASHLAB_BUILD_TREE=1
if [ "${NASHLAB_BUILD_TREE:-0}" = 1 ]; then
  SRC=$ROOT
  log "building the working tree $ROOT ($(git_ status --short --untracked-files=no | wc -l) tracked files differ from $COMMIT)"
else
  SRC=$WORK/src
  mkdir -p "$SRC" && git_ archive HEAD | tar -x -C "$SRC"
  log "building $COMMIT as committed (git archive HEAD; NASHLAB_BUILD_TREE=1 builds the working tree)"
fi

# ------------------------------------------------------------------------------------------------ 1. install
phase install
if ! dpkg -s podman runc debootstrap >/dev/null 2>&1; then
  log "apt-get install podman runc debootstrap"
  apt-get update -q >"$WORK/apt.log" 2>&1
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q podman runc debootstrap >>"$WORK/apt.log" 2>&1 \
    || { tail -20 "$WORK/apt.log"; die "apt-get install"; }
fi
if [ "$("$COMPOSE_VENV/bin/podman-compose" --version 2>/dev/null | head -1)" != "podman-compose version $COMPOSE_VERSION" ]; then
  log "podman-compose $COMPOSE_VERSION into $COMPOSE_VENV"
  rm -rf "$COMPOSE_VENV"
  python3 -m venv "$COMPOSE_VENV"
  "$COMPOSE_VENV/bin/pip" install -q "podman-compose==$COMPOSE_VERSION" >"$WORK/pip-compose.log" 2>&1 \
    || { tail -20 "$WORK/pip-compose.log"; die "pip install podman-compose"; }
fi
log "$(podman --version), runc $(runc --version | awk 'NR == 1 {print $3}'), $("$COMPOSE_VENV/bin/podman-compose" --version | head -1)"

# the host's hard open-files limit (podman asks for more by default: refused); nproc: 32768 (measured here:
# 40000 and the host's 96357 refused by runc, 32768 accepted)
NOFILE=$(ulimit -Hn)
[ "$NOFILE" = unlimited ] || [ "$NOFILE" -gt 65536 ] && NOFILE=65536
export CONTAINERS_CONF=$WORK/containers.conf
cat >"$CONTAINERS_CONF" <<EOF
[containers]
default_ulimits = ["nofile=$NOFILE:$NOFILE", "nproc=32768:32768"]
[engine]
runtime = "runc"
cgroup_manager = "cgroupfs"
EOF
log "CONTAINERS_CONF=$CONTAINERS_CONF: runtime runc, cgroup manager cgroupfs, ulimits nofile=$NOFILE nproc=32768"

# ------------------------------------------------------------------------------------------------ 2. base images
phase base-image
if [ "${NASHLAB_REBUILD_BASE:-0}" = 1 ] || ! podman image exists "$BASE"; then
  log "debootstrap --variant=minbase bookworm (python3, python3-venv, passwd, ca-certificates)"
  debootstrap --variant=minbase --include=python3,python3-venv,passwd,ca-certificates \
    bookworm "$WORK/rootfs" http://deb.debian.org/debian >"$WORK/debootstrap.log" 2>&1 \
    || { tail -20 "$WORK/debootstrap.log"; die debootstrap; }
  if compgen -G "/usr/local/share/ca-certificates/*.crt" >/dev/null; then
    log "the host's extra CA certificates: $(ls /usr/local/share/ca-certificates | tr '\n' ' ')"
    cp /usr/local/share/ca-certificates/*.crt "$WORK/rootfs/usr/local/share/ca-certificates/"
    chroot "$WORK/rootfs" update-ca-certificates >/dev/null
  fi
  chroot "$WORK/rootfs" python3 -m venv /opt/venv
  rm -rf "$WORK"/rootfs/var/cache/apt/archives/*.deb "$WORK"/rootfs/var/lib/apt/lists/*
  tar -C "$WORK/rootfs" -c . | podman import \
    --change 'ENV PATH=/opt/venv/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'ENV LANG=C.UTF-8' --change 'ENV PIP_CERT=/etc/ssl/certs/ca-certificates.crt' \
    --change 'CMD ["python"]' - "$BASE" >/dev/null
  rm -rf "$WORK/rootfs"
else
  log "$BASE exists (NASHLAB_REBUILD_BASE=1 to make it again)"
fi
log "$BASE: $(podman run --rm "$BASE" sh -c 'echo "$(python --version), $(pip --version | cut -d" " -f1-2), python at $(command -v python)"')"

phase postgres-image
mkdir -p "$WORK/postgres"
cat >"$WORK/postgres/entrypoint.sh" <<'EOF'
#!/bin/sh
# What the official postgres image's entrypoint does, as far as docker/compose.yaml uses it: a new data directory
# gets POSTGRES_USER (superuser, POSTGRES_PASSWORD, scram-sha-256 over TCP), the database POSTGRES_DB and the
# /docker-entrypoint-initdb.d/*.sql scripts; then the server listens on every address.
set -eu
PGDATA=/var/lib/postgresql/data
mkdir -p "$PGDATA" /run/postgresql
chown -R postgres:postgres "$PGDATA" /run/postgresql
chmod 700 "$PGDATA"
as_pg() { runuser -u postgres -- "$@"; }
if [ ! -s "$PGDATA/PG_VERSION" ]; then
  printf '%s\n' "$POSTGRES_PASSWORD" >/tmp/pwfile && chown postgres /tmp/pwfile
  as_pg initdb -D "$PGDATA" -U "$POSTGRES_USER" --pwfile=/tmp/pwfile --auth-local=trust --auth-host=scram-sha-256
  rm /tmp/pwfile
  echo "host all all all scram-sha-256" >>"$PGDATA/pg_hba.conf"
  as_pg pg_ctl -D "$PGDATA" -o "-c listen_addresses=''" -w start
  as_pg psql -v ON_ERROR_STOP=1 -U "$POSTGRES_USER" -d postgres -c "CREATE DATABASE \"${POSTGRES_DB:-$POSTGRES_USER}\""
  for f in /docker-entrypoint-initdb.d/*.sql; do
    [ -e "$f" ] && as_pg psql -v ON_ERROR_STOP=1 -U "$POSTGRES_USER" -d "${POSTGRES_DB:-$POSTGRES_USER}" -f "$f"
  done
  as_pg pg_ctl -D "$PGDATA" -m fast -w stop
fi
exec runuser -u postgres -- postgres -D "$PGDATA" -c listen_addresses='*'
EOF
cat >"$WORK/postgres/Containerfile" <<EOF
FROM $BASE
RUN mkdir -p /etc/postgresql-common/createcluster.d \\
 && echo 'create_main_cluster = false' >/etc/postgresql-common/createcluster.d/no-main.conf \\
 && apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends postgresql-$PG_VERSION \\
 && rm -rf /var/lib/apt/lists/*
COPY entrypoint.sh /usr/local/bin/entrypoint.sh
RUN chmod 755 /usr/local/bin/entrypoint.sh
ENV PATH=/usr/lib/postgresql/$PG_VERSION/bin:\$PATH
ENTRYPOINT ["/usr/local/bin/entrypoint.sh"]
EOF
podman build -q --network host -t "$PG_IMAGE" "$WORK/postgres" >"$WORK/build-postgres.log" 2>&1 \
  || { tail -30 "$WORK/build-postgres.log"; die "podman build postgres"; }
log "$PG_IMAGE built"

# ------------------------------------------------------------------------------------------------ 3. nashlab images
phase torch-index
TORCH_PIN=$(awk -F'==' '/^torch==/ {print $2}' "$SRC/requirements.lock" | tr -d ' \\')
TORCH_SHA=$(awk '/^torch==/ {p = 1; next} p && /--hash=sha256:/ {sub(/.*sha256:/, ""); print; exit}' "$SRC/requirements.lock")
WHEEL=${TORCH_WHEEL:-}
if [ -z "$WHEEL" ]; then
  for dir in ${PIP_FIND_LINKS:-} $(pip3 config list 2>/dev/null | awk -F"'" '/find-links/ {print $2}') /opt/wheels; do
    found=$(ls "$dir"/torch-"$TORCH_PIN"-cp311-cp311-*linux*x86_64.whl 2>/dev/null | head -1 || true)
    [ -z "$found" ] || { WHEEL=$found; break; }
  done
fi
mkdir -p "$WORK/torch-index/torch"
if [ -n "$WHEEL" ]; then
  ln -s "$(readlink -f "$WHEEL")" "$WORK/torch-index/torch/"
else
  log "no torch $TORCH_PIN wheel on disk: pip download from PyTorch's CPU index"
  python3 -m pip download -q --no-deps --only-binary :all: --python-version 3.11 --platform manylinux_2_28_x86_64 \
    --index-url https://download.pytorch.org/whl/cpu "torch==$TORCH_PIN" -d "$WORK/torch-index/torch" \
    || die "no torch wheel: set TORCH_WHEEL=PATH to torch-$TORCH_PIN-cp311-cp311-manylinux*.whl"
fi
WHEEL=$(ls "$WORK"/torch-index/torch/*.whl)
[ "$(sha256sum "$(readlink -f "$WHEEL")" | cut -d' ' -f1)" = "$TORCH_SHA" ] || die "$WHEEL: not the lock's hash $TORCH_SHA"
INDEX_PORT=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
python3 -m http.server --bind 127.0.0.1 --directory "$WORK/torch-index" "$INDEX_PORT" >"$WORK/index.log" 2>&1 &
INDEX_PID=$!
TORCH_INDEX_URL=http://127.0.0.1:$INDEX_PORT/
for _ in $(seq 50); do curl -sf "$TORCH_INDEX_URL"torch/ >/dev/null && break; sleep 0.1; done
log "TORCH_INDEX_URL=$TORCH_INDEX_URL serves $(basename "$WHEEL") ($(du -hL "$WHEEL" | cut -f1), sha256 = the lock's)"

build() {  # build NAME DOCKERFILE TAG ARGS...
  local name=$1 file=$2 tag=$3 started
  shift 3
  started=$(date +%s)
  podman build --network host --build-arg "BASE_IMAGE=$BASE" "$@" -f "$SRC/$file" -t "$tag" "$SRC" \
    >"$WORK/build-$name.log" 2>&1 || { tail -40 "$WORK/build-$name.log"; die "podman build $file"; }
  log "$tag built in $(($(date +%s) - started)) s: $(podman image inspect --format '{{.Size}}' "$tag" \
       | awk '{printf "%.0f MB", $1 / 1e6}')"
  grep -E '^(Successfully installed|STEP [0-9]+/)' "$WORK/build-$name.log" | cut -c1-240 | sed 's/^/    /'
}
phase service-image
build service docker/service.Dockerfile "$SERVICE"
phase trainer-image
build trainer docker/trainer.Dockerfile "$TRAINER" --build-arg "TORCH_INDEX_URL=$TORCH_INDEX_URL"
if grep -E 'Downloading .*(nvidia|torch-[0-9.]+-)' "$WORK/build-trainer.log"; then die "the build fetched a CUDA torch"; fi
kill "$INDEX_PID" && INDEX_PID=
log "in the trainer image: $(podman run --rm --entrypoint python "$TRAINER" -c 'import torch, training, sweeps.worker, service.cli; print("torch", torch.__version__, "cuda", torch.version.cuda)')"
log "in the service image: $(podman run --rm --entrypoint python "$SERVICE" -c '
import importlib.util, sys
import service.serve_cmd, service.api, mlflow.server.fastapi_app
present = [m for m in ("torch", "matplotlib", "sklearn", "dask", "pytest", "ruff") if importlib.util.find_spec(m)]
print("serve and mlflow server import; of torch, matplotlib, sklearn, dask, pytest, ruff installed:", present or "none")')"

# ------------------------------------------------------------------------------------------------ 4. the stack
phase stack-up
for port in 5000 8000; do
  ! (exec 3<>/dev/tcp/127.0.0.1/$port) 2>/dev/null || die "127.0.0.1:$port is taken (compose.yaml publishes it)"
done
mkdir -p "$WORK/stack"
cp "$SRC/docker/compose.yaml" "$SRC/docker/postgres-init.sql" "$WORK/stack/"
TOKEN=$(python3 -c 'import secrets; print(secrets.token_urlsafe(32))')
cat >"$WORK/stack/.env" <<EOF
POSTGRES_USER=nashlab
POSTGRES_PASSWORD=$(python3 -c 'import secrets; print(secrets.token_hex(16))')
NASHLAB_API_TOKEN=$TOKEN
EOF
cat >"$WORK/stack/override.yaml" <<EOF
# bench/containers.sh: PostgreSQL from the image built here (no registry); everything else as compose.yaml says
services:
  postgres:
    image: $PG_IMAGE
EOF
log "podman-compose --in-pod false -p $PROJECT -f docker/compose.yaml (a copy, unchanged) -f override.yaml up -d --no-build --scale worker=2"
log "  (--in-pod false: in podman-compose's default pod every container shares one host name, and a worker would"
log "   judge another's live trial by a pid of its own pid namespace; podman-compose $COMPOSE_VERSION waits for"
log "   service_healthy only with podman >= 4.6, and podman 4.3 runs no healthcheck timers without systemd:"
log "   services start in order and the restart policies ride out a slow start)"
compose up -d --no-build --scale worker=2 >"$WORK/compose-up.log" 2>&1 || { tail -30 "$WORK/compose-up.log"; die "podman-compose up"; }
podman ps -a --filter "label=io.podman.compose.project=$PROJECT" --format '    {{.Names}}  {{.Image}}  {{.Status}}'
health() {  # health CONTAINER TIMEOUT: the compose healthcheck, run by hand until it passes
  local deadline=$(($(date +%s) + $2))
  until podman healthcheck run "$1" >/dev/null 2>&1; do
    [ "$(date +%s)" -lt "$deadline" ] || die "$1's healthcheck did not pass in $2 s"
    sleep 2
  done
  log "$1: healthcheck passes ($(podman inspect --format '{{.State.Health.Status}}' "$1"))"
}
health "$(cname mlflow)" 240
health "$(cname api)" 240
for c in $(podman ps -a --filter "label=io.podman.compose.project=$PROJECT" --format '{{.Names}}'); do
  log "$c: $(podman inspect --format '{{.State.Status}}, restart policy {{.HostConfig.RestartPolicy.Name}}, restarts {{.RestartCount}}' "$c")"
done
curl -sf "$API/health" | sed 's/^/    GET \/health: /'; echo
WORKERS=$(cname worker)
[ "$(echo "$WORKERS" | wc -l)" = 2 ] || die "expected 2 worker containers, found: $WORKERS"
for c in $WORKERS "$(cname monitor)" "$(cname api)"; do
  log "$c: host name $(podman inspect --format '{{.Config.Hostname}}' "$c")"
done

# ------------------------------------------------------------------------------------------------ 5. submit, kill
export API MLFLOW TOKEN STUDY STEPS WORK
py() { python3 - "$@"; }
cat >"$WORK/lib.py" <<'PY'
import json, os, sys, time, urllib.error, urllib.request

API, MLFLOW, TOKEN, STUDY = (os.environ[k] for k in ("API", "MLFLOW", "TOKEN", "STUDY"))


def log(*args):  # stderr: a step's stdout may be read by the script
    print(time.strftime("%H:%M:%S", time.gmtime()), "[py]", *args, file=sys.stderr, flush=True)


def call(base, method, path, body=None, token=None, raw=False):
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(base + path, data=data, method=method)
    if data is not None:
        request.add_header("Content-Type", "application/json")
    if token:
        request.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(request, timeout=60) as answer:
            content = answer.read()
            return answer.status, (content if raw else json.loads(content or b"null"))
    except urllib.error.HTTPError as error:
        return error.code, error.read().decode(errors="replace")


def api(method, path, body=None):
    return call(API, method, path, body, token=TOKEN)


def mlflow(method, path, body=None, raw=False):
    status, answer = call(MLFLOW, method, path, body, raw=raw)
    assert status == 200, (path, status, answer)
    return answer


def detail():
    status, answer = api("GET", f"/comparisons/{STUDY}")
    assert status == 200, answer
    return answer


def children(experiment_id, parent_run_id, extra=""):
    runs, token = [], None
    while True:
        body = {"experiment_ids": [experiment_id], "max_results": 500,
                "filter": f"tags.mlflow.parentRunId = '{parent_run_id}'{extra}"}
        if token:
            body["page_token"] = token
        answer = mlflow("POST", "/api/2.0/mlflow/runs/search", body)
        runs += answer.get("runs", [])
        token = answer.get("next_page_token")
        if not token:
            return runs


def tags(run):
    return {t["key"]: t["value"] for t in run["data"].get("tags", [])}
PY

phase submit
py <<'PY'
import os, sys
sys.path.insert(0, os.environ["WORK"])
from lib import *

tiny = {"network.width": 16, "data.validation_collocation_points": 64, "trainer.log_every_steps": 1}
spec = {"name": STUDY, "kind": "comparison", "game": "intersection",
        "description": "bench/containers.sh: two methods, two seeds, tiny networks",
        "methods": [{"label": "SL", "preset": "intersection/sl-fast",
                     "overrides": {**tiny, "data.supervised_batch": 64}},
                    {"label": "SSL", "preset": "intersection/ssl-fast",
                     "overrides": {**tiny, "data.collocation_points": 64, "data.terminal_points": 4}}],
        "types": ["a,a"], "seeds": [0, 1], "budget": {"steps": int(os.environ["STEPS"])},
        "ground_truth": {"min_trajectories": 50}, "data": {"n": 6},
        "tests": [{"label": "gt", "n": 4, "seed": 1000}, {"label": "xp", "n": 4, "domain": "xp", "seed": 2000}]}
status, answer = api("POST", "/comparisons", spec)
assert status == 201, (status, answer)
log(f"POST /comparisons: 201, {answer['total']} cells, state {answer['state']}, MLflow parent run "
    f"{answer['mlflow']['parent_run_id']} ({answer['mlflow']['url']})")
status, _ = call(API, "GET", f"/comparisons/{STUDY}")
assert status == 401, status
log("the same GET without the token: 401")
PY

phase wait-training
KILL=$(py <<'PY'
import os, subprocess, sys, time
sys.path.insert(0, os.environ["WORK"])
from lib import *

deadline, seen = time.time() + 900, None
while time.time() < deadline:
    d = detail()
    if d["state"] != seen:
        log(f"state {d['state']}, trials {d['trials']}")
        seen = d["state"]
    assert d["state"] not in ("failed", "cancelled", "done"), d
    if d["state"] == "running":
        for run in children(d["mlflow"]["experiment_id"], d["mlflow"]["parent_run_id"], " and attributes.status = 'RUNNING'"):
            t = tags(run)
            host = t.get("nashlab.owner.host")
            metrics = {m["key"]: m["value"] for m in run["data"].get("metrics", [])}
            if host and metrics:  # training: a metric logged
                log(f"run {run['info']['run_id']} ({t.get('mlflow.runName')}) RUNNING on host {host}, "
                    f"pid {t.get('nashlab.owner.pid')}, {len(metrics)} metrics logged")
                print(host, run["info"]["run_id"])
                sys.exit(0)
    time.sleep(0.5)
sys.exit("no trial training within 900 s")
PY
)
read -r KILL_HOST KILL_RUN <<<"$KILL"
VICTIM=
for c in $WORKERS; do [ "$(podman inspect --format '{{.Config.Hostname}}' "$c")" = "$KILL_HOST" ] && VICTIM=$c; done
[ -n "$VICTIM" ] || die "no worker container has host name $KILL_HOST"

phase kill-worker
podman kill "$VICTIM" >/dev/null
log "podman kill $VICTIM (host $KILL_HOST) while it trains run $KILL_RUN"
sleep 3
log "$VICTIM after the kill: $(podman inspect --format '{{.State.Status}}, restart policy {{.HostConfig.RestartPolicy.Name}}, restarts {{.RestartCount}}' "$VICTIM")"

phase wait-done
py <<'PY'
import os, sys, time
sys.path.insert(0, os.environ["WORK"])
from lib import *

deadline, seen = time.time() + 1200, None
while time.time() < deadline:
    d = detail()
    key = (d["state"], tuple(sorted(d["trials"].items())))
    if key != seen:
        log(f"state {d['state']}, trials {d['trials']}")
        seen = key
    assert d["state"] not in ("failed", "cancelled"), d
    if d["state"] == "done":
        sys.exit(0)
    time.sleep(2)
sys.exit("not done within 1200 s")
PY
for c in $(podman ps -a --filter "label=io.podman.compose.project=$PROJECT" --format '{{.Names}}'); do
  log "$c: $(podman inspect --format '{{.State.Status}}, restarts {{.RestartCount}}' "$c")"
done

# ------------------------------------------------------------------------------------------------ 6. checks
phase check
export KILL_RUN
py <<'PY'
import os, sys
sys.path.insert(0, os.environ["WORK"])
from lib import *

killed = os.environ["KILL_RUN"]
d = detail()
assert d["state"] == "done" and d["table"] and "table1.md" in d["report_files"], d
counts = d["trials"]
log(f"GET /comparisons/{STUDY}: done, trials {counts}, Table I in the answer, report files {d['report_files']}")
status, rows = api("GET", f"/comparisons/{STUDY}/trials")
assert status == 200, rows
complete = [r for r in rows if r["state"] == "COMPLETE"]
cells = sorted(r["cell"] for r in complete)
assert len(cells) == len(set(cells)) == d["total"] == 4, (cells, d["total"])
assert counts["complete"] == 4 and counts["running"] == counts["waiting"] == 0, counts
failed = [r for r in rows if r["state"] == "FAIL"]
assert [r["mlflow_run_id"] for r in failed] == [killed], failed
log(f"one COMPLETE trial per cell ({', '.join(cells)}); the killed trial {failed[0]['trial']} FAIL (run {killed}); "
    f"rows: {[(r['trial'], r['state'], r['cell'], r.get('seconds')) for r in rows]}")

experiment, parent = d["mlflow"]["experiment_id"], d["mlflow"]["parent_run_id"]
runs = children(experiment, parent)
status = {r["info"]["run_id"]: r["info"]["status"] for r in runs}
assert status.pop(killed) == "FAILED", status
assert sorted(status.values()) == ["FINISHED"] * 4, status
assert set(status) == {r["mlflow_run_id"] for r in complete}, (status, complete)
reason = tags(next(r for r in runs if r["info"]["run_id"] == killed)).get("nashlab.failed_reason")
assert reason, "the killed run has no nashlab.failed_reason"
log(f"MLflow: {len(runs)} runs under the parent: 4 FINISHED (the COMPLETE trials'), the killed one FAILED: {reason!r}")

run = mlflow("GET", f"/api/2.0/mlflow/runs/get?run_id={parent}")["run"]
assert run["info"]["status"] == "FINISHED" and run["info"]["artifact_uri"].startswith("mlflow-artifacts:"), run["info"]
listed = [f["path"] for f in mlflow("GET", f"/api/2.0/mlflow/artifacts/list?run_id={parent}").get("files", [])]
assert {"summary.csv", "table1.md"} <= set(listed), listed
table = mlflow("GET", f"/get-artifact?path=table1.md&run_uuid={parent}", raw=True).decode()
assert "| X_GT |" in table and "(a,a)" in table, table[:500]
log(f"parent run FINISHED, artifacts {run['info']['artifact_uri']}: {listed}; table1.md downloaded "
    f"({len(table)} characters) through the server:")
print("\n".join("    " + line for line in table.strip().splitlines()[:12]), file=sys.stderr, flush=True)
some = sorted(status)[0]
files = mlflow("GET", f"/api/2.0/mlflow/artifacts/list?run_id={some}").get("files", [])
leaf = next((f for f in files if not f["is_dir"]), None)
if leaf is None:  # one level down
    for folder in (f for f in files if f["is_dir"]):
        sub = mlflow("GET", f"/api/2.0/mlflow/artifacts/list?run_id={some}&path={folder['path']}").get("files", [])
        leaf = next((f for f in sub if not f["is_dir"]), None)
        if leaf:
            break
assert leaf, files
content = mlflow("GET", f"/get-artifact?path={leaf['path']}&run_uuid={some}", raw=True)
assert len(content) == int(leaf.get("file_size", len(content))), (leaf, len(content))
log(f"a cell's run {some}: {leaf['path']} ({len(content)} bytes) downloaded through the server")
PY
for c in "$(cname mlflow)" "$(cname api)"; do
  podman healthcheck run "$c" >/dev/null || die "$c's healthcheck fails at the end"
done
log "the MLflow and API healthchecks pass at the end"
TRACEBACKS=$(for c in $(podman ps -a --filter "label=io.podman.compose.project=$PROJECT" --format '{{.Names}}'); do
  echo "$c: $(podman logs "$c" 2>&1 | { grep -c Traceback || true; })"; done)
log "tracebacks in the containers' logs: $(echo "$TRACEBACKS" | tr '\n' ' ')"

phase end
log "phases: $(printf '%s; ' "${PHASES[@]}")"
log "images: $(podman images --format '{{.Repository}}:{{.Tag}} {{.Size}}' | tr '\n' ';')"
