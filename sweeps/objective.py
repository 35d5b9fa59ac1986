"""One trial: build its config, train it as an MLflow child run, evaluate it, return the objective(s).

A sweep trial samples the search space (:mod:`sweeps.space`) and is scored on the spec's validation set;
a comparison trial takes its cell from the trial's ``slot`` (enqueued by the launcher), spends the budget
as :mod:`sweeps.compare` plans, and is evaluated on every test set. A trial that finds no work (every
cell taken, or the sweep's trial count reached by others) is marked ``surplus``, pruned and left out of
every count and table.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import optuna
from optuna.trial import TrialState

from configs.sweep_spec import OBJECTIVE_METRICS, ComparisonSpec, SweepSpec
from configs.tracking_store import owner_tags

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrialContext:
    """Where a worker's trials read and write."""

    workdir: Path
    tracking_uri: str
    experiment: str
    datasets: dict[str, str]
    parent_run_id: str
    device: str = "cpu"
    patience: float = 600.0  # seconds a trial's storage writes wait out a storage outage


def _record(trial, key: str, value, ctx: TrialContext) -> None:
    """A trial attribute written through a storage outage (the training goes on; see sweeps.study.durable)."""
    from sweeps.study import durable

    durable(lambda: trial.set_user_attr(key, value), f"recording {key} of trial {trial.number}", ctx.patience)


def _surplus(trial, why: str):
    trial.set_user_attr("surplus", True)
    return optuna.TrialPruned(why)


def _sweep_has_room(trial, spec: SweepSpec) -> bool:
    taken = 0
    for other in trial.study.get_trials(deepcopy=False):
        if other.number == trial.number or other.user_attrs.get("surplus"):
            continue
        if other.state in (TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING):
            taken += 1
    return taken < spec.trials


def _tests_of(spec, cell: dict | None, datasets: dict[str, str]) -> list[tuple[str, str, object]]:
    """``(label, directory, its DatasetSpec)`` of every set the trial is scored on."""
    if isinstance(spec, SweepSpec):
        return [("validation", datasets["validation"], spec.validation)]
    types = cell["types"] or "-"
    return [(t.label or t.domain, datasets[f"tests/{types}/{t.label or t.domain}"], t) for t in spec.tests]


def _objectives(spec, results: dict[str, dict]) -> list[float]:
    if isinstance(spec, ComparisonSpec):
        first = next(iter(results.values()))
        return [first["avoidable_collision_rate"]]
    metrics = results["validation"]
    values = [float(metrics.get(o.metric, math.nan)) for o in spec.objectives]
    bad = [o.metric for o, v in zip(spec.objectives, values) if not math.isfinite(v)]
    if bad:
        raise RuntimeError(f"objective {bad[0]} is not finite (the validation set may lack ground truth)")
    return values


#: what a study's child runs carry under plain names (``gt/avoidable_collision_rate``), beside the evaluation's
#: own ``eval/<label>-<test hash>/...``, so the MLflow UI compares the trials without knowing the hash
PLAIN_METRICS = OBJECTIVE_METRICS


def _log_plain_metrics(tracking_uri: str, run_id: str, results: dict[str, dict]) -> None:
    from mlflow.entities import Metric
    from mlflow.tracking import MlflowClient

    now = int(time.time() * 1000)
    metrics = [Metric(f"{label}/{name}", float(values[name]), now, 0) for label, values in results.items()
               for name in PLAIN_METRICS if name in values and math.isfinite(values[name])]
    if metrics:
        MlflowClient(tracking_uri=tracking_uri).log_batch(run_id, metrics=metrics)


def _step_timer(plan):
    """A timer of the run's own steps under a wall-clock budget (None otherwise): what the steps really cost
    beside what the budget's measurement planned on."""
    if plan.max_time is None:
        return None
    from sweeps.pruning import StepTimer

    return StepTimer(warmup=5)


def _log_spending(tracking_uri: str, run_id: str, timer, plan, elastic=None) -> None:
    """What the run's steps really cost, as metrics (``timing/seconds_per_step`` over the steps this process
    trained, ``timing/cpu_utilisation``: CPU / wall / thread, and ``timing/over_calibrated``, the ratio to
    ``budget.seconds_per_step``), and the re-plans made in flight (``elastic``: :meth:`~sweeps.pruning.ElasticPlan.
    record`) as ``budget.*`` params beside the plan's."""
    from mlflow.entities import Metric, Param
    from mlflow.tracking import MlflowClient

    now, values = int(time.time() * 1000), {}
    if timer.seconds_per_step:
        values["timing/seconds_per_step"] = timer.seconds_per_step
        if timer.utilisation is not None:
            values["timing/cpu_utilisation"] = timer.utilisation
        planned = float(plan.params.get("budget.seconds_per_step", "nan"))
        if math.isfinite(planned) and planned > 0:
            values["timing/over_calibrated"] = timer.seconds_per_step / planned
    params = [Param(k, v) for k, v in (elastic.record() if elastic is not None else {}).items()]
    MlflowClient(tracking_uri=tracking_uri).log_batch(run_id, metrics=[Metric(k, v, now, 0) for k, v in values.items()],
                                                      params=params)


