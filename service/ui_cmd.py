"""``nashlab ui``: the MLflow UI over the work directory's store, and the optuna-dashboard command of its studies.

It runs ``mlflow server`` on the work directory's ``mlflow.db`` (artifacts in its ``mlartifacts``, nothing
written where the command runs) with MLflow's GenAI job runner off (``MLFLOW_SERVER_ENABLE_JOB_EXECUTION=false``:
ten more processes and about 2.5 GB otherwise) and one worker, waits until it answers, then prints the link
that opens the ``nashlab`` experiment's runs table (``#/experiments/ID/runs?workflowType=machine_learning``:
MLflow 3.18 opens its GenAI onboarding page at the bare experiment URL) and, when the work directory holds
Optuna studies, the ``optuna-dashboard`` command over their journal. Ctrl-C stops the server.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from service.net import loopback

#: the optuna-dashboard release checked against nashlab's journal (Optuna 5.0's JournalFileBackend)
DASHBOARD = "optuna-dashboard==0.21.0"


def store_workdir(workdir: str | None) -> Path:
    """The work directory of ``--workdir`` (or ``$NASHLAB_WORKDIR``, else ``./nashlab-work``); a ``ValueError``
    when it holds no MLflow store. Nothing is created: opening a missing sqlite store would make an empty one."""
    path = Path(workdir or os.environ.get("NASHLAB_WORKDIR") or "nashlab-work").resolve()
    if not (path / "mlflow.db").is_file():
        raise ValueError(f"--workdir: no MLflow store (mlflow.db) in {path}; give the work directory of a nashlab "
                         f"train, sweep or compare (--workdir DIR or $NASHLAB_WORKDIR)")
    return path


def free_port(host: str) -> int:
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


def check_port(host: str, port: int) -> int:
    """``port`` (a free one for 0), refused when it is out of range or taken on ``host``."""
    if not 0 <= port < 65536:
        raise ValueError(f"--port: {port}; give 1 to 65535 (0: a free one)")
    if port == 0:
        return free_port(host)
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError as exc:
            raise ValueError(f"--port: cannot listen on {host}:{port} ({exc.strerror or exc}); give another --port "
                             f"(0: a free one)") from None
    return port


def base_url(host: str, port: int) -> str:
    """The address a browser on this machine opens (a wildcard listen address is reached on loopback)."""
    shown = {"0.0.0.0": "127.0.0.1", "::": "[::1]", "": "127.0.0.1"}.get(host, f"[{host}]" if ":" in host else host)
    return f"http://{shown}:{port}"


def runs_link(tracking_uri: str, experiment: str, base: str) -> tuple[str, bool]:
    """``(url, found)``: the experiment's runs table, or the experiments list when the store has no such
    experiment."""
    from mlflow.tracking import MlflowClient

    found = MlflowClient(tracking_uri=tracking_uri).get_experiment_by_name(experiment)
    if found is None:
        return f"{base}/#/experiments", False
    return f"{base}/#/experiments/{found.experiment_id}/runs?workflowType=machine_learning", True


def study_names(journal: Path) -> list[str]:
    """The Optuna studies in the work directory's journal (none when it has no journal)."""
    if not journal.is_file():
        return []
    import optuna

    from sweeps.study import JOURNAL_PREFIX, open_storage

    return sorted(optuna.get_all_study_names(open_storage(f"{JOURNAL_PREFIX}{journal}")))


def dashboard_lines(journal: Path, host: str) -> list[str]:
    """What to run to browse the studies in optuna-dashboard (and how to install it when it is not)."""
    names = study_names(journal)
    if not names:
        return []
    installed = shutil.which("optuna-dashboard") or Path(sys.executable).with_name("optuna-dashboard").is_file()
    lines = [f"optuna studies: {', '.join(names)}; browse them with:",
             f"  optuna-dashboard --storage-class JournalFileStorage --host {host} --port 8080 {journal}",
             "  then open: http://127.0.0.1:8080/dashboard"]
    if not installed:
        lines.append(f"  (not installed here: pip install {DASHBOARD})")
    return lines


