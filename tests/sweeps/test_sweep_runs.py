"""Sweeps and comparisons end to end: real Optuna stores, real MLflow, real worker processes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pandas as pd
import pytest
import yaml
from mlflow.tracking import MlflowClient

from configs.sweep_spec import list_specs, parse_spec
from sweeps import study as st
from sweeps.runner import Stores, launch
from sweeps.tables import comparison_tables
from tests.conftest import POSTGRES, fresh_postgres_database
from tests.sweeps.conftest import launch_one_trial, shrink

SHIPPED = list_specs()


def _children(stores, parent_id):
    client = MlflowClient(tracking_uri=stores.tracking_uri)
    experiment = client.get_experiment_by_name(stores.experiment)
    return client.search_runs([experiment.experiment_id], f"tags.mlflow.parentRunId = '{parent_id}'")


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_spec_runs_two_tiny_trials(name, stores):
    # 60 steps: VH presets hold 50 gamma levels and the VH space up to 60, each needs a step
    spec = shrink(name, seeds=[0], trials=2)
    if spec.kind == "comparison":  # two methods, one seed, at most two type configurations ((a,a) and (a,na))
        raw = spec.model_dump(mode="json")
        raw["methods"] = raw["methods"][:2]
        raw["types"] = raw["types"][:2]
        spec = parse_spec(raw)
    summary, done, _ = launch(spec, stores, workers=1, poll_seconds=1)
    assert done
    complete = summary[summary["state"] == "COMPLETE"]
    assert len(complete) == (len(spec.cells()) if spec.kind == "comparison" else 2), summary.to_string()
    study = optuna.load_study(study_name=spec.name, storage=st.open_storage(stores.storage_url))
    parent = study.user_attrs["mlflow_parent_run_id"]
    children = _children(stores, parent)
    assert {r.info.run_id for r in children} == set(complete["mlflow_run_id"])
    client = MlflowClient(tracking_uri=stores.tracking_uri)
    assert client.get_run(parent).info.status == "FINISHED"
    # the study made the experiment: its artifacts in the work directory, not in ./mlruns of the current one
    experiment = client.get_experiment(client.get_run(parent).info.experiment_id)
    assert experiment.artifact_location.startswith(stores.workdir.as_uri()), experiment.artifact_location
    artifacts = {a.path for a in client.list_artifacts(parent)}
    assert {"spec.json", "summary.csv", "optuna_trials.csv", "runs.json"} <= artifacts
    for run in children:
        assert run.info.status == "FINISHED"
        assert run.data.tags["nashlab.study"] == spec.name
        assert any(k.startswith("eval/") for k in run.data.metrics)
    if spec.kind == "sweep" and spec.first_trials:  # tried first, as written, and enqueued once only
        first = min(study.get_trials(), key=lambda t: t.number)
        assert first.params == spec.first_trials[0]
        launch(spec, stores, workers=1, poll_seconds=1)
        again = optuna.load_study(study_name=spec.name, storage=st.open_storage(stores.storage_url)).get_trials()
        assert len(again) == len(study.get_trials())


@pytest.mark.slow
def test_rerunning_a_finished_sweep_runs_nothing(stores):
    spec = shrink("table2-boundary-norm", trials=2)
    launch(spec, stores, workers=1, poll_seconds=1)
    before = optuna.load_study(study_name=spec.name, storage=st.open_storage(stores.storage_url)).get_trials()
    summary, done, _ = launch(spec, stores, workers=1, poll_seconds=1)
    after = optuna.load_study(study_name=spec.name, storage=st.open_storage(stores.storage_url)).get_trials()
    assert done and len(after) == len(before) == 2


@pytest.mark.slow
def test_a_pruned_trial_is_pruned_in_optuna_and_killed_in_mlflow(stores):
    raw = shrink("hl-fast-tuning", trials=1, steps=40).model_dump(mode="json")
    raw["pruner"] = {"name": "threshold", "upper": 1e-12, "warmup_reports": 0, "metric": "val/value_mae"}
    raw["overrides"]["trainer.validate_every_steps"] = 10
    spec = parse_spec(raw)
    summary, done, _ = launch(spec, stores, workers=1, poll_seconds=1)
    assert list(summary["state"]) == ["PRUNED"]
    run = MlflowClient(tracking_uri=stores.tracking_uri).get_run(summary["mlflow_run_id"].iloc[0])
    assert run.info.status == "KILLED"


def _comparison():
    return shrink("compare-default", seeds=[0, 1])  # 5 methods x 2 seeds = 10 cells


def test_a_budget_a_cell_cannot_take_is_refused_before_any_trial(stores):
    spec = shrink("compare-default", seeds=[0], steps=20)  # VH needs a step per gamma level (50)
    with pytest.raises(ValueError, match=r"^budget: 20 is too few steps .* \(cell VH\|a,a\|0\)"):
        launch(spec, stores, workers=1, poll_seconds=1)
    study = optuna.load_study(study_name=spec.name, storage=st.open_storage(stores.storage_url))
    assert study.get_trials() == []


def _complete_cells(stores, name):
    study = optuna.load_study(study_name=name, storage=st.open_storage(stores.storage_url))
    complete = [t.user_attrs["slot"] for t in study.get_trials() if t.state == optuna.trial.TrialState.COMPLETE]
    return complete


@pytest.mark.slow
def test_comparison_with_two_workers_gives_one_complete_trial_per_cell_and_a_table(stores):
    spec = _comparison()
    summary, done, files = launch(spec, stores, workers=2, poll_seconds=1,
                                  tabulate=lambda s: comparison_tables(stores, spec, s))
    assert done
    complete = _complete_cells(stores, spec.name)
    assert sorted(complete) == sorted(c["slot"] for c in spec.cells())
    table = next(f for f in files if f.name == "table1.csv")
    import pandas as pd

    frame = pd.read_csv(table)  # one pooled row per test set and method, both seeds in each
    assert sorted(frame["method"].str.split().str[0]) == sorted(["SL", "SSL", "HL", "VH", "PR"] * 2)
    assert set(frame["seeds"]) == {"0,1"} and set(frame["runs"]) == {2}
    # pooled over the seeds, with the per-seed spread beside it
    assert (frame["avoidable_min"] <= frame["avoidable_rate"] + 1e-12).all()
    assert (frame["avoidable_rate"] <= frame["avoidable_max"] + 1e-12).all()
    assert (frame["avoidable_n"] == 2 * 4).all()  # two seeds x four test starts
    # the same pooled rates on the parent run, a column of the runs table to sort the studies by
    from sweeps.parent import _metric_part

    study = optuna.load_study(study_name=spec.name, storage=st.open_storage(stores.storage_url))
    parent = study.user_attrs["mlflow_parent_run_id"]
    metrics = MlflowClient(tracking_uri=stores.tracking_uri).get_run(parent).data.metrics
    for row in frame.itertuples():
        prefix = "/".join(_metric_part(p) for p in (row.method, row.domain, row.types))
        assert metrics[f"{prefix}/avoidable_collision_rate"] == pytest.approx(row.avoidable_rate)
        assert metrics[f"{prefix}/runs"] == 2
    # what each cell spent, one row a cell, read back from its run: the same counts the pooled table adds up
    cells = pd.read_csv(next(f for f in files if f.name == "cells.csv"))
    assert sorted(f"{r.method}|{r.types}|{r.seed}" for r in cells.itertuples()) == sorted(complete)
    client = MlflowClient(tracking_uri=stores.tracking_uri)
    for row in cells.itertuples():
        run = client.get_run(row.mlflow_run_id)
        assert run.data.tags["nashlab.cell"] == f"{row.method}|{row.types}|{row.seed}"
        assert row.steps == int(run.data.params["budget.steps"]) == int(run.data.params["trainer.max_steps"])
        assert row.gt_n == 4 and row.gt_avoidable / row.gt_n == pytest.approx(row.gt_rate)
        assert row.replans == 0 and row.run_seconds > 0
    for row in frame[frame["domain"] == "gt"].itertuples():
        mine = cells[cells["method"] == row.method.split()[0]]
        assert mine["gt_avoidable"].sum() / mine["gt_n"].sum() == pytest.approx(row.avoidable_rate)


@pytest.mark.slow
def test_a_comparison_killed_mid_run_resumes_to_the_same_cells(stores, tmp_path):
    spec = _comparison()
    spec_file = tmp_path / "spec.json"
    spec_file.write_text(json.dumps(spec.model_dump(mode="json")))
    cmd = [sys.executable, "-m", "service.cli", "compare", str(spec_file), "--workdir", str(stores.workdir),
           "--workers", "1", "--progress-seconds", "1"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 240
    while time.time() < deadline:
        try:
            if _complete_cells(stores, spec.name):
                break
        except KeyError:  # the study is not created yet
            pass
        time.sleep(0.5)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = _complete_cells(stores, spec.name)
    assert 1 <= len(partial) < len(spec.cells())
    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    complete = _complete_cells(stores, spec.name)
    assert sorted(complete) == sorted(c["slot"] for c in spec.cells())
    assert set(partial) <= set(complete)


@pytest.fixture
def postgres_url():
    """A fresh PostgreSQL database on the machine's server, dropped afterwards."""
    with fresh_postgres_database() as name:
        yield f"{POSTGRES.replace('postgresql://', 'postgresql+psycopg://')}/{name}"


