"""The tables a study writes beside its MLflow parent run, read back from its runs, never recomputed.

* a comparison's ``cells.csv`` (:func:`cell_spending`): one row per cell, what its budget bought (steps, the
  planned and measured seconds a step, ground truth charged, re-plans, the cap's stop) and what that gave on
  the test sets labelled ``gt`` and ``xp``, with Table I and the figures (:func:`comparison_tables`);
* a sweep's ``runs.csv`` (:func:`sweep_spending`): one row per seed run of every complete trial, its sampled
  values and its validation score (:func:`sweep_tables`).

Both share one reader of a run (:func:`run_spending`) and the columns :data:`SPENDING_COLUMNS` and
:data:`RUN_COLUMNS`; :func:`study_tables` picks the study's. What the budget fields mean:
:mod:`sweeps.compare`.
"""

from __future__ import annotations

#: what a run spent and how fast (:func:`run_spending`), the columns shared by ``cells.csv`` and ``runs.csv``
SPENDING_COLUMNS = ("steps", "seconds_per_step_planned", "seconds_per_step_run", "ground_truth_seconds",
                    "trajectories", "replans", "replanned_from_steps", "replan_slowdown", "stopped_early")
#: what a run cost end to end and where it came from, the last columns of both tables
RUN_COLUMNS = ("training_seconds_budgeted", "run_seconds", "commit", "mlflow_run_id")
#: the columns of a comparison's ``cells.csv`` (:func:`cell_spending`), in order
CELL_COLUMNS = ("method", "types", "seed", *SPENDING_COLUMNS, "gt_avoidable", "gt_n", "gt_rate", "gt_value_mae",
                "xp_avoidable", "xp_n", "xp_rate", "xp_value_mae", *RUN_COLUMNS)
#: the columns of a sweep's ``runs.csv`` (:func:`sweep_spending`) beside the trial's ``param.*`` columns
SWEEP_RUN_COLUMNS = ("trial", "seed", *SPENDING_COLUMNS, "validation_avoidable", "validation_n", "validation_rate",
                     "validation_value_mae", *RUN_COLUMNS)
#: the Nash gap of a sweep's runs on the validation set (the worse player's, :func:`sweeps.evaluate.worse_player`),
#: after ``validation_value_mae`` in ``runs.csv`` where the spec measured it (``nash_gap``)
SWEEP_NASH_GAP_COLUMNS = ("validation_nash_gap_mean", "validation_nash_gap_median", "validation_nash_gap_rel_mean",
                          "validation_nash_gap_rel_median")
_COUNTS = ("seed", "steps", "trajectories", "replans", "replanned_from_steps", "gt_avoidable", "gt_n",
           "xp_avoidable", "xp_n", "validation_avoidable", "validation_n", "trial")


def _number(text, kind=float):
    return kind(text) if text not in (None, "") else None


def run_spending(run, labels: tuple[str, ...]) -> dict:
    """What one MLflow run (a comparison cell or a sweep trial's seed) spent and gave, read back from its
    ``budget.*`` params, ``timing/*`` and ``eval/*`` metrics and tags, never recomputed: the
    :data:`SPENDING_COLUMNS` and :data:`RUN_COLUMNS`, and per evaluation record labelled one of ``labels``
    ``<label>_avoidable``, ``_n``, ``_rate`` and ``_value_mae`` (absent where the run was not evaluated on it).
    ``steps`` is the schedule the run trained (after re-plans in flight, the last one's; ``replanned_from_steps``
    the first plan's), ``seconds_per_step_planned`` the rate the plan was bought with, ``seconds_per_step_run``
    what the steps then cost, ``replan_slowdown`` the measured cost over the planned one at the last re-plan;
    ``stopped_early`` the cap's tag (``max_time at step S of N``) where it cut the schedule; ``run_seconds`` the
    MLflow run's start to end. Where the record holds a Nash gap, also ``<label>_nash_gap_<stat>``, the worse
    player's (:func:`sweeps.evaluate.worse_player`)."""
    from evaluation.metrics import count_key
    from evaluation.records import records_from_runs
    from sweeps.evaluate import worse_player

    params, metrics, tags = run.data.params, run.data.metrics, run.data.tags
    replans = _number(params.get("budget.replans", "0"), int)
    row = {"steps": _number(params.get("budget.replanned_to_steps", params.get("budget.steps")), int),
           "seconds_per_step_planned": _number(params.get("budget.seconds_per_step")),
           "seconds_per_step_run": metrics.get("timing/seconds_per_step"),
           "ground_truth_seconds": _number(params.get("budget.ground_truth_seconds")),
           "trajectories": _number(params.get("budget.trajectories"), int),
           "replans": replans,
           "replanned_from_steps": _number(params.get("budget.steps"), int) if replans else None,
           "replan_slowdown": _number(params.get("budget.replan_slowdown")),
           "stopped_early": tags.get("nashlab.stopped_early"),
           "training_seconds_budgeted": _number(params.get("budget.training_seconds")),
           "run_seconds": (run.info.end_time - run.info.start_time) / 1000 if run.info.end_time else None,
           "commit": (tags.get("mlflow.source.git.commit") or "")[:7] or None, "mlflow_run_id": run.info.run_id}
    for record in records_from_runs([run]):
        if record.label in labels:
            rate = record.rate("avoidable_collision")
            row.update({f"{record.label}_avoidable": record.metrics.get(count_key("avoidable_collision")),
                        f"{record.label}_n": record.metrics.get("n_starts"),
                        f"{record.label}_rate": rate.rate if rate else None,
                        f"{record.label}_value_mae": record.metrics.get("value_mae"),
                        **{f"{record.label}_{k}": v for k, v in worse_player(record.metrics).items()}})
    return row


