"""Fixtures for the learning tests: tiny real ground truth, per-test work directories, quick configs.

Ground truth comes from the real generator (``games.pmp.generate``), a handful of trajectories per game,
made once per session into a session temporary directory; every test gets its own work directory (MLflow
store, checkpoints). ``quick_config`` shrinks a preset's point counts so a step takes milliseconds while
keeping its method, normalisers, norms and schedules' shapes.
"""

from __future__ import annotations

import pytest

from configs import load_config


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
        return load_config(preset, quick_overrides(preset, dataset, **kwargs) + list(extra))

    return make
