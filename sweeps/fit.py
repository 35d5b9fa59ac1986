"""One training run: :func:`fit` is the only place that builds the Lightning Trainer, the learner and the
datamodule (the game is built once and handed to both). ``nashlab train``, ``bench/``, the tests, sweeps
and comparisons all call it; MLflow tracking lives in :mod:`sweeps.tracking`.

The whole config, the dataset and the tracking store are checked before the run starts; every input
error is a ``ValueError`` naming the field and the fix.
"""

from __future__ import annotations

import logging
import tempfile
from dataclasses import dataclass, field
from datetime import timedelta
from pathlib import Path

log = logging.getLogger(__name__)

EXPERIMENT = "nashlab"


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


def build_trainer(config, *, logger, checkpoint_dir: Path, max_time: timedelta | None = None,
                  stop_after_steps: int | None = None, progress: bool = True, callbacks: list | None = None):
    """The Lightning Trainer of a config (``stop_after_steps`` and ``max_time`` cut the run short without
    changing its schedules; ``callbacks`` are added to the checkpointing and the progress bar)."""
    import pytorch_lightning as pl
    from pytorch_lightning.callbacks import ModelCheckpoint, TQDMProgressBar

    trainer_config = config.trainer
    max_steps = trainer_config.max_steps
    if stop_after_steps is not None:
        max_steps = min(stop_after_steps, max_steps)
    periodic = ModelCheckpoint(dirpath=checkpoint_dir, filename="step-{step}", monitor="step", mode="max",
                               every_n_train_steps=trainer_config.checkpoint_every_steps, save_top_k=1,
                               save_last=True, auto_insert_metric_name=False)
    bar = [TQDMProgressBar(refresh_rate=max(1, min(50, trainer_config.log_every_steps)))] if progress else []
    return pl.Trainer(
        max_steps=max_steps, max_epochs=-1, max_time=max_time, logger=logger if logger is not None else False,
        callbacks=[periodic, *(callbacks or []), *bar], enable_progress_bar=progress, inference_mode=False,
        val_check_interval=min(trainer_config.validate_every_steps, trainer_config.max_steps),
        check_val_every_n_epoch=None, num_sanity_val_steps=0, log_every_n_steps=trainer_config.log_every_steps,
        gradient_clip_val=config.optimiser.gradient_clip_norm, gradient_clip_algorithm="norm",
        accelerator=trainer_config.accelerator, devices=1, enable_model_summary=False,
        default_root_dir=str(checkpoint_dir.parent))


def fit(config, *, workdir=None, tracking_uri: str | None = None, track: bool = True,
        max_time: timedelta | None = None, stop_after_steps: int | None = None, resume_from: str | None = None,
        experiment: str = EXPERIMENT, progress: bool = True, callbacks: list | None = None) -> FitResult:
    """Train ``config``; with ``track`` log everything to MLflow at ``tracking_uri`` (default: the work
    directory's SQLite store). Returns the run id, the step reached, the final checkpoint, the exported
    interchange model (games only), the final validation metrics and the trained learner."""
    import pytorch_lightning as pl
    import torch

    from configs.experiment import TOY_GAME
    from configs.workdir import resolve_workdir
    from datamodules import build_datamodule
    from modules.export import export_value_model
    from modules.learners import build_learner
    from sweeps.tracking import fail_tracking, finish_tracking, start_tracking

    workdir = resolve_workdir(workdir)
    if resume_from is not None and not Path(resume_from).is_file():
        raise FileNotFoundError(f"--resume: {resume_from} does not exist")
    pl.seed_everything(config.trainer.seed, verbose=False)
    game = config.game.build()
    learner = build_learner(config, game)
    datamodule = build_datamodule(config, game)  # reads and checks the data before any run exists
    logger, run_id = None, None
    (workdir / "checkpoints").mkdir(exist_ok=True)
    if track:
        logger = start_tracking(config, datamodule, workdir, tracking_uri, experiment,
                                {"max_time": max_time, "stop_after_steps": stop_after_steps,
                                 "resume_from": resume_from})
        run_id = logger.run_id
        checkpoint_dir = workdir / "checkpoints" / run_id
    else:
        checkpoint_dir = Path(tempfile.mkdtemp(prefix="untracked-", dir=workdir / "checkpoints"))
    trainer = build_trainer(config, logger=logger, checkpoint_dir=checkpoint_dir, max_time=max_time,
                            stop_after_steps=stop_after_steps, progress=progress, callbacks=callbacks)
    threads = torch.get_num_threads()
    if config.trainer.cpu_threads is not None:
        torch.set_num_threads(config.trainer.cpu_threads)
    try:
        trainer.fit(learner, datamodule=datamodule, ckpt_path=resume_from)
        with torch.enable_grad():
            metrics = learner.validation_metrics(datamodule.validation_batch(learner.device))
        metrics = {k: float(v) for k, v in metrics.items()}
        checkpoint = checkpoint_dir / "final.ckpt"
        trainer.save_checkpoint(checkpoint)
        value_model = None
        if config.game.name != TOY_GAME:
            value_model = export_value_model(learner.problem, checkpoint_dir / "value_model.pt")
        if logger is not None:
            finish_tracking(logger, config, trainer.global_step, metrics, checkpoint, value_model)
    except BaseException:
        if logger is not None:
            fail_tracking(logger)
        raise
    finally:
        torch.set_num_threads(threads)
    log.info("trained %s for %d steps%s", config.name, trainer.global_step, f" (MLflow run {run_id})" if run_id else "")
    return FitResult(run_id, trainer.global_step, checkpoint, value_model, metrics, learner)
