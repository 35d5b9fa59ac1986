"""The HTTP API as users run it: ``nashlab serve`` in its own process on a free loopback port, real HTTP.

:class:`Server` starts the command, waits for ``/health`` and stops it (``kill()`` is a ``kill -9``);
:func:`call` sends one request with urllib and returns the status and the decoded JSON answer;
:func:`fire` sends many from concurrent clients and times each. :func:`running_mlflow_server` and
:func:`worker_command` are the rest of the scale-out stack (``bench/api_load.py`` uses them too).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def call(base: str, method: str, path: str, body=None, *, content_type: str = "application/json",
         token: str | None = None, timeout: float = 60.0) -> tuple[int, object]:
    """``(status, json)`` of one request; ``body`` a dict (sent as JSON), str or bytes (sent as is)."""
    data = None
    if body is not None:
        data = json.dumps(body).encode() if isinstance(body, dict | list) else \
            (body.encode() if isinstance(body, str) else body)
    request = urllib.request.Request(base + path, data=data, method=method)
    if data is not None:
        request.add_header("Content-Type", content_type)
    if token is not None:
        request.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(request, timeout=timeout) as answer:
            return answer.status, json.loads(answer.read() or b"null")
    except urllib.error.HTTPError as error:
        raw = error.read()
        assert error.headers.get_content_type() == "application/json", raw[:500]
        return error.code, json.loads(raw)


def fire(base: str, paths: list[str], clients: int = 8, timeout: float = 60.0) -> list[tuple[str, int, float]]:
    """GET every path of ``paths`` (each once, in order, from ``clients`` concurrent clients);
    ``(path, status, seconds)`` of each request, in the order of ``paths``."""
    def one(path: str) -> tuple[str, int, float]:
        started = time.perf_counter()
        status, _answer = call(base, "GET", path, timeout=timeout)
        return path, status, time.perf_counter() - started

    with ThreadPoolExecutor(clients) as pool:
        return list(pool.map(one, paths))


def percentile(values: list[float], q: float) -> float:
    """The nearest-rank ``q`` quantile (0 < q <= 1) of ``values``: the smallest value at least ``q`` of them do
    not exceed (the p95 of 200 values is the 190th smallest)."""
    ordered = sorted(values)
    return ordered[max(0, math.ceil(q * len(ordered)) - 1)]


@contextlib.contextmanager
def running_mlflow_server(backend_store_uri: str, where: Path) -> Iterator[str]:
    """``mlflow server`` over ``backend_store_uri``, artifacts served from ``where/mlartifacts``, on a free loopback
    port (its log in ``where/mlflow.log``); yields its URI and stops it (and its workers) afterwards."""
    server = MlflowServer(backend_store_uri, where).start()
    try:
        yield server.uri
    finally:
        server.kill()


def worker_command(storage: str, study: str, tracking_uri: str, workdir: Path, threads: int = 1,
                   *extra: str) -> list[str]:
    """``nashlab worker`` for ``study`` (run it with :data:`ROOT` as the working directory)."""
    return [sys.executable, "-m", "service.cli", "--log-level", "INFO", "worker", "--storage", storage, "--study",
            study, "--tracking-uri", tracking_uri, "--workdir", str(workdir), "--threads", str(threads), *extra]


def worker_env() -> dict:
    return {**os.environ, "PYTHONPATH": str(ROOT), "MLFLOW_DISABLE_TELEMETRY": "true"}


class Server:
    """``nashlab serve`` on a free loopback port (monitor off unless given ``--monitor-seconds``)."""

    def __init__(self, workdir: Path, *extra: str, env: dict | None = None, host: str = "127.0.0.1"):
        self.workdir, self.extra, self.host = Path(workdir), list(extra), host
        self.env = {**os.environ, "PYTHONPATH": str(ROOT), "MLFLOW_DISABLE_TELEMETRY": "true", **(env or {})}
        self.proc = None
        self.log = self.workdir.parent / f"serve-{time.time_ns()}.log"

    def command(self) -> list[str]:
        extra = self.extra if "--monitor-seconds" in self.extra else [*self.extra, "--monitor-seconds", "0"]
        return [sys.executable, "-m", "service.cli", "serve", "--host", self.host, "--port", str(self.port),
                "--workdir", str(self.workdir), *extra]

    def start(self, wait: bool = True) -> Server:
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.proc = subprocess.Popen(self.command(), cwd=ROOT, env=self.env, stdout=open(self.log, "w"),
                                     stderr=subprocess.STDOUT)
        if wait:
            self.wait_ready()
        return self

    def wait_ready(self, timeout: float = 90.0) -> None:
        deadline = time.time() + timeout
        while time.time() < deadline:
            assert self.proc.poll() is None, f"the API exited ({self.proc.returncode}): {self.output()[-3000:]}"
            try:
                with urllib.request.urlopen(self.base + "/health", timeout=2) as answer:
                    if answer.status == 200:
                        return
            except OSError:
                time.sleep(0.3)
        raise AssertionError(f"the API did not answer in {timeout} s: {self.output()[-3000:]}")

    def output(self) -> str:
        return self.log.read_text() if self.log.exists() else ""

    def call(self, method: str, path: str, body=None, **kwargs):
        return call(self.base, method, path, body, **kwargs)

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=30)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.kill()


@pytest.fixture
def serve(tmp_path):
    """``serve(*args, env=...)`` starts an API on a fresh work directory (or the given one); all are stopped after."""
    started: list[Server] = []

    def start(*extra: str, workdir: Path | None = None, env: dict | None = None, host: str = "127.0.0.1",
              wait: bool = True) -> Server:
        server = Server(workdir or tmp_path / "work", *extra, env=env, host=host).start(wait=wait)
        started.append(server)
        return server

    yield start
    for server in started:
        server.stop()


def study_names(workdir: Path) -> list[str]:
    """The studies in a work directory's default journal store, read directly (not through the API)."""
    import optuna

    from sweeps.study import default_storage, open_storage

    journal = Path(workdir) / "optuna" / "journal.log"
    if not journal.exists():
        return []
    return sorted(optuna.get_all_study_names(open_storage(default_storage(workdir))))