@pytest.mark.slow
def test_the_same_comparison_on_postgresql_gives_the_same_cells(stores, postgres_url):
    spec = _comparison()
    pg = Stores(stores.workdir, postgres_url, stores.tracking_uri)
    summary, done, _ = launch(spec, pg, workers=2, poll_seconds=1)
    assert done
    study = optuna.load_study(study_name=spec.name, storage=st.open_storage(postgres_url))
    complete = [t.user_attrs["slot"] for t in study.get_trials() if t.state == optuna.trial.TrialState.COMPLETE]
    assert sorted(complete) == sorted(c["slot"] for c in spec.cells())


@pytest.mark.slow
def test_a_sweep_trial_of_several_seeds_trains_each_pays_for_its_ground_truth_and_scores_the_worst(stores, tmp_path):
    """hl-time-to-quality at test size: one trial, two seeds, a wall-clock budget that charges HL's trajectories."""
    from sweeps.compare import afford
    from sweeps.data import trajectory_seconds

    raw = shrink("hl-time-to-quality", trials=1, seeds=[0, 1], budget={"seconds": 25}).model_dump(mode="json")
    raw["search_space"] = {"network.width": {"kind": "choice", "values": [16]}}  # one cheap configuration
    raw["first_trials"] = []  # the shipped first trial names the keys dropped above
    raw["ground_truth"]["min_trajectories"] = 2
    spec = parse_spec(raw)
    summary, study, trial, files = launch_one_trial(spec, stores)
    per_seed = trial.user_attrs["seed_results"]
    assert set(per_seed) == {"0", "1"}
    assert trial.value == max(r["avoidable_collision_rate"] for r in per_seed.values())  # the worst seed
    assert trial.user_attrs["results"]["validation"]["value_mae"] == max(r["value_mae"] for r in per_seed.values())
    client = MlflowClient(tracking_uri=stores.tracking_uri)
    runs = [client.get_run(r) for r in trial.user_attrs["mlflow_run_ids"]]
    assert trial.user_attrs["mlflow_run_id"] == runs[0].info.run_id
    assert [r.data.params["trainer.seed"] for r in runs] == ["0", "1"]
    assert [r.data.params["sweep.seed"] for r in runs] == ["0", "1"]
    pool = next((stores.workdir / "data").glob("*-gt-s0-*"))  # the training pool (seed 0), not the validation set
    n, cost = afford(trajectory_seconds(pool), 25, spec.ground_truth)
    for run in runs:  # both seeds bought the same trajectories out of the same budget, and trained as long
        assert float(run.data.params["budget.ground_truth_seconds"]) == pytest.approx(cost, abs=0.01)
        assert int(run.data.params["budget.trajectories"]) == n == int(run.data.params["data.max_trajectories"])
        # one plan for all seeds; each run re-plans in flight to the machine it meets (sweeps.pruning.ElasticPlan),
        # and records it
        assert run.data.params["budget.steps"] == runs[0].data.params["budget.steps"]
        replans = int(run.data.params["budget.replans"])
        assert ("budget.replanned_to_steps" in run.data.params) == (replans > 0)
        trained = yaml.safe_load(Path(client.download_artifacts(run.info.run_id, "config.yaml",
                                                                str(tmp_path))).read_text())
        assert trained["trainer"]["max_steps"] == int(run.data.params.get("budget.replanned_to_steps",
                                                                          run.data.params["budget.steps"]))
        assert len(trained["trainer"]["schedule_clock"]) == replans
        # the machine's mood at the measurement, and what the steps then really cost (issue: calibration)
        params, metrics = run.data.params, run.data.metrics
        assert int(params["budget.calibration_tries"]) >= 2  # HL: two phases, each measured at least once
        assert 0 < float(params["budget.calibration_utilisation"]) <= 1.5
        assert params["budget.calibration_contended"] in ("true", "false") and float(params["budget.load_average"]) >= 0
        assert metrics["timing/seconds_per_step"] > 0 and 0 < metrics["timing/cpu_utilisation"] <= 1.5
        assert metrics["timing/over_calibrated"] == pytest.approx(
            metrics["timing/seconds_per_step"] / float(params["budget.seconds_per_step"]), rel=1e-3)
    parent = study.user_attrs["mlflow_parent_run_id"]
    children = _children(stores, parent)
    assert {r.info.run_id for r in children} == {r.info.run_id for r in runs}  # nothing trained twice
    assert summary.loc[0, "mlflow_run_ids"].split() == [r.info.run_id for r in runs]
    # runs.csv: one row per seed run, read back from it
    assert files == [stores.workdir / "studies" / spec.name / "report" / "runs.csv"]
    table = pd.read_csv(files[0])
    assert list(table["mlflow_run_id"]) == [r.info.run_id for r in runs]
    assert list(table["trial"]) == [trial.number] * 2 and list(table["seed"]) == [0, 1]
    assert list(table["param.network.width"]) == [16, 16]
    assert list(table["steps"]) == [int(r.data.params.get("budget.replanned_to_steps", r.data.params["budget.steps"]))
                                    for r in runs]
    assert list(table["validation_n"]) == [spec.validation.n] * 2
    assert list(table["validation_rate"]) == pytest.approx([per_seed[s]["avoidable_collision_rate"] for s in "01"])


