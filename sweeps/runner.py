"""Launching a study and working on it: ``nashlab sweep``/``compare`` and ``nashlab worker``.

:func:`launch` is what the commands do in one process: open (or resume) the study, fail trials whose
worker died, generate or find the ground truth, create the MLflow parent run, enqueue the comparison's
missing cells, start ``workers`` local worker processes (:mod:`sweeps.worker`) and report progress until
they are done, then write the summary. Workers on other machines run the same loop through
``nashlab worker`` against the same storage and tracking server.

Local workers die with the launcher (``PR_SET_PDEATHSIG``), so ``kill -9`` of the command leaves no
orphans; rerunning it resumes the same study: finished trials never rerun, the dead ones' cells run again.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import optuna
import pandas as pd
from optuna.trial import TrialState

from configs.sweep_spec import ComparisonSpec, SweepSpec
from sweeps import study as st

log = logging.getLogger(__name__)

DATASETS_ATTR = "datasets"
#: a study user attribute (set by ``POST .../cancel``): workers take no further trial of a study that has it
CANCELLED_ATTR = "cancelled"


@dataclass(frozen=True)
class Stores:
    workdir: Path
    storage_url: str
    tracking_uri: str
    experiment: str = "nashlab"
    grace_period: int = st.GRACE_PERIOD  # seconds without a heartbeat before a trial is stale (RDB stores)


# ------------------------------------------------------------------------------------ data
def prepare_datasets(spec, workdir: Path, jobs: int) -> dict[str, str]:
    """Generate (or find) every ground-truth set the spec names; ``{role: directory}``."""
    from sweeps.data import ensure_dataset

    if isinstance(spec, SweepSpec):
        from configs.loader import read_preset

        game = read_preset(spec.base)["game"]["name"]
        out = {"validation": ensure_dataset(workdir, game, spec.types, spec.validation, jobs)}
        if spec.data is not None:
            out["data"] = ensure_dataset(workdir, game, spec.types, spec.data, jobs)
        return {k: str(v) for k, v in out.items()}
    out = {}
    for types in spec.types or [""]:
        key = types or "-"
        out[f"data/{key}"] = ensure_dataset(workdir, spec.game, types or None, spec.data, jobs)
        if spec.validation is not None:
            out[f"validation/{key}"] = ensure_dataset(workdir, spec.game, types or None, spec.validation, jobs)
        for test in spec.tests:
            out[f"tests/{key}/{test.label or test.domain}"] = ensure_dataset(workdir, spec.game, types or None, test,
                                                                            jobs)
    return {k: str(v) for k, v in out.items()}


# ------------------------------------------------------------------------------------ progress
def progress(study: optuna.Study, spec, now: float | None = None) -> str:
    """``done / running / pruned / failed``, the best value so far and an ETA (:func:`eta_seconds`)."""
    c = st.counts(study)
    total = len(spec.cells()) if isinstance(spec, ComparisonSpec) else spec.trials
    line = (f"{spec.kind} {spec.name}: {c['complete']}/{total} complete, {c['running']} running, "
            f"{c['pruned']} pruned, {c['failed']} failed")
    if isinstance(spec, SweepSpec) and c["complete"]:
        if len(study.directions) == 1:
            line += f"; best {study.best_value:.4g} (trial {study.best_trial.number})"
        else:
            line += f"; Pareto front {len(study.best_trials)} trials"
    eta = eta_seconds(study, spec, now)
    if eta is not None:
        seconds, untimed = eta
        line += f"; ETA {seconds / 60:.0f} min"
        if untimed:
            line += f" ({', '.join(untimed)} not yet timed: counted at the others' mean)"
    return line


def eta_seconds(study: optuna.Study, spec, now: float | None = None) -> tuple[float, list[str]] | None:
    """Seconds until the last trial ends and the methods whose cost is a guess; None before a trial has
    finished (nothing to go by) and once all have.

    Each unfinished trial is taken to last as long as the finished ones did on average (for a comparison, the
    finished cells of its own method, since a spec mixes 12 000- and 120 000-step schedules; a method with
    none yet, named in the second item, at the mean of all), less what a running one has run already; that
    work is shared by the trials running now (the workers at work). The elapsed time divided by the trials
    finished, as this was before, counts cells run side by side as if run one after another."""
    now = time.time() if now is None else now
    trials = [t for t in study.get_trials(deepcopy=False) if not t.user_attrs.get("surplus")]
    finished = [t for t in trials if t.state in (TrialState.COMPLETE, TrialState.PRUNED)
                and t.datetime_start is not None and t.datetime_complete is not None]
    if not finished:
        return None
    comparison = isinstance(spec, ComparisonSpec)

    def method(t):
        return t.user_attrs.get("cell", {}).get("method") if comparison else None

    seconds: dict = {}
    for t in finished:
        seconds.setdefault(method(t), []).append((t.datetime_complete - t.datetime_start).total_seconds())
    overall = float(np.mean([x for xs in seconds.values() for x in xs]))

    def mean(label) -> float:
        return float(np.mean(seconds[label])) if label in seconds else overall

    running = [t for t in trials if t.state == TrialState.RUNNING and t.datetime_start is not None]
    work = sum(max(0.0, mean(method(t)) - (now - t.datetime_start.timestamp())) for t in running)
    if comparison:
        ended = {t.user_attrs.get("slot") for t in finished}
        under_way = ended | {t.user_attrs.get("slot") for t in running}
        cells = spec.cells()
        work += sum(mean(c["method"]) for c in cells if c["slot"] not in under_way)
        left = [c["method"] for c in cells if c["slot"] not in ended]
    else:
        left = [None] * max(0, spec.trials - len(finished))
        work += mean(None) * max(0, len(left) - len(running))
    if not left:
        return None
    untimed = sorted({label for label in left if label is not None and label not in seconds})
    return work / max(1, len(running)), untimed


def remaining(study: optuna.Study, spec) -> int:
    c = st.counts(study)
    if isinstance(spec, ComparisonSpec):
        return c["waiting"] + c["running"]
    return max(0, spec.trials - c["complete"] - c["pruned"])


# ------------------------------------------------------------------------------------ workers
def die_with_parent() -> None:
    """``preexec_fn`` of a child process that must not outlive this one (Linux: PR_SET_PDEATHSIG)."""
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def worker_command(stores: Stores, study_name: str, threads: int | None, device: str | None = None) -> list[str]:
    level = logging.getLevelName(logging.getLogger().getEffectiveLevel())  # the launcher's --log-level
    cmd = [sys.executable, "-m", "service.cli", "--log-level", level, "worker", "--storage", stores.storage_url,
           "--study", study_name, "--workdir", str(stores.workdir), "--tracking-uri", stores.tracking_uri,
           "--experiment", stores.experiment, "--grace-period", str(stores.grace_period)]
    return cmd + (["--threads", str(threads)] if threads else []) + (["--device", device] if device else [])


# ------------------------------------------------------------------------------------ launch
def launch(spec, stores: Stores, *, workers: int = 1, threads: int | None = None, report=None,
           poll_seconds: float = 10.0, tabulate=None, device: str | None = None,
           seeds_field: str | None = None) -> tuple[pd.DataFrame, bool, list[Path]]:
    """Run (or resume) ``spec`` to the end with ``workers`` local processes; ``(summary, done, files)``, the
    files being what ``tabulate(summary)`` wrote (logged to the parent run with the summary); ``done``: every
    trial finished and every local worker exited 0 (a worker that failed fails the command, its trials' work
    kept); ``threads`` and ``device`` are the local workers' ``--threads`` and ``--device``; ``seeds_field``: a
    comparison may resume with more seeds than its study began with (:func:`sweeps.study.open_study`). ``workers=0``
    launches it only (data, parent run, cells), for ``nashlab worker`` processes elsewhere; run again with 0
    once they are done, it writes the summary and the table."""
    from sweeps.parent import ensure_parent_run, finish_parent_run

    report = report or log.info
    storage = st.open_storage(stores.storage_url, stores.grace_period)
    study = st.open_study(spec, storage, seeds_field)
    st.reap(study, storage, stores.tracking_uri)
    if isinstance(spec, SweepSpec):
        from sweeps.space import check_space

        check_space(spec)
        for values in spec.first_trials:  # once: a relaunch finds them (waiting, run or failed) and skips them
            study.enqueue_trial(values, skip_if_exists=True)
    datasets = prepare_datasets(spec, stores.workdir, jobs=max(1, workers))
    recorded = study.user_attrs.get(DATASETS_ATTR)
    if recorded is not None and recorded != datasets:
        raise ValueError(f"--workdir: study {spec.name} was launched on other datasets ({recorded}); use that work "
                         f"directory, or rename the spec")
    if isinstance(spec, ComparisonSpec):
        from sweeps.compare import check_cells

        check_cells(spec, datasets)
        added = st.enqueue_cells(study, spec.cells())
        report(f"{spec.name}: {added} cells enqueued, {len(spec.cells()) - added} already done or under way")
    # the cells first, then the datasets and the parent run: a worker takes the study up only when both are
    # recorded (sweeps.worker), so it never finds a launched comparison with no cells and leaves
    study.set_user_attr(DATASETS_ATTR, datasets)
    parent = ensure_parent_run(stores.tracking_uri, stores.experiment, study, spec, stores.workdir)
    if not remaining(study, spec):
        report(f"{spec.name}: nothing left to run")
    elif workers == 0:  # launched only: workers elsewhere pull it; rerunning this afterwards writes the summary
        from mlflow.tracking import MlflowClient

        MlflowClient(tracking_uri=stores.tracking_uri).update_run(parent, status="SCHEDULED")  # no owner to reap
        report(f"{spec.name}: launched, {remaining(study, spec)} trials to run; start workers with: nashlab worker "
               f"--storage {st.mask(stores.storage_url)} --study {spec.name} --tracking-uri {stores.tracking_uri} "
               f"--workdir {stores.workdir}; rerun this command once they are done for the summary")
        return trials_summary(study), False, []
    failed_workers: list[int] = []
    for _ in range(1 + st.MAX_RETRY):  # a round more when a dead worker's cells were put back
        if not _has_work(study, spec):
            break
        failed_workers += _run_workers(spec, stores, study, storage, workers, threads, report, poll_seconds, device)
    report(progress(study, spec))
    if failed_workers:  # its error is on the console above; the command fails even if the others finished the work
        report(f"{spec.name}: {len(failed_workers)} local worker(s) failed (exit status "
               f"{', '.join(map(str, failed_workers))}); see their messages above; rerun this command to resume")
    summary = trials_summary(study)
    done = remaining(study, spec) == 0 and not failed_workers
    runs = summary_runs(summary)
    files = list(tabulate(summary)) if tabulate is not None else []
    finish_parent_run(stores.tracking_uri, parent, study, summary, runs, done, extra=files)
    return summary, done, files


def summary_runs(summary: pd.DataFrame) -> list[str]:
    """Every MLflow run of a summary's trials (each seed's run of a several-seed sweep trial)."""
    runs = []
    for _, row in summary.iterrows():
        several = row.get("mlflow_run_ids")
        if isinstance(several, str) and several:
            runs += several.split()
        elif isinstance(row.get("mlflow_run_id"), str):
            runs.append(row["mlflow_run_id"])
    return runs


def _has_work(study: optuna.Study, spec) -> bool:
    if isinstance(spec, ComparisonSpec):
        return st.counts(study)["waiting"] > 0
    return remaining(study, spec) > 0 and not too_many_failures(study, spec)


def too_many_failures(study: optuna.Study, spec: SweepSpec) -> bool:
    """A sweep whose trials keep failing stops instead of trying forever (each failure is in MLflow)."""
    return st.counts(study)["failed"] >= max(3, spec.trials)


def _requeue(study: optuna.Study, storage, stores: Stores) -> None:
    """Fail the trials of dead workers; each is retried by :func:`sweeps.study.reap`."""
    st.reap(study, storage, stores.tracking_uri)


def _run_workers(spec, stores: Stores, study, storage, workers: int, threads, report, poll_seconds,
                 device: str | None = None) -> list[int]:
    """Run ``workers`` local worker processes until they all exit; the exit statuses of those that failed."""
    procs = [subprocess.Popen(worker_command(stores, spec.name, threads, device), preexec_fn=die_with_parent,
                              env={**os.environ, "PYTHONUNBUFFERED": "1"}) for _ in range(workers)]
    try:
        while any(p.poll() is None for p in procs):
            report(progress(study, spec))
            _requeue(study, storage, stores)
            time.sleep(poll_seconds)
    except KeyboardInterrupt:
        for p in procs:
            p.terminate()
        raise
    _requeue(study, storage, stores)
    return [p.returncode for p in procs if p.returncode != 0]


def trials_summary(study: optuna.Study) -> pd.DataFrame:
    """One row per trial that did work: number, state, values, params, cell, seconds, MLflow run."""
    rows = []
    for trial in study.get_trials(deepcopy=False):
        if trial.user_attrs.get("surplus") or trial.state == TrialState.WAITING:
            continue
        row = {"trial": trial.number, "state": trial.state.name, "cell": trial.user_attrs.get("slot")}
        for k, value in enumerate(trial.values or []):
            row[f"value_{k}" if len(study.directions) > 1 else "value"] = value
        row.update({f"param.{k}": v for k, v in trial.params.items()})
        if trial.datetime_complete and trial.datetime_start:
            row["seconds"] = round((trial.datetime_complete - trial.datetime_start).total_seconds(), 1)
        row["mlflow_run_id"] = trial.user_attrs.get("mlflow_run_id")
        if trial.user_attrs.get("mlflow_run_ids"):  # a sweep trial of several seeds: every seed's run, first first
            row["mlflow_run_ids"] = " ".join(trial.user_attrs["mlflow_run_ids"])
        rows.append(row)
    return pd.DataFrame(rows)
