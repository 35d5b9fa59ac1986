"""The work directory: ``./nashlab-work`` by default, ``--workdir`` or ``NASHLAB_WORKDIR`` to move it.

It holds ``mlflow.db`` and MLflow artifacts, the Optuna journal, generated datasets and logs; nothing is
ever written inside the package.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def resolve_workdir(workdir: str | os.PathLike | None = None) -> Path:
    """The work directory, created if missing; a ``ValueError`` starting with ``--workdir:`` when it cannot be
    created or written (checked by writing a file: permissions alone do not say so for root or read-only
    file systems)."""
    path = Path(workdir or os.environ.get("NASHLAB_WORKDIR") or "nashlab-work").resolve()
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError as exc:
        raise ValueError(f"--workdir: {path} is not a writable directory ({exc.strerror or exc}); pass --workdir "
                         "(or set NASHLAB_WORKDIR to) a directory you can write to") from None
    return path


def default_tracking_uri(workdir: Path) -> str:
    """The embedded MLflow store: a SQLite file in the work directory."""
    return f"sqlite:///{Path(workdir) / 'mlflow.db'}"


def resolve_tracking_uri(tracking_uri: str | None, workdir: Path) -> str:
    """The MLflow tracking URI of a command: ``--tracking-uri``, else ``$MLFLOW_TRACKING_URI`` (as every MLflow
    user expects), else the work directory's embedded SQLite store."""
    return tracking_uri or os.environ.get("MLFLOW_TRACKING_URI") or default_tracking_uri(workdir)


def default_artifact_root(workdir: Path) -> str:
    return (Path(workdir) / "mlartifacts").as_uri()


def experiment_artifact_location(tracking_uri: str, workdir: Path) -> str | None:
    """Where a new experiment keeps artifacts: the work directory for an embedded store (left to MLflow, a
    sqlite store's experiments keep them in ./mlruns of whatever directory the process runs in); a tracking
    server's own choice otherwise (``mlflow-artifacts:`` with ``--serve-artifacts``, so its UI shows every
    artifact)."""
    return default_artifact_root(workdir) if tracking_uri.startswith(("sqlite:", "file:")) else None


def initialise_tracking_store(tracking_uri: str) -> None:
    """Create an embedded (sqlite) MLflow store's schema once, under a file lock.

    Two processes that open a fresh sqlite store at the same moment both run its migrations and one
    fails ("table ... already exists"); the lock makes the first create it and the others find it.
    Other stores (servers, PostgreSQL) are left alone.
    """
    if not tracking_uri.startswith("sqlite:///"):
        return
    import fcntl

    from mlflow.tracking import MlflowClient

    db = Path(tracking_uri.removeprefix("sqlite:///"))
    db.parent.mkdir(parents=True, exist_ok=True)
    with open(db.with_name(db.name + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            MlflowClient(tracking_uri=tracking_uri).search_experiments(max_results=1)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
