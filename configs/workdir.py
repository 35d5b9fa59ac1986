"""The work directory: ``./nashlab-work`` by default, ``--workdir`` or ``NASHLAB_WORKDIR`` to move it.

It holds ``mlflow.db`` and MLflow artifacts, the Optuna journal, generated datasets and logs; nothing is
ever written inside the package.
"""

from __future__ import annotations

import os
from pathlib import Path


def resolve_workdir(workdir: str | os.PathLike | None = None) -> Path:
    path = Path(workdir or os.environ.get("NASHLAB_WORKDIR") or "nashlab-work").resolve()
    path.mkdir(parents=True, exist_ok=True)
    return path


def default_tracking_uri(workdir: Path) -> str:
    """The embedded MLflow store: a SQLite file in the work directory."""
    return f"sqlite:///{Path(workdir) / 'mlflow.db'}"


def default_artifact_root(workdir: Path) -> str:
    return (Path(workdir) / "mlartifacts").as_uri()
