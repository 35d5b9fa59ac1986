"""MLflow tracking of one training run, through Lightning's ``MLFlowLogger`` with an explicit tracking URI
(default: the SQLite store ``<workdir>/mlflow.db``, artifacts under ``<workdir>/mlartifacts``):

* params: every config field (``network.width``, ``method.normalisers.value.value``, ...) plus the run's
  budget (``run.max_time``, ``run.stop_after_steps``) and the datasets' content hashes;
* metrics: every loss term (``train/loss_value`` ...), the total, ``train/time_window``,
  ``train/hardening_gamma``, ``train/lr``; validation ``val/value_mae``, ``val/value_median_abs_error``,
  ``val/costate_mae``, ``val/hji_residual_{mean,median,max}_abs``;
* inputs: the ground-truth dataset(s) with their content hash as digest;
* artifacts: ``checkpoints/final.ckpt``, ``model/value_model.pt`` (the interchange TorchScript model),
  ``config.yaml`` (the resolved config);
* tags: game, types, method, preset, git commit (``mlflow.source.git.commit``).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path


def git_commit() -> str:
    """The commit of the checked-out nashlab source, ``unknown`` outside a git checkout."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent, capture_output=True,
                             text=True, timeout=5, check=True)
        return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _tags(config) -> dict[str, str]:
    types = config.game.params.get("types")
    return {"game": config.game.name, "types": ",".join(types) if types else "", "method": config.method.name,
            "preset": config.name, "mlflow.source.git.commit": git_commit()}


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


def start_tracking(config, datamodule, workdir: Path, tracking_uri: str | None, experiment: str, run_params: dict):
    """An MLFlowLogger with its run created: tags, every config field and the run's budget as params, the
    datasets as inputs."""
    from pytorch_lightning.loggers import MLFlowLogger

    from configs.loader import flatten
    from configs.workdir import default_artifact_root, default_tracking_uri, initialise_tracking_store

    tracking_uri = tracking_uri or default_tracking_uri(workdir)
    initialise_tracking_store(tracking_uri)
    logger = MLFlowLogger(experiment_name=experiment, run_name=config.name.replace("/", "-"),
                          tracking_uri=tracking_uri,
                          artifact_location=default_artifact_root(workdir), tags=_tags(config))
    params = {**flatten(config), **{f"run.{k}": str(v) for k, v in run_params.items()}}
    summary = datamodule.dataset_summary()
    for role, info in summary.items():
        params[f"run.{role}_content_hash"] = info["content_hash"]
        params[f"run.{role}_trajectories"] = str(info["trajectories"])
    logger.log_hyperparams(params)
    _log_datasets(logger.experiment, logger.run_id, summary)
    return logger


def finish_tracking(logger, config, step: int, metrics: dict, checkpoint: Path, value_model: Path | None) -> None:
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


def fail_tracking(logger) -> None:
    logger.experiment.set_terminated(logger.run_id, "FAILED")