def test_a_reused_dataset_is_charged_its_recorded_cost(stores):
    """The wall-clock budget charges SL and HL the solver seconds the data recorded, generated now or reused."""
    from sweeps.compare import afford, plan_cell
    from sweeps.data import trajectory_seconds
    from sweeps.runner import prepare_datasets

    spec = shrink("compare-default", seeds=[0], budget={"seconds": 30})
    datasets = prepare_datasets(spec, stores.workdir, jobs=1)
    seconds = trajectory_seconds(datasets["data/a,a"])
    n, cost = afford(seconds, 30, spec.ground_truth.model_copy(update={"min_trajectories": 1}))
    assert 1 <= n <= len(seconds) and cost == pytest.approx(sum(seconds[:n]))
    raw = spec.model_dump(mode="json")
    raw["ground_truth"]["min_trajectories"] = 1
    spec = parse_spec(raw)
    hl = next(c for c in spec.cells() if c["method"] == "HL")
    first = plan_cell(spec, hl, datasets, stores.workdir)
    again = plan_cell(spec, hl, prepare_datasets(spec, stores.workdir, jobs=1), stores.workdir)  # reused now
    assert first.params["budget.ground_truth_seconds"] == again.params["budget.ground_truth_seconds"]
    assert float(first.params["budget.ground_truth_seconds"]) == pytest.approx(cost, abs=0.01)
    assert int(first.params["budget.trajectories"]) == n == first.config.data.max_trajectories
    ssl = next(c for c in spec.cells() if c["method"] == "SSL")
    assert plan_cell(spec, ssl, datasets, stores.workdir).params["budget.ground_truth_seconds"] == "0.00"


