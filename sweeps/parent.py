"""The MLflow parent run of a study or comparison: one per study, holding the spec and, when the study has
run, its summary table, Optuna's trial history and the parameter-importance and Pareto plots.

Each trial is a child run (tag ``mlflow.parentRunId``), so the MLflow UI nests the trials under their
study and compares them on params and metrics as it compares any runs.
"""

from __future__ import annotations

import json
import logging
import re
import tempfile
import time
import warnings
from pathlib import Path

log = logging.getLogger(__name__)

PARENT_ATTR = "mlflow_parent_run_id"

#: a comparison table's pooled columns (the ``numbers`` CSV of Table I, IV or a game's own table) and the name
#: each is logged under on the parent run, the name the trials' ``eval/<test set>/...`` metrics carry
POOLED = {"avoidable_rate": "avoidable_collision_rate", "avoidable_lo": "avoidable_collision_rate_lo",
          "avoidable_hi": "avoidable_collision_rate_hi",
          "avoidable_continuous_rate": "avoidable_collision_continuous_rate",
          "collision_rate": "collision_rate", "collision_lo": "collision_rate_lo", "collision_hi": "collision_rate_hi",
          "avoidable_n": "n_starts", "collision_n": "n_starts", "value_mae": "value_mae", "control_mae": "control_mae",
          "runs": "runs"}
#: the tables pooled per method (Table II's columns are activations, not methods)
POOLED_TABLES = re.compile(r"^(table1|table4|table_\w+)\.csv$")


def ensure_parent_run(tracking_uri: str, experiment: str, study, spec, workdir: Path) -> str:
    """The study's parent run id, created on first use and recorded in the study's user attributes; the
    experiment, when this makes it, keeps its artifacts as a training run's would (in ``workdir`` for an
    embedded store)."""
    from mlflow.entities import Param
    from mlflow.tracking import MlflowClient

    from configs.tracking_store import open_tracking_store, owner_tags
    from configs.workdir import experiment_artifact_location
    from sweeps.study import spec_record

    open_tracking_store(tracking_uri)  # checks a server answers, creates an embedded schema once, reaps dead runs
    client = MlflowClient(tracking_uri=tracking_uri)
    run_id = study.user_attrs.get(PARENT_ATTR)
    if run_id:
        client.update_run(run_id, status="RUNNING")
        for key, value in owner_tags().items():
            client.set_tag(run_id, key, value)
        return run_id
    found = client.get_experiment_by_name(experiment)
    experiment_id = found.experiment_id if found else client.create_experiment(
        experiment, artifact_location=experiment_artifact_location(tracking_uri, workdir))
    run = client.create_run(experiment_id, run_name=spec.name, tags={
        "nashlab.role": "study", "nashlab.study": spec.name, "nashlab.kind": spec.kind,
        **owner_tags(),
        "mlflow.note.content": spec.description or f"nashlab {spec.kind} {spec.name}"})
    client.log_dict(run.info.run_id, spec_record(spec), "spec.json")
    params = {"spec.kind": spec.kind, "spec.name": spec.name,
              **({"spec.base": spec.base, "spec.trials": spec.trials} if spec.kind == "sweep" else
                 {"spec.game": spec.game, "spec.cells": len(spec.cells())}),
              **{f"spec.budget.{spec.budget.mode}": getattr(spec.budget, spec.budget.mode)}}
    client.log_batch(run.info.run_id, params=[Param(k, str(v)) for k, v in params.items()])
    study.set_user_attr(PARENT_ATTR, run.info.run_id)
    return run.info.run_id


def _objective_names(study) -> list[str]:
    """The study's objectives as the spec names them (``value_mae``, ...); ``objective_K`` where it names none."""
    named = [o.get("metric") for o in study.user_attrs.get("spec", {}).get("objectives") or []]
    if len(named) == len(study.directions) and all(named):
        return named
    return [f"objective_{k}" for k in range(len(study.directions))]


def _lower_is_better(study, k: int):
    """Objective ``k`` of a trial, negated where the study maximises it: importance evaluators with a target
    rank the parameters that make the target low."""
    from optuna.study import StudyDirection

    sign = -1.0 if study.directions[k] == StudyDirection.MAXIMIZE else 1.0
    return lambda trial: sign * trial.values[k]


