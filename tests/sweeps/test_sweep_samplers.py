"""Every sampler a spec may name, with two workers, as a user runs it: ``nashlab sweep SPEC --workers 2`` ends
clean (exit 0, no traceback, every trial complete), and the ask-and-tell pieces under it.

The grid sampler stops the study itself (``study.stop()`` in its ``after_trial``) once its grid is taken,
which Optuna allows inside ``study.optimize`` only; a worker tells outside it, so it used to end with a
traceback and exit 1 while the command exited 0. A failed worker now fails the command.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import typing
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from configs.sweep_spec import SamplerSpec, parse_spec
from sweeps import study as st
from tests.conftest import POSTGRES, fresh_postgres_database
from tests.sweeps.conftest import shrink

ROOT = Path(__file__).resolve().parents[2]
SAMPLERS = typing.get_args(SamplerSpec.model_fields["name"].annotation)


def _spec(sampler: str):
    """Table II's boundary-norm sweep at test size: two grid points (L1, L2), two trials."""
    raw = shrink("table2-boundary-norm", steps=30, trials=2).model_dump(mode="json")
    raw["name"] = f"two-workers-{sampler}"
    raw["search_space"]["trainer.seed"]["values"] = [0]
    raw["sampler"] = {"name": sampler, "seed": 0}
    if sampler == "nsga2":  # as vh-hardening: two objectives
        raw["objectives"] = [{"metric": "value_mae"}, {"metric": "avoidable_collision_rate"}]
    return parse_spec(raw)


def test_every_sampler_a_spec_may_name_is_tested():
    assert set(SAMPLERS) == {"tpe", "grid", "random", "nsga2"}


def _sweep_with_two_workers(spec, stores, tmp_path, *storage: str) -> optuna.Study:
    """``nashlab sweep SPEC --workers 2`` as a user runs it; asserts it ended clean; the study."""
    spec_file = tmp_path / "spec.json"
    spec_file.write_text(json.dumps(spec.model_dump(mode="json")))
    cmd = [sys.executable, "-m", "service.cli", "sweep", str(spec_file), "--workers", "2", "--threads", "1",
           "--workdir", str(stores.workdir), "--progress-seconds", "1", *storage]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MLFLOW_DISABLE_TELEMETRY": "true"}
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-4000:]  # and so did both workers: a failed one fails the command
    assert "Traceback" not in done.stderr, done.stderr[-4000:]
    assert "worker(s) failed" not in done.stderr
    # Optuna's advice for ask-and-tell with heartbeats, which the workers' own heartbeat makes moot
    assert "Heartbeat of storage is supposed to be used" not in done.stderr
    study = optuna.load_study(study_name=spec.name, storage=st.open_storage(storage[-1] if storage else
                                                                            stores.storage_url))
    counted = [t for t in study.get_trials() if not t.user_attrs.get("surplus")]
    assert [t.state for t in counted] == [TrialState.COMPLETE] * spec.trials, [t.state for t in counted]
    return study


@pytest.mark.slow
@pytest.mark.parametrize("sampler", SAMPLERS)
def test_a_sweep_with_two_workers_ends_clean(sampler, stores, tmp_path):
    study = _sweep_with_two_workers(_spec(sampler), stores, tmp_path)
    if sampler == "grid":  # each grid point once
        assert sorted(t.params["method.boundary_norm"] for t in study.get_trials()) == ["l1", "l2"]


@pytest.mark.slow
def test_a_grid_sweep_on_postgresql_with_two_workers_ends_clean(stores, tmp_path):
    """The same with heartbeats (PostgreSQL): no traceback, and no warning about them either."""
    with fresh_postgres_database() as name:
        url = f"{POSTGRES.replace('postgresql://', 'postgresql+psycopg://')}/{name}"
        study = _sweep_with_two_workers(_spec("grid"), stores, tmp_path, "--storage", url)
        assert sorted(t.params["method.boundary_norm"] for t in study.get_trials()) == ["l1", "l2"]