def tiny_comparison(name: str = "cmp-tiny", **changes) -> dict:
    """A small valid comparison spec (validation and creation only: nothing of it is trained here)."""
    spec = {"name": name, "kind": "comparison", "game": "intersection",
            "methods": [{"label": "SSL", "preset": "intersection/ssl-fast"},
                        {"label": "VH", "preset": "intersection/vh-fast"}],
            "types": ["a,a"], "seeds": [0, 1], "budget": {"steps": 200},
            "data": {"n": 6}, "tests": [{"n": 4, "seed": 1000}]}
    spec.update(changes)
    return spec


def tiny_sweep(name: str = "sweep-tiny", **changes) -> dict:
    spec = {"name": name, "kind": "sweep", "base": "intersection/hl-fast", "types": "a,a",
            "data": {"n": 6}, "validation": {"n": 4, "seed": 500},
            "search_space": {"network.activation": {"kind": "choice", "values": ["tanh", "relu"]}},
            "objectives": [{"metric": "value_mae"}], "trials": 3, "budget": {"steps": 200}}
    spec.update(changes)
    return spec


@pytest.fixture
def databases():
    """Two fresh databases, one for the Optuna study and one for the MLflow backend store."""
    from tests.conftest import fresh_postgres_database

    with fresh_postgres_database("nashlab_e2e_optuna") as optuna_db, \
            fresh_postgres_database("nashlab_e2e_mlflow") as mlflow_db:
        yield [f"postgresql+psycopg://postgres@127.0.0.1:5432/{name}" for name in (optuna_db, mlflow_db)]


class MlflowServer:
    """``mlflow server`` with served artifacts on a loopback port (its own session, so ``kill()`` stops all of it)."""

    def __init__(self, backend: str, root: Path):
        self.backend, self.root, self.port = backend, Path(root), free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        self.proc = None

    def start(self) -> MlflowServer:
        env = {**os.environ, "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"}
        log = open(self.root / "mlflow.log", "a")
        self.proc = subprocess.Popen(["mlflow", "server", "--backend-store-uri", self.backend, "--serve-artifacts",
                                      "--artifacts-destination", str(self.root / "mlartifacts"), "--host", "127.0.0.1",
                                      "--port", str(self.port), "--workers", "1"], env=env, stdout=log,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.time() + 120
        while time.time() < deadline:
            assert self.proc.poll() is None, (self.root / "mlflow.log").read_text()[-3000:]
            try:
                with urllib.request.urlopen(self.uri + "/health", timeout=2):
                    return self
            except OSError:
                time.sleep(0.5)
        raise AssertionError(f"mlflow server did not answer in 120 s: {(self.root / 'mlflow.log').read_text()[-3000:]}")

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)  # the server and its uvicorn workers
            self.proc.wait(timeout=30)


@pytest.fixture
def mlflow_server(databases, tmp_path):
    """The URI of a running ``mlflow server`` on a fresh backend database; stopped after."""
    with running_mlflow_server(databases[1], tmp_path) as uri:
        yield uri


class ThrowawayPostgres:
    """A PostgreSQL cluster of its own (initdb in a temporary directory, a free loopback port), so a test can
    stop and restart it without touching the machine's server. Run as the ``postgres`` user when we are root
    (initdb refuses root)."""

    BIN = Path("/usr/lib/postgresql/15/bin")

    def __init__(self):
        import shutil
        import tempfile

        self.bin = self.BIN if (self.BIN / "initdb").exists() else Path(shutil.which("initdb")).resolve().parent
        self.dir = Path(tempfile.mkdtemp(prefix="nashlab-pg-"))
        self.port = free_port()
        self.as_user = ["runuser", "-u", "postgres", "--"] if os.geteuid() == 0 else []
        if self.as_user:
            shutil.chown(self.dir, "postgres")
        self.url = f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/optuna"

    def _run(self, *args: str) -> None:
        subprocess.run([*self.as_user, *args], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)

    def _ctl(self, *args: str) -> None:
        self._run(str(self.bin / "pg_ctl"), "-D", str(self.dir / "data"), "-l", str(self.dir / "server.log"), "-w",
                  *args)

    def create(self) -> ThrowawayPostgres:
        self._run(str(self.bin / "initdb"), "-D", str(self.dir / "data"), "-A", "trust", "-U", "postgres",
                  "--no-sync", "-E", "UTF8")
        self.start()
        self._run(str(self.bin / "createdb"), "-h", "127.0.0.1", "-p", str(self.port), "-U", "postgres", "optuna")
        return self

    def start(self) -> None:
        self._ctl("-o", f"-p {self.port} -k {self.dir} -c listen_addresses=127.0.0.1 -c fsync=off", "start")

    def stop(self, mode: str = "fast") -> None:
        self._ctl("-m", mode, "stop")

    def destroy(self) -> None:
        import shutil

        try:
            self.stop("immediate")
        except subprocess.CalledProcessError:
            pass  # already stopped
        shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture
def throwaway_postgres():
    cluster = ThrowawayPostgres().create()
    yield cluster
    cluster.destroy()