def server_command(workdir: Path, host: str, port: int) -> list[str]:
    from configs.workdir import default_artifact_root, default_tracking_uri

    mlflow = Path(sys.executable).with_name("mlflow")
    launcher = [str(mlflow)] if mlflow.is_file() else [sys.executable, "-m", "mlflow"]
    artifacts = default_artifact_root(workdir)
    return [*launcher, "server", "--backend-store-uri", default_tracking_uri(workdir),
            "--default-artifact-root", artifacts, "--artifacts-destination", artifacts,
            "--host", host, "--port", str(port), "--workers", "1",
            "--uvicorn-opts", "--no-access-log"]  # its errors still show; a line per request would bury the link


def wait_healthy(proc: subprocess.Popen, base: str, timeout: float) -> bool:
    """True once the server answers ``/health``; False when it exited first or did not answer in time."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            with urllib.request.urlopen(f"{base}/health", timeout=2) as answer:
                if answer.status == 200:
                    return True
        except OSError:
            pass
        time.sleep(0.3)
    return False


def stop(proc: subprocess.Popen, grace: float = 10.0) -> None:
    """SIGTERM the server's process group (mlflow and its uvicorn worker), SIGKILL it after ``grace`` s."""
    for sig, wait in ((signal.SIGTERM, grace), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(wait)
            break
        except subprocess.TimeoutExpired:
            continue


def _interrupt(signum, frame):
    raise KeyboardInterrupt  # Ctrl-C, or a SIGTERM to ``nashlab ui``: the server is stopped in ``run``


def run(args) -> int:
    workdir = store_workdir(args.workdir)
    port = check_port(args.host, args.port)
    from configs.workdir import default_tracking_uri

    base = base_url(args.host, port)
    link, found = runs_link(default_tracking_uri(workdir), args.experiment, base)
    env = {**os.environ, "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"}
    env.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    if not loopback(args.host):
        print(f"nashlab ui: warning: {args.host} is reachable from other machines and the MLflow UI has no login",
              file=sys.stderr)
    print(f"starting the MLflow UI over {workdir / 'mlflow.db'} ...", flush=True)
    # its own process group: Ctrl-C reaches this process only, which then stops the server and its worker
    proc = subprocess.Popen(server_command(workdir, args.host, port), env=env, start_new_session=True,
                            stdin=subprocess.DEVNULL)
    # set, not inherited: a shell's background job ignores SIGINT, and SIGTERM should stop the server too
    previous = {sig: signal.signal(sig, _interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        if not wait_healthy(proc, base, args.start_timeout):
            code = proc.poll()
            what = f"exited with status {code}" if code is not None else \
                f"did not answer within {args.start_timeout:g} s (--start-timeout)"
            raise ValueError(f"mlflow server on {base} {what}; see its messages above")
        print(f"open: {link}" if found else
              f"open: {link} (no experiment {args.experiment!r} in this store yet)", flush=True)
        for line in dashboard_lines(workdir / "optuna" / "journal.log", args.host):
            print(line, flush=True)
        print("Ctrl-C stops it", flush=True)
        code = proc.wait()
        print(f"nashlab ui: mlflow server exited with status {code}", file=sys.stderr)
        return code or 1
    except KeyboardInterrupt:
        print("stopping the MLflow UI", flush=True)
        return 0
    finally:
        stop(proc)
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def add_parser(sub) -> None:
    p = sub.add_parser("ui", help="browse the work directory's runs in the MLflow UI",
                       description=__doc__.splitlines()[0])
    p.add_argument("--workdir", help="work directory (default ./nashlab-work or $NASHLAB_WORKDIR)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=5000, help="port (default 5000; 0 picks a free one)")
    p.add_argument("--experiment", default="nashlab", help="MLflow experiment the link opens (default nashlab)")
    p.add_argument("--start-timeout", type=float, default=120.0,
                   help="seconds to wait for the server to answer (default 120)")
    p.set_defaults(func=run)
