"""Fixtures of the evaluation tests: per-test thread setting, a real ground-truth test set, MLflow stores."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def real_test_set(tmp_path_factory) -> Path:
    """A real ground-truth test set: 3 Case-1 (a,a) starts from X_GT on the 0.02 s grid, by `nashlab generate`."""
    from games.pmp.generate import GenerationConfig, generate

    out = tmp_path_factory.mktemp("gt") / "test_a_a"
    config = GenerationConfig(game="intersection", game_params={"types": ("a", "a")}, n=3, domain="gt", seed=1234,
                              dt=0.02)
    generate(config, out, jobs=1, progress=False)
    return out


@pytest.fixture(scope="session")
def _mlflow_template(tmp_path_factory) -> Path:
    """An initialised empty sqlite MLflow store (the schema migration takes seconds; tests copy the file)."""
    from mlflow.tracking import MlflowClient

    path = tmp_path_factory.mktemp("mlflow-template") / "mlflow.db"
    MlflowClient(tracking_uri=f"sqlite:///{path}").search_experiments()
    return path


@pytest.fixture
def tracking_uri(tmp_path, _mlflow_template) -> str:
    """A fresh sqlite MLflow store in this test's temporary directory."""
    db = tmp_path / "mlflow.db"
    shutil.copy(_mlflow_template, db)
    return f"sqlite:///{db}"