def _aggregate(spec: SweepSpec, per_seed: list[dict[str, dict]]) -> dict[str, dict]:
    """The validation metrics of several seeds' runs as one: each metric per ``spec.seed_aggregate``, "worst"
    by the direction of the objective that names it (every metric is an error or a rate: lower is better)."""
    directions = {o.metric: o.direction for o in spec.objectives}
    out = {}
    for key in per_seed[0]["validation"]:
        values = [float(r["validation"][key]) for r in per_seed if isinstance(r["validation"].get(key), (int, float))]
        if len(values) != len(per_seed):
            continue
        if spec.seed_aggregate == "mean":
            out[key] = sum(values) / len(values)
        else:
            out[key] = min(values) if directions.get(key) == "maximize" else max(values)
    return {"validation": out}


def _sweep_plan(trial, spec: SweepSpec, ctx: TrialContext):
    """A sweep trial's sampled config spent on the budget, ground truth charged as a comparison's cells are."""
    from sweeps.compare import ground_truth_charge, spend
    from sweeps.space import suggest, trial_config

    values = suggest(trial, spec)
    data = {"dataset": ctx.datasets.get("data"), "validation_dataset": ctx.datasets["validation"]}
    config = trial_config(spec, values, None, **data)
    n, charged = ground_truth_charge(config, spec.budget, spec.ground_truth, data["dataset"])
    if n is not None:
        config = trial_config(spec, values, None, **data, max_trajectories=n)
    return spend(config, spec.budget, ctx.workdir, charged, n)


def _with_seed(config, seed: int | None):
    if seed is None:
        return config
    return config.model_copy(update={"trainer": config.trainer.model_copy(update={"seed": seed})})


def run_trial(trial: optuna.Trial, spec: SweepSpec | ComparisonSpec, ctx: TrialContext):
    """The Optuna objective of every nashlab trial: a comparison cell, or a sweep trial's one training per seed
    (``spec.seeds``; each an MLflow child run; one plan for all, the budget measured once, and under a wall-clock
    budget each run re-makes it in flight to the machine it meets: :func:`sweeps.compare.elastic_plan`)."""
    from sweeps.compare import elastic_plan
    from sweeps.evaluate import evaluate_run
    from training.fit import Tracking, fit

    _record(trial, "owner", owner_tags(), ctx)
    cell = trial.user_attrs.get("cell")
    tags = {"mlflow.parentRunId": ctx.parent_run_id, "nashlab.study": spec.name, "nashlab.trial": str(trial.number)}
    callbacks = []
    seeds: list[int | None] = [None]
    if isinstance(spec, ComparisonSpec):
        from sweeps.compare import plan_cell

        if cell is None:
            raise _surplus(trial, "every cell of the comparison is taken")
        plan = plan_cell(spec, cell, ctx.datasets, ctx.workdir)
        tags["nashlab.cell"] = cell["slot"]
        run_names = [f"{cell['method']}-{cell['types'] or 'all'}-s{cell['seed']}"]  # nested under the study's run
    else:
        from sweeps.pruning import OptunaPruning

        if not _sweep_has_room(trial, spec):
            raise _surplus(trial, f"the sweep's {spec.trials} trials are taken")
        plan = _sweep_plan(trial, spec, ctx)
        seeds = list(spec.seeds or [None])
        run_names = [f"trial-{trial.number}" + ("" if seed is None else f"-s{seed}") for seed in seeds]
        if spec.pruner.name != "none":  # one seed only (the spec refuses a pruner with several)
            callbacks.append(OptunaPruning(trial, spec.pruner.metric, spec.pruner.warmup_reports))
    per_seed, run_ids, steps = [], [], []
    for seed, run_name in zip(seeds, run_names):
        first = not run_ids

        params = plan.params if seed is None else {**plan.params, "sweep.seed": str(seed)}
        tracking = Tracking(uri=ctx.tracking_uri, experiment=ctx.experiment, run_name=run_name, tags=tags,
                            params=params, on_run=lambda run_id, first=first: _record(trial, "mlflow_run_id", run_id,
                                                                                       ctx) if first else None)
        timer, elastic = _step_timer(plan), elastic_plan(plan)
        result = fit(_with_seed(plan.config, seed), ctx.workdir, tracking=tracking, max_time=plan.max_time,
                     progress=False, callbacks=callbacks + [c for c in (timer, elastic) if c])
        if timer is not None and result.run_id:
            _log_spending(ctx.tracking_uri, result.run_id, timer, plan, elastic)
        results, nash_gap = {}, spec.nash_gap if isinstance(spec, SweepSpec) else None
        for label, path, test in _tests_of(spec, cell, ctx.datasets):
            results[label] = evaluate_run(result.run_id, Path(path), label=label, tracking_uri=ctx.tracking_uri,
                                          workdir=ctx.workdir, device=ctx.device, collision_free=test.collision_free,
                                          limit=test.limit, nash_gap=nash_gap)
        _log_plain_metrics(ctx.tracking_uri, result.run_id, results)
        per_seed.append(results)
        run_ids.append(result.run_id)
        steps.append(result.steps)
    if len(seeds) > 1:
        _record(trial, "seed_results", {str(seed): r["validation"] for seed, r in zip(seeds, per_seed)}, ctx)
        _record(trial, "mlflow_run_ids", run_ids, ctx)
        results = _aggregate(spec, per_seed)
    else:
        results = per_seed[0]
    _record(trial, "results", results, ctx)
    _record(trial, "steps", steps[0], ctx)
    values = _objectives(spec, results)
    return values[0] if len(values) == 1 else tuple(values)
