"""Launching a study and working on it: ``nashlab sweep``/``compare`` and ``nashlab worker``.

:func:`launch` is what the commands do in one process: open (or resume) the study, fail trials whose
worker died, generate or find the ground truth, create the MLflow parent run, enqueue the comparison's
missing cells, start ``workers`` local worker processes and report progress until they are done, then
write the summary. :func:`work` is one worker: it pulls trials until none is left. Workers on other
machines run :func:`work` through ``nashlab worker`` against the same storage and tracking server.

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
def progress(study: optuna.Study, spec, started: float) -> str:
    """``done / running / pruned / failed``, the best value so far and an ETA."""
    c = st.counts(study)
    total = len(spec.cells()) if isinstance(spec, ComparisonSpec) else spec.trials
    finished = c["complete"] + c["pruned"]
    line = (f"{spec.kind} {spec.name}: {c['complete']}/{total} complete, {c['running']} running, "
            f"{c['pruned']} pruned, {c['failed']} failed")
    if isinstance(spec, SweepSpec) and c["complete"]:
        if len(study.directions) == 1:
            line += f"; best {study.best_value:.4g} (trial {study.best_trial.number})"
        else:
            line += f"; Pareto front {len(study.best_trials)} trials"
    if finished and finished < total:
        eta = (time.time() - started) / finished * (total - finished)
        line += f"; ETA {eta / 60:.0f} min"
    return line


def remaining(study: optuna.Study, spec) -> int:
    c = st.counts(study)
    if isinstance(spec, ComparisonSpec):
        return c["waiting"] + c["running"]
    return max(0, spec.trials - c["complete"] - c["pruned"])


# ------------------------------------------------------------------------------------ workers
def work(stores: Stores, study_name: str, *, threads: int | None = None, device: str = "cpu",
         max_trials: int | None = None) -> int:
    """Pull and run trials of ``study_name`` until none is left; returns how many this worker ran."""
    from sweeps.objective import TrialContext, run_trial

    if threads:
        import torch

        torch.set_num_threads(threads)
    storage = st.open_storage(stores.storage_url)
    study, spec = st.load_study(study_name, storage)
    datasets = study.user_attrs.get(DATASETS_ATTR)
    parent = study.user_attrs.get("mlflow_parent_run_id")
    if datasets is None or parent is None:
        raise ValueError(f"--study: {study_name} has not been launched (no data, no parent run); start it with "
                         f"nashlab {'sweep' if spec.kind == 'sweep' else 'compare'} first")
    ctx = TrialContext(stores.workdir, stores.tracking_uri, stores.experiment, datasets, parent, device)
    ran = 0
    while remaining(study, spec) and (max_trials is None or ran < max_trials):
        if study.user_attrs.get(CANCELLED_ATTR):  # read from the storage before every trial
            log.warning("study %s: cancelled; taking no further trial", study.study_name)
            break
        if isinstance(spec, ComparisonSpec) and not st.counts(study)["waiting"]:
            break  # the rest is running elsewhere
        if isinstance(spec, SweepSpec) and _too_many_failures(study, spec):
            log.error("study %s: %d trials failed; stopping (see the failed MLflow runs' nashlab.error tags)",
                      study.study_name, st.counts(study)["failed"])
            break
        study.optimize(lambda trial: run_trial(trial, spec, ctx), n_trials=1, catch=(Exception,),
                       gc_after_trial=True)
        ran += 1
        last = study.get_trials(deepcopy=False)[-1] if isinstance(spec, ComparisonSpec) else None
        if last is not None and last.state == TrialState.FAIL:
            _retry(study, last)
    return ran


def _retry(study: optuna.Study, trial) -> None:
    """Enqueue a failed cell again with the same settings, at most ``MAX_RETRY`` times."""
    attempt = int(trial.user_attrs.get("attempt", 1))
    cell = trial.user_attrs.get("cell")
    if cell is None or attempt > st.MAX_RETRY:
        return
    log.warning("cell %s failed (attempt %d); retrying", cell["slot"], attempt)
    study.enqueue_trial({}, user_attrs={"slot": cell["slot"], "cell": cell, "attempt": attempt + 1})


def die_with_parent() -> None:
    """``preexec_fn`` of a child process that must not outlive this one (Linux: PR_SET_PDEATHSIG)."""
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def worker_command(stores: Stores, study_name: str, threads: int | None) -> list[str]:
    level = logging.getLevelName(logging.getLogger().getEffectiveLevel())  # the launcher's --log-level
    cmd = [sys.executable, "-m", "service.cli", "--log-level", level, "worker", "--storage", stores.storage_url,
           "--study", study_name,
           "--workdir", str(stores.workdir), "--tracking-uri", stores.tracking_uri, "--experiment", stores.experiment]
    return cmd + (["--threads", str(threads)] if threads else [])


# ------------------------------------------------------------------------------------ launch
def launch(spec, stores: Stores, *, workers: int = 1, threads: int | None = None, report=None,
           poll_seconds: float = 10.0, tabulate=None) -> tuple[pd.DataFrame, bool, list[Path]]:
    """Run (or resume) ``spec`` to the end with ``workers`` local processes; ``(summary, done, files)``, the
    files being what ``tabulate(summary)`` wrote (logged to the parent run with the summary)."""
    from sweeps.parent import ensure_parent_run, finish_parent_run

    report = report or log.info
    storage = st.open_storage(stores.storage_url)
    study = st.open_study(spec, storage)
    st.reap(study, storage)
    if isinstance(spec, SweepSpec):
        from sweeps.space import check_space

        check_space(spec)
    datasets = prepare_datasets(spec, stores.workdir, jobs=max(1, workers))
    recorded = study.user_attrs.get(DATASETS_ATTR)
    if recorded is not None and recorded != datasets:
        raise ValueError(f"--workdir: study {spec.name} was launched on other datasets ({recorded}); use that work "
                         f"directory, or rename the spec")
    study.set_user_attr(DATASETS_ATTR, datasets)
    parent = ensure_parent_run(stores.tracking_uri, stores.experiment, study, spec)
    if isinstance(spec, ComparisonSpec):
        from sweeps.compare import check_cells

        check_cells(spec, datasets)
        added = st.enqueue_cells(study, spec.cells())
        report(f"{spec.name}: {added} cells enqueued, {len(spec.cells()) - added} already done or under way")
    started = time.time()
    if not remaining(study, spec):
        report(f"{spec.name}: nothing left to run")
    for _ in range(1 + st.MAX_RETRY):  # a round more when a dead worker's cells were put back
        if not _has_work(study, spec):
            break
        _run_workers(spec, stores, study, storage, workers, threads, report, started, poll_seconds)
    report(progress(study, spec, started))
    summary = trials_summary(study)
    done = remaining(study, spec) == 0
    runs = [r for r in summary.get("mlflow_run_id", pd.Series(dtype=str)).dropna().tolist()]
    files = list(tabulate(summary)) if tabulate is not None else []
    finish_parent_run(stores.tracking_uri, parent, study, summary, runs, done, extra=files)
    return summary, done, files


def _has_work(study: optuna.Study, spec) -> bool:
    if isinstance(spec, ComparisonSpec):
        return st.counts(study)["waiting"] > 0
    return remaining(study, spec) > 0 and not _too_many_failures(study, spec)


def _too_many_failures(study: optuna.Study, spec: SweepSpec) -> bool:
    """A sweep whose trials keep failing stops instead of trying forever (each failure is in MLflow)."""
    return st.counts(study)["failed"] >= max(3, spec.trials)


def _requeue(study: optuna.Study, storage, spec) -> None:
    """Fail the trials of dead workers and put their cells back (comparisons)."""
    if st.reap(study, storage) and isinstance(spec, ComparisonSpec):
        st.enqueue_cells(study, spec.cells(), max_attempts=1 + st.MAX_RETRY)


def _run_workers(spec, stores: Stores, study, storage, workers: int, threads, report, started, poll_seconds) -> None:
    procs = [subprocess.Popen(worker_command(stores, spec.name, threads), preexec_fn=die_with_parent,
                              env={**os.environ, "PYTHONUNBUFFERED": "1"}) for _ in range(workers)]
    try:
        while any(p.poll() is None for p in procs):
            report(progress(study, spec, started))
            _requeue(study, storage, spec)
            time.sleep(poll_seconds)
    except KeyboardInterrupt:
        for p in procs:
            p.terminate()
        raise
    _requeue(study, storage, spec)
    failed = [p.returncode for p in procs if p.returncode != 0]
    if failed:
        log.warning("%d worker(s) exited with %s", len(failed), failed)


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
        rows.append(row)
    return pd.DataFrame(rows)
