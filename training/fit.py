"""One training run: :func:`fit` is the only place that builds the Lightning Trainer, the learner and the
datamodule (the game is built once and handed to both). ``nashlab train``, ``bench/``, the tests, sweeps
and comparisons all call it; MLflow tracking lives in :mod:`training.tracking`.

The whole config, the dataset and the tracking store are checked before the run starts; every input
error is a ``ValueError`` naming the field and the fix.
"""

from __future__ import annotations

import logging
import sys
import tempfile
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import timedelta
from pathlib import Path

log = logging.getLogger(__name__)

EXPERIMENT = "nashlab"
PIPED_PROGRESS_SECONDS = 30.0  # between progress lines when stderr is not a terminal


@dataclass
class FitResult:
    """What a run produced: its MLflow run id (None untracked), the step reached, the final checkpoint, the
    exported interchange model (games only), the final validation metrics and the trained learner."""
    run_id: str | None
    steps: int
    checkpoint: Path
    value_model: Path | None
    metrics: dict = field(default_factory=dict)
    module: object = None
    stopped_early: str | None = None  # e.g. "max_time at step 120 of 500": the schedule did not finish
    already_done: bool = False  # a --resume whose schedule was complete: nothing was trained or changed


def _log_progress_callback(every_seconds: float):
    """A Lightning callback that logs one progress line (step, share, loss, steps/s, ETA) at the first step,
    every ``every_seconds`` and at the end: what a log file or a pipe shows where a progress bar cannot (a bar
    redraws one line with carriage returns, which a pipe turns into one endless line)."""
    import time

    import pytorch_lightning as pl

    class LogProgress(pl.Callback):
        def __init__(self):
            self.started = self.last = None
            self.first_step = self.logged_step = 0

        def _line(self, trainer, now, final=False):
            step, total = trainer.global_step, trainer.max_steps
            self.logged_step = step
            rate = (step - self.first_step) / max(now - self.started, 1e-9)
            loss = trainer.callback_metrics.get("train/loss")
            # a run stopped early (max_time, a signal) ends short of max_steps: no ETA on its last line
            eta = f", ETA {(total - step) / rate / 60:.1f} min" if rate > 0 and total > step and not final else ""
            log.info("step %d/%d (%.0f%%)%s, %.1f steps/s%s", step, total, 100 * step / max(total, 1),
                     f", train/loss {float(loss):.4g}" if loss is not None else "", rate, eta)

        def on_train_start(self, trainer, pl_module):
            self.started = self.last = time.monotonic()
            self.first_step = self.logged_step = trainer.global_step  # a resumed run counts its own steps

        def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
            now = time.monotonic()
            if trainer.global_step == self.first_step + 1 or now - self.last >= every_seconds:
                self.last = now
                self._line(trainer, now)

        def on_train_end(self, trainer, pl_module):
            if trainer.global_step != self.logged_step:  # the last step once, not twice
                self._line(trainer, time.monotonic(), final=True)

    return LogProgress()


def build_trainer(config, *, logger, checkpoint_dir: Path, max_time: timedelta | None = None,
                  stop_after_steps: int | None = None, progress: bool = True, callbacks: list | None = None):
    """The Lightning Trainer of a config (``stop_after_steps`` and ``max_time`` cut the run short without
    changing its schedules; ``callbacks`` are added to the checkpointing and the progress bar)."""
    import pytorch_lightning as pl
    from pytorch_lightning.callbacks import ModelCheckpoint, TQDMProgressBar

    from training.reproducible import run_accelerator

    trainer_config = config.trainer
    max_steps = trainer_config.max_steps
    if stop_after_steps is not None:
        max_steps = min(stop_after_steps, max_steps)
    periodic = ModelCheckpoint(dirpath=checkpoint_dir, filename="step-{step}", monitor="step", mode="max",
                               every_n_train_steps=trainer_config.checkpoint_every_steps,
                               save_top_k=-1 if trainer_config.keep_checkpoints else 1,
                               save_last=True, auto_insert_metric_name=False)
    # a terminal gets a bar; a pipe or a log file gets a line every 30 s
    interactive = progress and sys.stderr.isatty()
    if not progress:
        bar = []
    elif interactive:
        bar = [TQDMProgressBar(refresh_rate=max(1, min(50, trainer_config.log_every_steps)))]
    else:
        bar = [_log_progress_callback(PIPED_PROGRESS_SECONDS)]
    return pl.Trainer(
        max_steps=max_steps, max_epochs=-1, max_time=max_time, logger=logger if logger is not None else False,
        callbacks=[periodic, *(callbacks or []), *bar], enable_progress_bar=interactive, inference_mode=False,
        val_check_interval=min(trainer_config.validate_every_steps, trainer_config.max_steps),
        check_val_every_n_epoch=None, num_sanity_val_steps=0, log_every_n_steps=trainer_config.log_every_steps,
        gradient_clip_val=config.optimiser.gradient_clip_norm, gradient_clip_algorithm="norm",
        accelerator=run_accelerator(config), devices=1, enable_model_summary=False,
        default_root_dir=str(checkpoint_dir.parent))


