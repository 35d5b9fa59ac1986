"""Fixtures shared by every test: MLflow never waits on a network, one torch thread per test.

The `gpu` marker really gates: a test marked `gpu` runs only when selected with `-m gpu`, and then fails
(never skips) when no CUDA device is present.
"""

from __future__ import annotations

import contextlib
import os
import uuid

import pytest

#: this machine's PostgreSQL server (trust auth), as tests reach it
POSTGRES = "postgresql://postgres@127.0.0.1:5432"


@contextlib.contextmanager
def fresh_postgres_database(prefix: str = "nashlab_test"):
    """A new, empty database on this machine's PostgreSQL server, dropped (connections and all) afterwards;
    yields its name. The machine's own databases are never touched."""
    import psycopg

    name = f"{prefix}_{uuid.uuid4().hex[:10]}"
    with psycopg.connect(f"{POSTGRES}/postgres", autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    try:
        yield name
    finally:
        with psycopg.connect(f"{POSTGRES}/postgres", autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')

# set before any test module imports mlflow; the default retries hang minutes against a dead server
os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", "5")


@pytest.fixture(autouse=True)
def _isolated_workdir(monkeypatch):
    """No test reads or writes the developer's ./nashlab-work through NASHLAB_WORKDIR."""
    monkeypatch.delenv("NASHLAB_WORKDIR", raising=False)


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """Tiny tensors on a shared 2-core machine: one intra-op thread is several times faster than two."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def pytest_collection_modifyitems(config, items):
    if "gpu" in (config.getoption("-m") or ""):
        return
    skip = pytest.mark.skip(reason="gpu test: select with -m gpu on a machine with CUDA")
    for item in items:
        if "gpu" in item.keywords:
            item.add_marker(skip)