def _table(rows: list[dict], columns, order: list[str]):
    import pandas as pd

    table = pd.DataFrame(rows, columns=list(columns))
    for name in _COUNTS:
        if name in table:
            table[name] = table[name].astype("Int64")  # counts stay counts where a row has none (not 25016.0)
    return table.sort_values(order, kind="stable").reset_index(drop=True)


def cell_spending(runs):
    """One row per cell run (MLflow ``Run`` objects of a comparison's complete cells): its method, types and
    seed, then what its budget bought and what that gave on the test sets labelled ``gt`` and ``xp``
    (:func:`run_spending`). Columns: :data:`CELL_COLUMNS`; rows sorted by method and seed."""
    rows = []
    for run in runs:
        tags = run.data.tags
        method, types, seed = (tags.get("nashlab.cell", "") + "||").split("|")[:3]
        rows.append({"method": method or tags.get("nashlab.method"), "types": types, "seed": _number(seed, int),
                     **run_spending(run, ("gt", "xp"))})
    return _table(rows, CELL_COLUMNS, ["method", "types", "seed"])


def sweep_spending(summary, runs: dict):
    """One row per seed run of a sweep's complete trials: the trial, its seed (``sweep.seed``), the trial's
    sampled values (the summary's ``param.*`` columns), then what the run's budget bought and what that gave
    on the validation set (:func:`run_spending`). ``summary``: :func:`sweeps.runner.trials_summary`; ``runs``:
    MLflow ``Run`` objects by run id. Columns: :data:`SWEEP_RUN_COLUMNS` with the ``param.*`` columns after
    ``seed`` and, where a run has them, :data:`SWEEP_NASH_GAP_COLUMNS` after ``validation_value_mae``; rows
    sorted by trial and seed."""
    params = [c for c in summary.columns if c.startswith("param.")]
    rows = []
    for record in summary.to_dict("records"):
        several, one = record.get("mlflow_run_ids"), record.get("mlflow_run_id")  # NaN where a trial has none
        ids = (several if isinstance(several, str) else one if isinstance(one, str) else "").split()
        for run_id in ids:
            run = runs[run_id]
            rows.append({"trial": record["trial"], "seed": _number(run.data.params.get("sweep.seed"), int),
                         **{c: record[c] for c in params}, **run_spending(run, ("validation",))})
    gaps = [c for c in SWEEP_NASH_GAP_COLUMNS if any(row.get(c) is not None for row in rows)]
    split = SWEEP_RUN_COLUMNS.index("validation_value_mae") + 1
    columns = [*SWEEP_RUN_COLUMNS[:2], *params, *SWEEP_RUN_COLUMNS[2:split], *gaps, *SWEEP_RUN_COLUMNS[split:]]
    return _table(rows, columns, ["trial", "seed"])


def _complete_runs(summary) -> tuple[object, list[str]]:
    complete = summary[summary["state"] == "COMPLETE"] if not summary.empty else summary
    ids = []
    for column in ("mlflow_run_ids", "mlflow_run_id"):
        for value in complete.get(column, []):
            if isinstance(value, str):
                ids += [i for i in value.split() if i not in ids]
    return complete, ids


def comparison_tables(stores, spec, summary) -> list:
    """Table I (and the figures) of the comparison's complete cells, and ``cells.csv`` (what each cell spent,
    :func:`cell_spending`), under WORKDIR/studies/NAME/report/."""
    from mlflow.tracking import MlflowClient

    from evaluation.report import ReportSettings, build_report
    from games.pmp.dataset import atomic_write_bytes

    _, runs = _complete_runs(summary)
    if not runs:
        return []
    out = stores.workdir / "studies" / spec.name / "report"
    result = build_report(stores.tracking_uri, out, ReportSettings(runs=tuple(runs), belief=False,
                                                                  log_to_mlflow=False, every_activation=True))
    client = MlflowClient(tracking_uri=stores.tracking_uri)
    cells = out / "cells.csv"
    atomic_write_bytes(cells, cell_spending([client.get_run(r) for r in runs]).to_csv(index=False).encode())
    return [*result["files"], cells]


def sweep_tables(stores, spec, summary) -> list:
    """``runs.csv`` of a sweep's complete trials (one row per seed run, :func:`sweep_spending`) under
    WORKDIR/studies/NAME/report/; nothing while no trial is complete."""
    from mlflow.tracking import MlflowClient

    from games.pmp.dataset import atomic_write_bytes

    complete, ids = _complete_runs(summary)
    if not ids:
        return []
    client = MlflowClient(tracking_uri=stores.tracking_uri)
    out = stores.workdir / "studies" / spec.name / "report"
    out.mkdir(parents=True, exist_ok=True)
    path = out / "runs.csv"
    table = sweep_spending(complete, {i: client.get_run(i) for i in ids})
    atomic_write_bytes(path, table.to_csv(index=False).encode())
    return [path]


def study_tables(stores, spec, summary) -> list:
    """What a finished (or interrupted) study writes beside its MLflow parent run: a comparison's tables
    (:func:`comparison_tables`), a sweep's runs (:func:`sweep_tables`)."""
    return (comparison_tables if spec.kind == "comparison" else sweep_tables)(stores, spec, summary)