@dataclass(frozen=True)
class Tracking:
    """Where and how a run is logged to MLflow: the store (``uri``; None: ``$MLFLOW_TRACKING_URI``, else the
    work directory's SQLite store), the experiment, and what sweeps and comparisons add to a run: its name,
    tags (``mlflow.parentRunId``, the trial and cell), params (``budget.*``) and ``on_run(run_id)``, called
    as soon as the run exists (a trial records its run before training starts)."""
    uri: str | None = None
    experiment: str = EXPERIMENT
    run_name: str | None = None
    tags: dict = field(default_factory=dict)
    params: dict = field(default_factory=dict)
    on_run: Callable[[str], None] | None = None


#: a run logged to the default store and experiment
DEFAULT_TRACKING = Tracking()


def fit(config, workdir=None, *, tracking: Tracking | None = DEFAULT_TRACKING, max_time: timedelta | None = None,
        stop_after_steps: int | None = None, resume_from: str | None = None, progress: bool = True,
        callbacks: list | None = None, export: bool = True) -> FitResult:
    """Train ``config`` in ``workdir`` (default ``./nashlab-work`` or ``$NASHLAB_WORKDIR``), logged to MLflow as
    ``tracking`` says (None: untracked). Returns the run id, the step reached, the final checkpoint, the
    exported interchange model (games only), the final validation metrics and the trained learner.

    ``max_time`` and ``stop_after_steps`` cut the run short without changing its schedules (the cut is said
    in ``stopped_early``). ``resume_from`` continues a checkpoint of the same config (see
    :mod:`training.resume`) in the run that wrote it; a checkpoint whose schedule is already complete changes
    nothing (``already_done``). SIGINT and SIGTERM raise :class:`~training.interrupt.TrainingInterrupted`
    naming the checkpoint to resume from (see :mod:`training.interrupt`); the run is then KILLED in MLflow,
    as it is when an Optuna pruner stops it. ``callbacks`` are added to the Trainer's; ``export`` False skips
    the interchange model (step-rate measurements).

    ``trainer.reproducible`` pins the process's CPU numerics for the run (:mod:`training.reproducible`; refused
    with the fix where the process already computes otherwise); what the run computed with is recorded in its
    identity either way (``numerics``)."""
    from training.reproducible import pin

    unpin = pin(config)  # first of all: torch chooses its kernel level at this process's first kernel
    try:
        return _fit(config, workdir, tracking=tracking, max_time=max_time, stop_after_steps=stop_after_steps,
                    resume_from=resume_from, progress=progress, callbacks=callbacks, export=export)
    finally:
        unpin()


