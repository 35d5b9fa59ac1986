"""Fixtures shared by every test: MLflow never waits on a network, one torch thread per test; tiny real ground
truth, per-test work directories and quick configs for the training tests.

Ground truth comes from the real generator (``games.pmp.generate``), a handful of trajectories per game, made
once per session into a session temporary directory; every test gets its own work directory (MLflow store,
checkpoints). ``quick_config`` shrinks a preset's point counts so a step takes milliseconds while keeping its
method, normalisers, norms and schedules' shapes.

The `gpu` marker really gates: a test marked `gpu` runs only when selected with `-m gpu`, and then fails
(never skips) when no CUDA device is present.
"""

from __future__ import annotations

import contextlib
import os
import uuid

import pytest
from checkout_guard import pytest_sessionfinish, pytest_sessionstart  # noqa: F401 - the hooks, see its docstring

pytest_plugins = ("pytester",)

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
    # slow tests first: pytest-xdist hands out tests in this order, so the long ones start while short ones
    # fill the gaps, instead of one long test running alone at the end
    items.sort(key=lambda item: "slow" not in item.keywords)
    if "gpu" in (config.getoption("-m") or ""):
        return
    skip = pytest.mark.skip(reason="gpu test: select with -m gpu on a machine with CUDA")
    for item in items:
        if "gpu" in item.keywords:
            item.add_marker(skip)



@pytest.fixture
def workdir(tmp_path):
    path = tmp_path / "work"
    path.mkdir()
    return path


def _generate(out, game, params, n, strategies=None):
    from games.pmp.generate import GenerationConfig, generate
    from games.pmp.solve import SolverSettings

    solver = SolverSettings() if strategies is None else SolverSettings(strategies=strategies)
    generate(GenerationConfig(game=game, game_params=params, n=n, seed=0, solver=solver), out, jobs=1,
             progress=False)
    return out


@pytest.fixture(scope="session")
def intersection_data(tmp_path_factory):
    """6 real (a,a) ground-truth trajectories of Case 1 (31 points each)."""
    return _generate(tmp_path_factory.mktemp("gt") / "intersection-a-a", "intersection", {"types": ("a", "a")}, 6)


@pytest.fixture(scope="session")
def narrow_road_data(tmp_path_factory):
    """3 real ground-truth trajectories of Case 2 (the reference's guesses only: the fastest strategy)."""
    return _generate(tmp_path_factory.mktemp("gt") / "narrow-road", "narrow_road", {}, 3, strategies=("reference",))


def quick_overrides(preset: str, dataset=None, collocation: int = 256, terminal: int = 16) -> list[str]:
    """Overrides that keep ``preset``'s method and schedules but make each step cheap."""
    from configs import load_config

    raw = load_config(preset)
    out = ["trainer.validate_every_steps=2", "trainer.log_every_steps=1", "data.validation_share=0.34",
           "data.validation_collocation_points=128"]
    if dataset is not None:
        out.append(f"data.dataset={dataset}")
    if raw.data.collocation_points:
        out += [f"data.collocation_points={collocation}", f"data.terminal_points={terminal}"]
    return out


@pytest.fixture
def quick_config():
    def make(preset: str, dataset=None, extra=(), **kwargs):
        from configs import load_config

        return load_config(preset, quick_overrides(preset, dataset, **kwargs) + list(extra))

    return make
