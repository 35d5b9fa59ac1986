"""Fixtures for the sweep and comparison tests: shipped specs shrunk to seconds, real stores per test.

``tiny_spec`` keeps a shipped spec's structure (base presets, search space, sampler, objectives, methods,
tests) and shrinks what costs time: a handful of starts per dataset, 20 steps per trial, small batches.
Ground truth is generated once per session into a cache and copied into each test's work directory, where
the study finds it by its content (as a rerun would).
"""

from __future__ import annotations

import shutil

import pytest

from configs.sweep_spec import load_spec, parse_spec

#: overrides that make a step of any shipped preset take milliseconds
TINY = {"network.width": 16, "data.validation_collocation_points": 64, "trainer.log_every_steps": 1}
TINY_SUPERVISED = {"data.supervised_batch": 64}
TINY_COLLOCATION = {"data.collocation_points": 64, "data.terminal_points": 4}


def tiny_overrides(preset: str) -> dict:
    from configs.loader import load_config

    config = load_config(preset)
    out = dict(TINY)
    if config.data.supervised_batch is not None or config.method.name in ("supervised", "hybrid"):
        out.update(TINY_SUPERVISED)
    if config.data.collocation_points:
        out.update(TINY_COLLOCATION)
    return out


def shrink(name: str, *, steps: int = 60, trials: int = 2, seeds=None, budget=None) -> object:
    """The shipped spec ``name`` at test size."""
    raw = load_spec(name).model_dump(mode="json")
    raw["budget"] = budget or {"steps": steps}
    if raw["kind"] == "sweep":
        preset_param = raw["search_space"].get("preset")
        if preset_param:  # each base preset its own tiny overrides (SL takes no collocation points)
            for preset in preset_param["values"]:
                raw["preset_overrides"][preset] = {**raw["preset_overrides"].get(preset, {}),
                                                   **tiny_overrides(preset)}
        else:
            raw["overrides"] = {**raw.get("overrides", {}), **tiny_overrides(raw["base"])}
        raw["trials"] = trials
        # a factorial written as first trials (pr-time-to-quality's four) keeps its first ones, in order
        raw["first_trials"] = raw.get("first_trials", [])[:trials]
        if raw.get("data"):
            full, raw["data"]["n"] = raw["data"]["n"], 6
            # hl-ground-truth-share's shares of the pool stay shares of the tiny pool (1000 of 1000 -> 6 of 6)
            cap = raw["search_space"].get("data.max_trajectories")
            if cap:
                def scaled(v):
                    return max(1, round(v * 6 / full))
                cap["values"] = [scaled(v) for v in cap["values"]]
                for trial in raw["first_trials"]:
                    trial["data.max_trajectories"] = scaled(trial["data.max_trajectories"])
        raw["validation"].update(n=4, dt=0.1)
        if seeds is not None and raw.get("seeds"):  # a several-seed sweep at test size
            raw["seeds"] = seeds
    else:
        for method in raw["methods"]:
            method["overrides"] = {**method.get("overrides", {}), **tiny_overrides(method["preset"])}
        raw["data"]["n"] = 6
        for test in raw["tests"]:
            test.update(n=4, dt=0.1)
            if test.get("limit"):  # paper-table4: the first 600 collision-free of 700, here 2 of 4
                test["limit"] = 2
        if seeds is not None:
            raw["seeds"] = seeds
    return parse_spec(raw)


@pytest.fixture(scope="session")
def data_cache(tmp_path_factory):
    """A work directory whose ``data/`` is filled by the first test that needs a set, reused by later ones."""
    return tmp_path_factory.mktemp("sweep-data")


@pytest.fixture
def stores(tmp_path, data_cache):
    """Fresh embedded stores (journal + sqlite) in a per-test work directory that sees the cached data."""
    from configs.workdir import default_tracking_uri
    from sweeps.runner import Stores
    from sweeps.study import default_storage

    workdir = tmp_path / "work"
    (data_cache / "data").mkdir(exist_ok=True)
    shutil.copytree(data_cache / "data", workdir / "data")
    yield Stores(workdir, default_storage(workdir), default_tracking_uri(workdir))
    # keep what this test generated for the next ones
    shutil.copytree(workdir / "data", data_cache / "data", dirs_exist_ok=True)


def launch_one_trial(spec, stores):
    """Run ``spec`` (a sweep of one trial) to the end with one worker, its tables written: ``(summary, study,
    the complete trial, the files written)``."""
    import optuna

    from sweeps import study as st
    from sweeps.runner import launch
    from sweeps.tables import study_tables

    summary, done, files = launch(spec, stores, workers=1, poll_seconds=1,
                                  tabulate=lambda summary: study_tables(stores, spec, summary))
    assert done, summary.to_string()
    study = optuna.load_study(study_name=spec.name, storage=st.open_storage(stores.storage_url))
    (trial,) = [t for t in study.get_trials() if t.state == optuna.trial.TrialState.COMPLETE]
    return summary, study, trial, files
