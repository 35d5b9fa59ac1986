"""``nashlab train PRESET [--set key=value ...] [--max-time 20m] [--tracking-uri URI] [--workdir DIR] [--data DIR]``.

Trains one value network and tracks it in MLflow through Lightning's ``MLFlowLogger`` with an explicit
tracking URI (default: the SQLite store ``<workdir>/mlflow.db``, artifacts under ``<workdir>/mlartifacts``):

* params: every config field (``network.width``, ``method.normalisers.value.value``, ...) plus the run's
  budget (``run.max_time``, ``run.stop_after_steps``) and the datasets' content hashes;
* metrics: every loss term (``train/loss_value`` ...), the total, ``train/time_window``,
  ``train/hardening_gamma``, ``train/lr``; validation ``val/value_mae``, ``val/value_median_abs_error``,
  ``val/costate_mae``, ``val/hji_residual_{mean,median,max}_abs``;
* inputs: the ground-truth dataset(s) with their content hash as digest;
* artifacts: ``checkpoints/final.ckpt``, ``model/value_model.pt`` (the interchange TorchScript model),
  ``config.yaml`` (the resolved config);
* tags: the run's identity (:meth:`configs.identity.RunIdentity.to_tags`: ``nashlab.*`` plus the plain game,
  types, method, preset), git commit (``mlflow.source.git.commit``).

The whole config, the dataset and the tracking store are checked before the run starts; every input
error is a ``ValueError`` naming the field and the fix.
"""

from __future__ import annotations

import json
import logging
import re
import subprocess
import tempfile
from dataclasses import dataclass, field
from datetime import timedelta
from pathlib import Path

log = logging.getLogger(__name__)

EXPERIMENT = "nashlab"
_NUMBER = r"(\d+(?:\.\d+)?)"
_DURATION = re.compile(rf"^(?:{_NUMBER}d)?\s*(?:{_NUMBER}h)?\s*(?:{_NUMBER}m)?\s*(?:{_NUMBER}s)?$")


def parse_duration(text: str) -> timedelta:
    """``"20m"``, ``"1h30m"``, ``"90s"``, ``"2d"`` or ``"HH:MM:SS"`` -> timedelta."""
    text = str(text).strip()
    if ":" in text:
        parts = text.split(":")
        if len(parts) == 3 and all(p.isdigit() for p in parts):
            h, m, s = map(int, parts)
            return timedelta(hours=h, minutes=m, seconds=s)
    match = _DURATION.match(text)
    if text and match and any(match.groups()):
        d, h, m, s = (float(g) if g else 0.0 for g in match.groups())
        duration = timedelta(days=d, hours=h, minutes=m, seconds=s)
        if duration.total_seconds() > 0:
            return duration
    raise ValueError(f"--max-time: {text!r} is not a duration; write e.g. 20m, 1h30m, 90s or 01:30:00")