def _plots(study, out: Path) -> list[Path]:
    """Optuna's history, parameter-importance and Pareto-front plots as PNG files (those that apply)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna.visualization.matplotlib as ovm
    from optuna.exceptions import ExperimentalWarning
    from optuna.trial import TrialState

    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    plots = []
    multi = len(study.directions) > 1
    if not complete:  # an empty history (every trial failed or pruned) is a blank plot and two warnings
        log.info("study %s: no plots (no trial completed)", study.study_name)
        return plots
    jobs = [("pareto_front.png", lambda: ovm.plot_pareto_front(study))] if multi else \
        [("history.png", lambda: ovm.plot_optimization_history(study))]
    if len(complete) >= 2 and any(t.params for t in complete):
        if multi:  # one plot per objective, from the spec's metric names
            jobs += [(f"param_importances_{name}.png", lambda k=k, name=name: ovm.plot_param_importances(
                study, target=_lower_is_better(study, k), target_name=name))
                for k, name in enumerate(_objective_names(study))]
        else:  # Optuna reads the study's direction itself
            jobs.append(("param_importances.png", lambda: ovm.plot_param_importances(study)))
    for name, draw in jobs:
        try:
            with warnings.catch_warnings():
                # Optuna marks its matplotlib plots experimental; the warning (printed with our source line at
                # the end of every study) says nothing a user can act on.
                warnings.simplefilter("ignore", ExperimentalWarning)
                # with a target, PED-ANOVA ranks the parameters that make it low, and says so: ours are signed so
                warnings.filterwarnings("ignore", message=".*importances of params to achieve low `target`")
                axes = draw()
        except (ValueError, RuntimeError, ZeroDivisionError) as exc:  # too few distinct trials for this plot
            log.info("study %s: no %s (%s)", study.study_name, name, exc)
            continue
        figure = axes.figure if hasattr(axes, "figure") else axes.flat[0].figure
        figure.savefig(out / name, dpi=120, bbox_inches="tight")
        plt.close(figure)
        plots.append(out / name)
    return plots


def _metric_part(text) -> str:
    """A table cell as part of an MLflow metric name (letters, digits and ``_-.`` only): ``a,a`` -> ``a_a``,
    ``HL (L2)`` -> ``HL-L2``."""
    return re.sub(r"[^\w.\-]", "_", str(text).replace(" (", "-").replace(")", ""))


def pooled_metrics(files) -> dict[str, float]:
    """The pooled numbers of a comparison's tables among ``files``, one metric per method, test set and player
    types: ``SL/gt/a_a/avoidable_collision_rate`` (Table I), ``SL/gt/collision_rate`` (Table IV, no types)."""
    import pandas as pd

    metrics: dict[str, float] = {}
    for path in files:
        if not POOLED_TABLES.match(Path(path).name):
            continue
        frame = pd.read_csv(path, dtype={"method": str, "domain": str, "types": str})
        if not {"method", "domain"} <= set(frame.columns):
            continue
        for row in frame.to_dict("records"):
            prefix = "/".join(_metric_part(row[k]) for k in ("method", "domain", "types") if k in row)
            for column, name in POOLED.items():
                value = row.get(column)
                if value is not None and not pd.isna(value):
                    metrics.setdefault(f"{prefix}/{name}", float(value))
    return metrics


def finish_parent_run(tracking_uri: str, run_id: str, study, summary, tabulated: list[str], done: bool,
                      extra: list[Path] = ()) -> None:
    """Log the summary table, trial history and plots to the parent run, and a comparison's pooled numbers as its
    metrics (:func:`pooled_metrics`: the runs table sorts studies by them); FINISHED once every trial is done."""
    from mlflow.entities import Metric
    from mlflow.tracking import MlflowClient

    from configs.tracking_store import RUNS_TAG

    client = MlflowClient(tracking_uri=tracking_uri)
    with tempfile.TemporaryDirectory() as scratch:
        out = Path(scratch)
        summary.to_csv(out / "summary.csv", index=False)
        study.trials_dataframe().to_csv(out / "optuna_trials.csv", index=False)
        (out / "runs.json").write_text(json.dumps(tabulated))
        for path in [out / "summary.csv", out / "optuna_trials.csv", out / "runs.json", *_plots(study, out), *extra]:
            client.log_artifact(run_id, str(path))
    now = int(time.time() * 1000)
    metrics = [Metric(k, v, now, 0) for k, v in sorted(pooled_metrics(extra).items())]
    for i in range(0, len(metrics), 1000):  # MLflow takes 1000 metrics a batch
        client.log_batch(run_id, metrics=metrics[i:i + 1000])
    runs = json.dumps(tabulated)  # a tag holds 8000 characters at most: the full list is the runs.json artifact
    client.set_tag(run_id, RUNS_TAG, runs if len(runs) <= 8000 else "see the runs.json artifact")
    if done:
        client.set_terminated(run_id, "FINISHED")