def _fit(config, workdir, *, tracking, max_time, stop_after_steps, resume_from, progress, callbacks,
         export) -> FitResult:
    import pytorch_lightning as pl

    from configs.experiment import TOY_GAME
    from configs.identity import RunIdentity
    from configs.tracking_store import check_tracking_uri
    from configs.workdir import resolve_tracking_uri, resolve_workdir
    from datamodules import build_datamodule
    from modules.export import StoreTrainingData, export_value_model
    from modules.learners import build_learner
    from training.interrupt import StopOnSignal, TrainingInterrupted
    from training.reproducible import numerics
    from training.resume import RecordRun, read_resume_point
    from training.tracking import end_tracking, finish_tracking, start_tracking

    resume = read_resume_point(resume_from, config) if resume_from is not None else None
    if resume is not None and resume.finished:
        log.info("--resume: %s is at step %d, the end of its schedule (trainer.max_steps %d): nothing to do",
                 resume.path, resume.step, resume.max_steps)
        return FitResult(resume.run_id, resume.step, resume.path, None, already_done=True)
    workdir = resolve_workdir(workdir)
    tracking_uri = None
    if tracking is not None:  # an unreachable server fails here, in seconds, before any data is read
        tracking_uri = resolve_tracking_uri(tracking.uri, workdir)
        check_tracking_uri(tracking_uri)
    # until the run's checkpoint directory is known, a signal names the checkpoint resumed from (if any)
    stopper = StopOnSignal(None, fallback=resume.path if resume else None)
    stopper.install()
    logger, run_id = None, None
    try:
        pl.seed_everything(config.trainer.seed, verbose=False)
        game = config.game.build()
        learner = build_learner(config, game)
        datamodule = build_datamodule(config, game)  # reads and checks the data before any run exists
        identity = RunIdentity.from_config(config, training_data=datamodule.dataset_summary(),
                                           numerics=numerics(config))
        (workdir / "checkpoints").mkdir(exist_ok=True)
        extra = [stopper, StoreTrainingData(datamodule.dataset_summary(), identity.numerics_dict)]
        if tracking is not None:
            logger = start_tracking(config, datamodule, workdir, tracking_uri, tracking.experiment,
                                    {"max_time": max_time, "stop_after_steps": stop_after_steps,
                                     "resume_from": resume_from}, resume=resume, identity=identity,
                                    run_name=tracking.run_name, run_tags=tracking.tags, params=tracking.params)
            run_id = logger.run_id
            if tracking.on_run is not None:
                tracking.on_run(run_id)
            checkpoint_dir = workdir / "checkpoints" / run_id
            extra.append(RecordRun(run_id, tracking_uri))
        else:
            checkpoint_dir = Path(tempfile.mkdtemp(prefix="untracked-", dir=workdir / "checkpoints"))
        stopper.checkpoint_dir = checkpoint_dir
        trainer = build_trainer(config, logger=logger, checkpoint_dir=checkpoint_dir, max_time=max_time,
                                stop_after_steps=stop_after_steps, progress=progress,
                                callbacks=[*extra, *(callbacks or [])])
        result = _train(trainer, learner, datamodule, config, checkpoint_dir, resume, stop_after_steps)
        if export and config.game.name != TOY_GAME:
            result.value_model = export_value_model(learner.problem, checkpoint_dir / "value_model.pt",
                                                    identity=identity)
        if logger is not None:  # the config trained: a re-plan in flight (sweeps.compare) may have changed it
            finish_tracking(logger, learner.config, result.steps, result.metrics, result.checkpoint, result.value_model,
                            result.stopped_early, identity=identity)
    except TrainingInterrupted as exc:
        if logger is not None:
            end_tracking(logger, exc)
        raise
    except BaseException as exc:
        if logger is not None:
            end_tracking(logger, error=exc)
        raise
    finally:
        stopper.restore()
    log.info("trained %s for %d steps%s", config.name, result.steps, f" (MLflow run {run_id})" if run_id else "")
    result.run_id = run_id
    return result


def _train(trainer, learner, datamodule, config, checkpoint_dir: Path, resume, stop_after_steps):
    """Fit, validate once more, save ``final.ckpt``; say so when the budget stopped the schedule short."""
    import torch

    from training.reproducible import run_threads

    threads = torch.get_num_threads()
    if run_threads(config) is not None:
        torch.set_num_threads(run_threads(config))
    try:
        with warnings.catch_warnings():
            # Lightning cannot see that the batches are functions of the global step (the datamodule keeps no
            # iterator state), so it calls a mid-epoch resume unreliable; it is exact (tests/learning prove it)
            warnings.filterwarnings("ignore", message=".*your dataloader is not resumable")
            trainer.fit(learner, datamodule=datamodule, ckpt_path=str(resume.path) if resume else None)
        with torch.enable_grad():
            metrics = learner.validation_metrics(datamodule.validation_batch(learner.device))
    finally:
        torch.set_num_threads(threads)
    checkpoint = checkpoint_dir / "final.ckpt"
    trainer.save_checkpoint(checkpoint)
    step, end = trainer.global_step, learner.config.trainer.max_steps  # a re-plan in flight may have moved the end
    stopped_early = None
    if step < end:
        cause = "stop_after_steps" if stop_after_steps is not None and step >= stop_after_steps else "max_time"
        stopped_early = f"{cause} at step {step} of {end}"
        if cause == "max_time":
            log.warning("stopped early: %s (the schedule did not finish; --resume %s continues it)", stopped_early,
                        checkpoint)
        else:  # a cut the caller asked for (a step-rate calibration, a benchmark) is no news: its FitResult says it
            log.debug("stopped as asked: %s", stopped_early)
    return FitResult(None, step, checkpoint, None, {k: float(v) for k, v in metrics.items()}, learner,
                     stopped_early=stopped_early)
