"""``cells.csv`` and ``runs.csv``: what each comparison cell and each sweep run spent, read back from its real
MLflow run (sqlite store)."""

from __future__ import annotations

import time

import pytest
from mlflow.entities import Metric, Param, RunTag
from mlflow.tracking import MlflowClient

from sweeps.tables import CELL_COLUMNS, cell_spending


def _run(client, experiment, cell, params, metrics, tags=()):
    run = client.create_run(experiment, tags={"nashlab.cell": cell, "mlflow.source.git.commit": "abcdef0123"})
    now = int(time.time() * 1000)
    client.log_batch(run.info.run_id, metrics=[Metric(k, v, now, 0) for k, v in metrics.items()],
                     params=[Param(k, v) for k, v in params.items()],
                     tags=[RunTag(k, v) for k, v in dict(tags).items()])
    client.set_terminated(run.info.run_id, end_time=run.info.start_time + 12_500)
    return client.get_run(run.info.run_id)


def test_each_cells_budget_and_results_are_read_back_from_its_run(tmp_path):
    client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")
    experiment = client.create_experiment("cells")
    hl = _run(client, experiment, "HL|a,a|1",
              {"budget.steps": "14964", "budget.seconds_per_step": "0.018100", "budget.ground_truth_seconds": "46.08",
               "budget.trajectories": "1000", "budget.replans": "2", "budget.replanned_to_steps": "21564",
               "budget.replan_slowdown": "0.675", "budget.replan_history": "800: 14964->19000 (0.80x); "
               "1600: 19000->21564 (0.68x)", "budget.training_seconds": "380.12"},
              {"timing/seconds_per_step": 0.0172, "eval/gt/avoidable_collisions": 3, "eval/gt/n_starts": 600,
               "eval/gt/value_mae": 1.25, "eval/xp/avoidable_collisions": 1, "eval/xp/n_starts": 500,
               "eval/xp/value_mae": 9.5},
              {"eval/gt/label": "gt", "eval/xp/label": "xp",
               "nashlab.stopped_early": "max_time at step 20000 of 21564"})
    ssl = _run(client, experiment, "SSL|a,a|0",  # no ground truth, no re-plan, evaluated on X_GT only
               {"budget.steps": "17772", "budget.seconds_per_step": "0.022600", "budget.ground_truth_seconds": "0.00",
                "budget.trajectories": "0", "budget.training_seconds": "446.00"},
               {"timing/seconds_per_step": 0.0204, "eval/gt/avoidable_collisions": 493, "eval/gt/n_starts": 600,
                "eval/gt/value_mae": 5.7}, {"eval/gt/label": "gt"})
    table = cell_spending([ssl, hl])
    assert tuple(table.columns) == CELL_COLUMNS
    assert list(table["method"]) == ["HL", "SSL"]  # sorted by method, then types and seed
    first, second = table.iloc[0], table.iloc[1]
    assert (first["types"], first["seed"], first["steps"], first["trajectories"]) == ("a,a", 1, 21564, 1000)
    assert first["seconds_per_step_planned"] == pytest.approx(0.0181)
    assert first["seconds_per_step_run"] == pytest.approx(0.0172)
    # the steps the run trained (the last re-plan's), the first plan's beside them
    assert (first["replans"], first["replanned_from_steps"]) == (2, 14964)
    assert first["replan_slowdown"] == pytest.approx(0.675)
    assert first["stopped_early"] == "max_time at step 20000 of 21564"
    assert (first["gt_avoidable"], first["gt_n"], first["xp_avoidable"], first["xp_n"]) == (3, 600, 1, 500)
    assert first["gt_rate"] == pytest.approx(0.005) and first["xp_value_mae"] == pytest.approx(9.5)
    assert first["run_seconds"] == pytest.approx(12.5) and first["commit"] == "abcdef0"
    assert first["mlflow_run_id"] == hl.info.run_id
    assert (second["replans"], second["ground_truth_seconds"], second["gt_avoidable"]) == (0, 0.0, 493)
    assert second["gt_rate"] == pytest.approx(493 / 600)
    for name in ("replanned_from_steps", "stopped_early", "xp_avoidable", "xp_rate"):
        assert table.isna().loc[1, name], name  # absent, not zero


def test_a_sweeps_runs_are_one_row_per_seed_with_the_trials_values_and_its_validation(tmp_path):
    """``runs.csv``: a sweep trial of two seeds is two rows carrying the trial's sampled values, a trial of one
    seed (no ``mlflow_run_ids``) one row; an incomplete trial is no row."""
    import pandas as pd

    from sweeps.tables import SWEEP_RUN_COLUMNS, sweep_spending

    client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")
    experiment = client.create_experiment("sweep")

    def seed_run(seed, steps, avoidable, planned, stopped=None):
        tags = {"eval/validation/label": "validation", **({"nashlab.stopped_early": stopped} if stopped else {})}
        return _run(client, experiment, "", {"sweep.seed": str(seed), "budget.steps": str(steps),
                                             "budget.seconds_per_step": planned, "budget.training_seconds": "446.00"},
                    {"timing/seconds_per_step": 0.03, "eval/validation/avoidable_collisions": avoidable,
                     "eval/validation/n_starts": 200, "eval/validation/value_mae": 2.0 + seed}, tags)

    a0, a1 = seed_run(0, 9000, 2, "0.031000"), seed_run(1, 9000, 7, "0.031000", "max_time at step 8500 of 9000")
    b0 = seed_run(0, 14000, 0, "0.020000")
    summary = pd.DataFrame([
        {"trial": 1, "state": "COMPLETE", "param.data.collocation_points": 256, "mlflow_run_id": b0.info.run_id},
        {"trial": 0, "state": "COMPLETE", "param.data.collocation_points": 1024, "mlflow_run_id": a0.info.run_id,
         "mlflow_run_ids": f"{a0.info.run_id} {a1.info.run_id}"}])
    runs = {r.info.run_id: r for r in (a0, a1, b0)}
    table = sweep_spending(summary, runs)
    assert list(table.columns) == [*SWEEP_RUN_COLUMNS[:2], "param.data.collocation_points", *SWEEP_RUN_COLUMNS[2:]]
    assert list(table["trial"]) == [0, 0, 1] and list(table["seed"]) == [0, 1, 0]  # sorted by trial, then seed
    assert list(table["mlflow_run_id"]) == [a0.info.run_id, a1.info.run_id, b0.info.run_id]
    assert list(table["param.data.collocation_points"]) == [1024, 1024, 256]
    assert list(table["steps"]) == [9000, 9000, 14000]
    assert list(table["validation_avoidable"]) == [2, 7, 0] and list(table["validation_n"]) == [200] * 3
    assert list(table["validation_rate"]) == pytest.approx([0.01, 0.035, 0.0])
    assert list(table["validation_value_mae"]) == pytest.approx([2.0, 3.0, 2.0])
    assert table.loc[1, "stopped_early"] == "max_time at step 8500 of 9000" and table.isna().loc[0, "stopped_early"]
    assert "gt_rate" not in table  # a sweep scores on its validation set only