def test_a_preset_that_caps_its_trajectories_buys_and_pays_for_only_those(stores):
    """data.max_trajectories in a method's preset (or a sweep's sample) caps what a seconds budget buys: the
    cell trains on and pays for that prefix of the pool, not the most the budget affords; a cap below the
    comparison's minimum is refused naming the field."""
    from sweeps.compare import afford, ground_truth_charge, plan_cell
    from sweeps.data import trajectory_seconds
    from sweeps.runner import prepare_datasets

    raw = shrink("compare-default", seeds=[0], budget={"seconds": 30}).model_dump(mode="json")
    raw["ground_truth"]["min_trajectories"] = 1
    raw["methods"] = [m for m in raw["methods"] if m["label"] == "HL"]
    uncapped = parse_spec(raw)
    datasets = prepare_datasets(uncapped, stores.workdir, jobs=1)
    seconds = trajectory_seconds(datasets["data/a,a"])
    most, _ = afford(seconds, 30, uncapped.ground_truth)
    assert most >= 3  # the budget affords more than the cap below: the cap, not the budget, decides
    raw["methods"][0]["overrides"] = {**raw["methods"][0].get("overrides", {}), "data.max_trajectories": 2}
    capped = parse_spec(raw)
    (cell,) = capped.cells()
    plan = plan_cell(capped, cell, datasets, stores.workdir)
    assert int(plan.params["budget.trajectories"]) == 2 == plan.config.data.max_trajectories
    assert float(plan.params["budget.ground_truth_seconds"]) == pytest.approx(sum(seconds[:2]), abs=0.01)
    (cell,) = uncapped.cells()
    assert int(plan_cell(uncapped, cell, datasets, stores.workdir).params["budget.trajectories"]) == most
    strict = capped.ground_truth.model_copy(update={"min_trajectories": 3})
    with pytest.raises(ValueError, match=r"^data\.max_trajectories: 2 is below .*min_trajectories = 3"):
        ground_truth_charge(plan.config, capped.budget, strict, datasets["data/a,a"])