def git_commit() -> str:
    """The commit of the checked-out nashlab source, ``unknown`` outside a git checkout."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent, capture_output=True,
                             text=True, timeout=5, check=True)
        return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


@dataclass
class TrainingResult:
    run_id: str | None
    steps: int
    checkpoint: Path
    value_model: Path | None
    metrics: dict = field(default_factory=dict)


def _tags(identity) -> dict[str, str]:
    return {**identity.to_tags(), "mlflow.source.git.commit": git_commit()}


def _log_datasets(client, run_id: str, summary: dict) -> None:
    """One MLflow input per dataset directory, digest = its content hash (MLflow keeps 32 characters); a
    dataset split into training and validation trajectories is one input with both contexts."""
    from mlflow.entities import Dataset, DatasetInput, InputTag

    by_path: dict[str, dict] = {}
    for role, info in summary.items():
        entry = by_path.setdefault(str(Path(info["path"]).resolve()), {"info": info, "roles": {}})
        entry["roles"][role] = info["trajectories"]
    inputs = []
    for path, entry in by_path.items():
        info, roles = entry["info"], entry["roles"]
        dataset = Dataset(name=Path(path).name, digest=info["content_hash"][:32], source_type="local",
                          source=json.dumps({"uri": path}),
                          profile=json.dumps({"content_hash": info["content_hash"], "trajectories": roles}))
        inputs.append(DatasetInput(dataset, tags=[InputTag("mlflow.data.context", ",".join(roles))]))
    if inputs:
        client.log_inputs(run_id, datasets=inputs)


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


def _start_tracking(config, datamodule, workdir: Path, tracking_uri: str | None, experiment: str, run_params: dict,
                    identity):
    """An MLFlowLogger with its run created: tags, every config field and the run's budget as params, the
    datasets as inputs."""
    from pytorch_lightning.loggers import MLFlowLogger

    from configs.loader import flatten
    from configs.workdir import default_artifact_root, default_tracking_uri, initialise_tracking_store

    tracking_uri = tracking_uri or default_tracking_uri(workdir)
    initialise_tracking_store(tracking_uri)
    logger = MLFlowLogger(experiment_name=experiment, run_name=config.name.replace("/", "-"),
                          tracking_uri=tracking_uri,
                          artifact_location=default_artifact_root(workdir), tags=_tags(identity))
    params = {**flatten(config), **{f"run.{k}": str(v) for k, v in run_params.items()}}
    summary = datamodule.dataset_summary()
    for role, info in summary.items():
        params[f"run.{role}_content_hash"] = info["content_hash"]
        params[f"run.{role}_trajectories"] = str(info["trajectories"])
    logger.log_hyperparams(params)
    _log_datasets(logger.experiment, logger.run_id, summary)
    return logger


def _finish_tracking(logger, config, step: int, metrics: dict, checkpoint: Path, value_model: Path | None) -> None:
    """Final metrics and the artifacts: the resolved config, the checkpoint, the interchange model."""
    import yaml

    client, run_id = logger.experiment, logger.run_id
    logger.log_metrics(metrics, step=step)
    config_file = checkpoint.parent / "config.yaml"
    config_file.write_text(yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False))
    client.log_artifact(run_id, str(config_file))
    client.log_artifact(run_id, str(checkpoint), artifact_path="checkpoints")
    if value_model is not None:
        client.log_artifact(run_id, str(value_model), artifact_path="model")
    client.set_terminated(run_id, "FINISHED")


def train(config, *, workdir=None, tracking_uri: str | None = None, track: bool = True,
          max_time: timedelta | None = None, stop_after_steps: int | None = None, resume_from: str | None = None,
          experiment: str = EXPERIMENT, progress: bool = True, callbacks: list | None = None) -> TrainingResult:
    """Train ``config``; with ``track`` log everything to MLflow at ``tracking_uri`` (default: the work
    directory's SQLite store). Returns the run id, the step reached, the final checkpoint, the exported
    interchange model (games only) and the final validation metrics."""
    import pytorch_lightning as pl
    import torch

    from configs.experiment import TOY_GAME
    from configs.identity import RunIdentity
    from configs.workdir import resolve_workdir
    from datamodules import build_datamodule
    from modules.export import StoreTrainingData, export_value_model
    from modules.learners import build_learner

    workdir = resolve_workdir(workdir)
    if resume_from is not None and not Path(resume_from).is_file():
        raise FileNotFoundError(f"--resume: {resume_from} does not exist")
    pl.seed_everything(config.trainer.seed, verbose=False)
    learner = build_learner(config)
    datamodule = build_datamodule(config, learner.problem.game)  # reads and checks the data before any run exists
    identity = RunIdentity.from_config(config, training_data=datamodule.dataset_summary())
    logger, run_id = None, None
    (workdir / "checkpoints").mkdir(exist_ok=True)
    if track:
        logger = _start_tracking(config, datamodule, workdir, tracking_uri, experiment,
                                 {"max_time": max_time, "stop_after_steps": stop_after_steps,
                                  "resume_from": resume_from}, identity)
        run_id = logger.run_id
        checkpoint_dir = workdir / "checkpoints" / run_id
    else:
        checkpoint_dir = Path(tempfile.mkdtemp(prefix="untracked-", dir=workdir / "checkpoints"))
    trainer = build_trainer(config, logger=logger, checkpoint_dir=checkpoint_dir, max_time=max_time,
                            stop_after_steps=stop_after_steps, progress=progress,
                            callbacks=[StoreTrainingData(datamodule.dataset_summary()), *(callbacks or [])])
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
            value_model = export_value_model(learner.problem, checkpoint_dir / "value_model.pt", identity=identity)
        if logger is not None:
            _finish_tracking(logger, config, trainer.global_step, metrics, checkpoint, value_model)
    except BaseException:
        if logger is not None:
            logger.experiment.set_terminated(run_id, "FAILED")
        raise
    finally:
        torch.set_num_threads(threads)
    log.info("trained %s for %d steps%s", config.name, trainer.global_step, f" (MLflow run {run_id})" if run_id else "")
    return TrainingResult(run_id, trainer.global_step, checkpoint, value_model, metrics)


def run(args) -> int:
    from configs.budget import scale_to_steps
    from configs.loader import load_config

    overrides = list(args.set or [])
    if args.data:
        overrides.append(f"data.dataset={args.data}")
    config = load_config(args.preset, overrides)
    if args.steps is not None:  # after the overrides: --set edits the preset, --steps rescales the result
        config = scale_to_steps(config, args.steps)
    max_time = parse_duration(args.max_time) if args.max_time else None
    result = train(config, workdir=args.workdir, tracking_uri=args.tracking_uri, max_time=max_time,
                   resume_from=args.resume, experiment=args.experiment)
    summary = ", ".join(f"{k} {v:.4g}" for k, v in result.metrics.items())
    log.info("run %s: %d steps; %s; model %s", result.run_id, result.steps, summary, result.value_model)
    if result.run_id:
        print(f"mlflow_run_id={result.run_id}")  # for scripts: the run this command trained
    return 0


def add_parser(subparsers) -> None:
    from configs.loader import list_presets

    parser = subparsers.add_parser(
        "train", help="train a value network (SL, SSL, HL, VH) and track it in MLflow",
        description=__doc__.splitlines()[0], epilog="presets: " + ", ".join(list_presets()))
    parser.add_argument("preset", help="a shipped preset name (see below) or a YAML file")
    parser.add_argument("--set", action="extend", nargs="+", metavar="KEY=VALUE",
                        help="override config fields, e.g. --set network.activation=gelu data.supervised_batch=512")
    parser.add_argument("--steps", type=int, metavar="N",
                        help="train N steps with every step-indexed schedule of the preset (phases, time window, "
                             "gamma levels, lr, validation and checkpoint cadence) rescaled in proportion")
    parser.add_argument("--max-time", help="wall-clock budget, e.g. 20m or 1h30m (the run stops and exports)")
    parser.add_argument("--tracking-uri", help="MLflow tracking URI (default: sqlite:///<workdir>/mlflow.db)")
    parser.add_argument("--workdir", help="work directory (default ./nashlab-work or $NASHLAB_WORKDIR)")
    parser.add_argument("--data", help="ground-truth dataset directory (sets data.dataset)")
    parser.add_argument("--resume", metavar="CKPT", help="continue from a checkpoint of an earlier run")
    parser.add_argument("--experiment", default=EXPERIMENT, help=f"MLflow experiment name (default {EXPERIMENT})")
    parser.set_defaults(func=run)