def _grid_study(tmp_path, name="grid"):
    storage = st.open_storage(st.default_storage(tmp_path))
    sampler = optuna.samplers.GridSampler({"x": [0, 1]}, seed=0)
    return storage, optuna.create_study(storage=storage, study_name=name, sampler=sampler, load_if_exists=True)


def test_telling_the_last_grid_point_outside_optimize_is_no_error(tmp_path):
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage, study = _grid_study(tmp_path)
    _, other = _grid_study(tmp_path)  # a second worker on the same store
    first, second = study.ask(), other.ask()
    for trial in (first, second):
        trial.suggest_categorical("x", [0, 1])
    st.tell(study, first, 1.0, TrialState.COMPLETE)
    st.tell(other, second, 2.0, TrialState.COMPLETE)  # the grid is taken: the sampler calls study.stop()
    assert [t.state for t in study.get_trials()] == [TrialState.COMPLETE] * 2
    assert sorted(t.params["x"] for t in study.get_trials()) == [0, 1]

    # which plain study.tell does not survive (Optuna documents it for ask-and-tell)
    _, again = _grid_study(tmp_path / "plain")
    trials = [again.ask(), again.ask()]
    for trial in trials:
        trial.suggest_categorical("x", [0, 1])
    again.tell(trials[0], 1.0)
    with pytest.raises(RuntimeError, match="Study.stop"):
        again.tell(trials[1], 2.0)
    assert trials[1].study.get_trials()[1].state == TrialState.COMPLETE  # told all the same


def test_a_failed_grid_trial_is_retried_on_its_own_grid_point_with_the_retry_attributes_only(tmp_path):
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage, study = _grid_study(tmp_path)
    trial = study.ask()
    x = trial.suggest_categorical("x", [0, 1])
    for key, value in {"owner": {"nashlab.owner.pid": "1"}, "mlflow_run_id": "r", "failure": "boom"}.items():
        trial.set_user_attr(key, value)
    st.tell(study, trial, None, TrialState.FAIL)
    assert st.retry(study, study.get_trials()[0])
    waiting = study.get_trials(states=(TrialState.WAITING,))
    assert len(waiting) == 1 and waiting[0].params == {"x": x}
    assert waiting[0].user_attrs == {"attempt": 2, "retry_of": trial.number}  # not the dead attempt's own
    assert waiting[0].system_attrs["grid_id"] == study.get_trials()[0].system_attrs["grid_id"]
    assert waiting[0].system_attrs["retry_history"] == [trial.number]  # Optuna's own record of the retry
    again = study.ask()  # the retry: its own point, whatever the grid has left
    assert again.number == waiting[0].number and again.suggest_categorical("x", [0, 1]) == x
    st.tell(study, again, None, TrialState.FAIL)
    assert st.retry(study, study.get_trials()[again.number])  # attempt 3, the last
    third = study.ask()
    third.suggest_categorical("x", [0, 1])
    st.tell(study, third, None, TrialState.FAIL)
    assert not st.retry(study, study.get_trials()[third.number])
    assert study.get_trials()[third.number].user_attrs["attempt"] == st.MAX_RETRY + 1


def test_a_worker_that_fails_fails_the_command(stores, monkeypatch, tmp_path):
    """Workers that exit 3 at once: the launcher says so, and the study is not done (the command exits 1)."""
    from sweeps import runner

    monkeypatch.chdir(tmp_path)  # the parent run's experiment keeps artifacts under the working directory
    spec = _spec("random")
    monkeypatch.setattr(runner, "worker_command", lambda *args: [sys.executable, "-c", "raise SystemExit(3)"])
    lines = []
    _summary, done, _ = runner.launch(spec, stores, workers=2, poll_seconds=0.2, report=lines.append)
    assert not done
    assert f"{spec.name}: 6 local worker(s) failed (exit status 3, 3, 3, 3, 3, 3)" in lines[-1]