def test_study_plots_are_drawn_without_optunas_experimental_warning(tmp_path):
    """The parent run's plots are drawn (history and importances) and leave no warning on the console."""
    import warnings

    from sweeps.parent import _plots

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study()
    study.optimize(lambda t: t.suggest_float("x", 0.0, 1.0) ** 2, n_trials=3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        plots = _plots(study, tmp_path)
    assert sorted(p.name for p in plots) == ["history.png", "param_importances.png"]
    assert all(p.stat().st_size > 0 for p in plots)
    assert not [w for w in caught if issubclass(w.category, optuna.exceptions.ExperimentalWarning)]


def test_a_study_with_no_complete_trial_draws_no_plot_and_warns_nothing(tmp_path):
    """Every trial failed: no blank history plot, and neither Optuna's nor matplotlib's legend warning."""
    import warnings

    from sweeps.parent import _plots

    optuna.logging.set_verbosity(optuna.logging.ERROR)
    study = optuna.create_study()

    def failing(trial):
        trial.suggest_float("x", 0.0, 1.0)
        raise RuntimeError("diverged")

    study.optimize(failing, n_trials=2, catch=(RuntimeError,))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        plots = _plots(study, tmp_path)
    assert plots == [] and not list(tmp_path.glob("*.png"))
    assert not caught, [str(w.message) for w in caught]


def test_a_multi_objective_study_plots_each_objectives_importances_the_right_way_up(tmp_path):
    """One importance plot per objective, named by the spec's metric; a maximised objective's importances are
    those of making it high: there only x decides the best trials (y decides the worst ones)."""
    import warnings

    from sweeps.parent import _lower_is_better, _plots

    optuna.logging.set_verbosity(optuna.logging.ERROR)
    study = optuna.create_study(directions=["minimize", "maximize"], sampler=optuna.samplers.RandomSampler(0))
    study.set_user_attr("spec", {"objectives": [{"metric": "value_mae"}, {"metric": "score"}]})

    def objectives(trial):
        x, y = trial.suggest_float("x", 0.0, 1.0), trial.suggest_float("y", 0.0, 1.0)
        return (x - 0.5) ** 2, 10 * max(0.0, x - 0.8) + 1e-3 * y

    study.optimize(objectives, n_trials=80)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        best = optuna.importance.get_param_importances(study, target=_lower_is_better(study, 1))
        worst = optuna.importance.get_param_importances(study, target=lambda t: t.values[1])
    assert best["x"] > best["y"] and worst["y"] > worst["x"]  # the sign decides which parameter matters
    assert _lower_is_better(study, 0)(study.trials[0]) == study.trials[0].values[0]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        plots = _plots(study, tmp_path)
    assert sorted(p.name for p in plots) == ["param_importances_score.png", "param_importances_value_mae.png",
                                             "pareto_front.png"]
    assert not [str(w.message) for w in caught if "target" in str(w.message)]


def test_opening_a_postgresql_study_store_warns_nothing(postgres_url):
    """Heartbeats (how a killed worker's trial is found) are Optuna-experimental; every worker opening the
    store would print that warning about a choice the user did not make."""
    import warnings

    from sweeps.study import open_storage

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        storage = open_storage(postgres_url, grace_period=8)
    interval = storage.get_heartbeat_interval()
    storage.engine.dispose()
    assert interval == 2
    assert not [str(w.message) for w in caught if issubclass(w.category, optuna.exceptions.ExperimentalWarning)]


def test_a_comparisons_pooled_numbers_are_metrics_of_its_parent_run(tmp_path):
    """Table I's (and IV's) pooled rates per method, test set and player types land on the parent run under the
    trials' metric names, so the runs table sorts the studies by them; Table II (columns per activation) does not."""
    import pandas as pd

    from sweeps.parent import finish_parent_run

    report = tmp_path / "report"
    report.mkdir()
    pd.DataFrame([{"domain": "gt", "types": "a,a", "method": "SL", "value_mae": 0.5, "control_mae": 0.1,
                   "avoidable_count": 1, "avoidable_n": 8, "avoidable_rate": 0.125, "avoidable_lo": 0.02,
                   "avoidable_hi": 0.47, "avoidable_continuous_rate": 0.25, "collision_rate": 0.25, "runs": 2},
                  {"domain": "xp", "types": "a,na", "method": "HL (L2)", "value_mae": 0.7, "control_mae": None,
                   "avoidable_count": 0, "avoidable_n": 8, "avoidable_rate": 0.0, "avoidable_lo": 0.0,
                   "avoidable_hi": 0.32, "avoidable_continuous_rate": 0.0, "collision_rate": 0.0, "runs": 2}
                  ]).to_csv(report / "table1.csv", index=False)
    pd.DataFrame([{"domain": "gt", "method": "VH", "collision_rate": 0.5, "collision_n": 4, "runs": 1}]).to_csv(
        report / "table4.csv", index=False)
    pd.DataFrame([{"method": "SL", "activation_tanh_rate": 0.9}]).to_csv(report / "table2.csv", index=False)
    tracking_uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = MlflowClient(tracking_uri=tracking_uri)
    parent = client.create_run(client.create_experiment("nashlab", tmp_path.as_uri())).info.run_id
    finish_parent_run(tracking_uri, parent, optuna.create_study(), pd.DataFrame(), [], done=True,
                      extra=sorted(report.glob("*.csv")))
    metrics = client.get_run(parent).data.metrics
    assert metrics["SL/gt/a_a/avoidable_collision_rate"] == 0.125
    assert metrics["SL/gt/a_a/avoidable_collision_rate_hi"] == 0.47
    assert metrics["SL/gt/a_a/n_starts"] == 8 and metrics["SL/gt/a_a/runs"] == 2
    assert metrics["HL-L2/xp/a_na/avoidable_collision_rate"] == 0.0 and "HL-L2/xp/a_na/control_mae" not in metrics
    assert metrics["VH/gt/collision_rate"] == 0.5 and metrics["VH/gt/n_starts"] == 4
    assert not [k for k in metrics if "activation" in k]
    # sortable: the store orders the studies by a pooled rate
    found = client.search_runs([client.get_run(parent).info.experiment_id],
                               order_by=["metrics.`SL/gt/a_a/avoidable_collision_rate` ASC"])
    assert [r.info.run_id for r in found] == [parent]
