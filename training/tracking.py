"""MLflow tracking of one training run, through Lightning's ``MLFlowLogger`` with an explicit tracking URI
(default: the SQLite store ``<workdir>/mlflow.db``, artifacts under ``<workdir>/mlartifacts``):

* params: every config field (``network.width``, ``method.normalisers.value.value``, ...) plus the run's
  budget (``run.max_time``, ``run.stop_after_steps``) and the datasets' content hashes;
* metrics: every loss term (``train/loss_value`` ...), the total, ``train/time_window``,
  ``train/hardening_gamma``, ``train/lr``; validation ``val/value_mae``, ``val/value_median_abs_error``,
  ``val/costate_mae``, ``val/hji_residual_{mean,median,max}_abs``;
* inputs: the ground-truth dataset(s) with their content hash as digest;
* artifacts: ``checkpoints/final.ckpt``, ``model/value_model.pt`` (the interchange TorchScript model),
  ``config.yaml`` (the resolved config); with a tracking server they go through it (``mlflow-artifacts:``);
* the same interchange model as an MLflow model (``mlflow.pyfunc``, :mod:`modules.mlflow_model`, with a
  signature), registered as :func:`registered_model_name` (``nashlab-intersection-a_a-hl``): a new version
  per run, loadable as ``models:/NAME/VERSION``;
* tags: game, types, method, preset, what the run computed with (``nashlab.numerics``: torch, CPU kernel level,
  BLAS and MKL's path, threads, device, CPU, ``trainer.reproducible`` and their ``key``), git commit
  (``mlflow.source.git.commit``), the owner process (``nashlab.owner.*``, see :mod:`configs.tracking_store`),
  the description shown in the UI (``mlflow.note.content``), and ``nashlab.stopped_early``,
  ``nashlab.interrupted``, ``nashlab.resumed``, ``nashlab.pruned`` when they apply.

Lightning's own hyper-parameter logging is off (``save_hyperparameters(logger=False)``), so every config
field is a param once, flattened. A run is named ``<preset>-s<seed>-<first 6 hex of its id>`` unless the
caller names it (sweep trials do).

A run stopped by a signal ends KILLED; ``--resume`` reopens it (same run id).
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import time
from contextlib import contextmanager
from pathlib import Path

from pytorch_lightning.loggers import MLFlowLogger  # this module is imported only to train

#: run tags: why a finished run did not reach its schedule's end, what stopped a KILLED run, where a run resumed
STOPPED_EARLY, INTERRUPTED, RESUMED = "nashlab.stopped_early", "nashlab.interrupted", "nashlab.resumed"
PRUNED, ERROR = "nashlab.pruned", "nashlab.error"
#: the run's description in the MLflow UI; the ``models:/NAME/VERSION`` its value model was registered as
NOTE, REGISTERED = "mlflow.note.content", "nashlab.registered_model"

log = logging.getLogger(__name__)


def git_commit() -> str:
    """The commit of the checked-out nashlab source, ``unknown`` outside a git checkout."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent, capture_output=True,
                             text=True, timeout=5, check=True)
        return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _tags(identity) -> dict[str, str]:
    """The run's recorded identity (``nashlab.*`` and the plain game, types, method, preset) and the commit."""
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
        log_once_created(lambda: client.log_inputs(run_id, datasets=inputs))


# What a tracking store answers when two runs create the same dataset row at once (PostgreSQL, SQLite).
_CREATED_TWICE = ("UniqueViolation", "UNIQUE constraint failed", "duplicate key value")


def log_once_created(call, attempts: int = 3):
    """``call()``, retried when it lost a race to create a row another process created at the same moment:
    MLflow's ``log_inputs`` looks a dataset up and inserts it if missing, not atomically, so two workers
    starting trials on the same data at once can both insert it and one gets a unique violation. On retry
    the row exists and is only linked to the run."""
    from mlflow.exceptions import MlflowException

    for attempt in range(attempts):
        try:
            return call()
        except MlflowException as exc:
            if attempt == attempts - 1 or not any(word in str(exc) for word in _CREATED_TWICE):
                raise
            log.info("dataset created by another run at the same moment; linking it (%s)", type(exc).__name__)
            time.sleep(0.2 * (attempt + 1))


def start_tracking(config, datamodule, workdir: Path, tracking_uri: str | None, experiment: str, run_params: dict,
                   resume=None, *, identity, run_name: str | None = None, run_tags: dict | None = None,
                   params: dict | None = None):
    """An MLFlowLogger with its run created: tags (with the owner process), every config field and the run's
    budget as params, the datasets as inputs. With ``resume`` (a :class:`~training.resume.ResumePoint` of a
    tracked run) the checkpoint's own run is reopened instead: same id, RUNNING again, this process its owner."""
    from configs.loader import flatten
    from configs.tracking_store import open_tracking_store, owner_tags
    from configs.workdir import experiment_artifact_location, resolve_tracking_uri

    tracking_uri = resolve_tracking_uri(tracking_uri, workdir)
    reopen = resume is not None and resume.run_id is not None
    if reopen and tracking_uri.startswith("sqlite:///") and not Path(tracking_uri.removeprefix("sqlite:///")).exists():
        raise _not_in_store(resume, tracking_uri)  # before the open below creates an empty store
    open_tracking_store(tracking_uri)
    if reopen:
        return _reopen(resume, tracking_uri)
    preset = config.name.replace("/", "-")
    logger = MLFlowLogger(experiment_name=experiment, run_name=run_name or preset,
                          tracking_uri=tracking_uri,
                          artifact_location=experiment_artifact_location(tracking_uri, workdir),
                          tags={**_tags(identity), **owner_tags(), **(run_tags or {}),
                                NOTE: describe_run(config, identity, run_params)})
    with global_tracking_uri_kept():
        logger.experiment  # noqa: B018 - creates the run (the one global-URI change Lightning makes)
    if run_name is None:  # every run of a preset would otherwise share one name; the id is known only now
        logger.experiment.set_tag(logger.run_id, "mlflow.runName",
                                  f"{preset}-s{config.trainer.seed}-{logger.run_id[:6]}")
    params = {**flatten(config), **{f"run.{k}": str(v) for k, v in run_params.items()}, **(params or {})}
    summary = datamodule.dataset_summary()
    for role, info in summary.items():
        params[f"run.{role}_content_hash"] = info["content_hash"]
        params[f"run.{role}_trajectories"] = str(info["trajectories"])
    logger.log_hyperparams(params)
    _log_datasets(logger.experiment, logger.run_id, summary)
    return logger


@contextmanager
def global_tracking_uri_kept():
    """MLflow's global tracking URI and ``$MLFLOW_TRACKING_URI`` as they were before the block. Lightning's
    ``MLFlowLogger`` (on first use) and ``Model.log`` go through ``mlflow.set_tracking_uri``, which also writes
    the environment variable: left so, the next run of this process (a sweep's trial, a test) would resolve
    its store from the previous run's instead of its own ``--workdir``."""
    import mlflow
    from mlflow.tracking._tracking_service import utils

    saved_global, saved_env = utils._tracking_uri, os.environ.get("MLFLOW_TRACKING_URI")
    try:
        yield
    finally:
        mlflow.set_tracking_uri(saved_global)
        if saved_env is None:
            os.environ.pop("MLFLOW_TRACKING_URI", None)
        else:
            os.environ["MLFLOW_TRACKING_URI"] = saved_env


def describe_run(config, identity, run_params: dict) -> str:
    """The run's description in the MLflow UI (Markdown): what was trained, on which data, under which budget."""
    types = ",".join(identity.types) if identity.types else "-"
    data = ", ".join(f"{d.role} {d.path} ({d.trajectories} trajectories, {d.content_hash[:12]})"
                     for d in identity.training_data) or "none (self-supervised)"
    limits = [f"max_time {run_params['max_time']}" if run_params.get("max_time") else "",
              f"stop after step {run_params['stop_after_steps']}" if run_params.get("stop_after_steps") else "",
              f"resumed from {run_params['resume_from']}" if run_params.get("resume_from") else ""]
    budget = "; ".join(x for x in [f"{config.trainer.max_steps} steps", *limits] if x)
    n = identity.numerics_dict
    numerics = (f"\n\nnumerics: {'reproducible' if n.get('reproducible') == 'true' else 'not pinned'}; torch "
                f"{n.get('torch')}, {n.get('cpu_capability')} kernels, {n.get('blas')} ({n.get('mkl_branch')}), "
                f"{n.get('threads')} threads, {n.get('device')}, {n.get('cpu')}; key {n.get('key')}" if n else "")
    return (f"**{identity.method_label}** ({identity.method}) on **{identity.game}** types {types}, preset "
            f"`{identity.preset}`, seed {identity.seed}, activation {identity.activation}\n\n"
            f"data: {data}\n\nbudget: {budget}{numerics}")


def registered_model_name(identity) -> str:
    """The model registry name of a run's value model: game, types and method (``nashlab-intersection-a_a-hl``,
    ``nashlab-narrow_road-sl``); every run adds a version."""
    types = f"-{'_'.join(identity.types)}" if identity.types else ""
    return f"nashlab-{identity.game}{types}-{identity.method_label.lower()}"


def log_registered_model(tracking_uri: str, run_id: str, value_model: Path, identity, state_names) -> str:
    """Log ``value_model`` (the TorchScript file) as an MLflow pyfunc model of run ``run_id``, with a signature
    from a one-row example, and register it; returns ``models:/NAME/VERSION``. The pip requirements are given
    (torch and mlflow, pinned as installed) so that MLflow does not spend seconds inferring them."""
    import importlib.metadata

    import mlflow
    import pandas as pd
    from mlflow.models import Model, infer_signature

    from modules import mlflow_model
    from modules.mlflow_model import ARTIFACT_KEY

    example = pd.DataFrame([[0.0] * (1 + len(state_names))], columns=["t", *state_names])
    signature = infer_signature(example, pd.DataFrame({"V1": [0.0], "V2": [0.0]}))
    requirements = [f"{name}=={importlib.metadata.version(name)}" for name in ("mlflow", "torch", "pandas")]
    name = registered_model_name(identity)
    client = mlflow.MlflowClient(tracking_uri)
    run = client.get_run(run_id)
    # made here in the run's experiment: left to Model.log, the logged model goes to the fluent API's active
    # experiment (Default, whose artifacts live in ./mlruns of whatever directory the process runs in)
    logged = client.create_logged_model(experiment_id=run.info.experiment_id, name="value_model",
                                        source_run_id=run_id, params=dict(run.data.params))
    with global_tracking_uri_kept():
        mlflow.set_tracking_uri(tracking_uri)  # Model.log finds the store through the global URI only
        info = Model.log(artifact_path=None, name="value_model", model_id=logged.model_id, flavor=mlflow.pyfunc,
                         run_id=run_id, python_model=mlflow_model.__file__, artifacts={ARTIFACT_KEY: str(value_model)},
                         signature=signature, input_example=example, pip_requirements=requirements,
                         registered_model_name=name)
    return f"models:/{name}/{info.registered_model_version}"


def _register(tracking_uri: str, client, run_id: str, value_model: Path, identity, state_names) -> None:
    """Register the run's model; a store that refuses (no model registry) loses the registry entry only, not the
    trained run (its ``model/value_model.pt`` is logged already): a warning, and no ``nashlab.registered_model``."""
    from mlflow.exceptions import MlflowException

    started = time.monotonic()
    try:
        uri = log_registered_model(tracking_uri, run_id, value_model, identity, state_names)
    except MlflowException as exc:
        log.warning("run %s: the value model was not registered in the model registry (%s); its file is the "
                    "run's artifact model/value_model.pt", run_id, str(exc).splitlines()[0][:200])
        return
    client.set_tag(run_id, REGISTERED, uri)
    log.info("registered %s (%.1f s)", uri, time.monotonic() - started)


def _reopen(resume, tracking_uri: str):
    """The logger of the run ``resume`` belongs to, marked RUNNING again; refused (before anything changes)
    when that run is not in this store or is still running."""
    from mlflow.exceptions import MlflowException
    from mlflow.tracking import MlflowClient

    from configs.tracking_store import FAILED_REASON, OWNER_HOST, OWNER_PID, owner_tags

    client = MlflowClient(tracking_uri=tracking_uri)
    try:
        run = client.get_run(resume.run_id)
    except MlflowException:
        raise _not_in_store(resume, tracking_uri) from None
    if run.info.status == "RUNNING":
        owner = f"pid {run.data.tags.get(OWNER_PID, '?')} on {run.data.tags.get(OWNER_HOST, '?')}"
        raise ValueError(f"--resume: MLflow run {resume.run_id} is still RUNNING (owner {owner}); stop that "
                         "training first")
    for stale in (FAILED_REASON, STOPPED_EARLY, INTERRUPTED):
        if stale in run.data.tags:
            client.delete_tag(resume.run_id, stale)
    changed = f"; changed {', '.join(resume.changed)}" if resume.changed else ""
    for key, value in {**owner_tags(), RESUMED: f"step {resume.step} from {resume.path}{changed}"}.items():
        client.set_tag(resume.run_id, key, value)
    client.update_run(resume.run_id, status="RUNNING")
    logger = _ResumedLogger(tracking_uri=tracking_uri, run_id=resume.run_id)
    with global_tracking_uri_kept():
        logger.experiment  # noqa: B018 - first use, see global_tracking_uri_kept
    return logger


def _not_in_store(resume, tracking_uri: str) -> ValueError:
    if resume.tracking_uri and resume.tracking_uri != tracking_uri:
        hint = f"pass --tracking-uri {resume.tracking_uri} (where it was written)"
    else:
        hint = "pass the --workdir or --tracking-uri of the run that wrote it (or was that run deleted?)"
    return ValueError(f"--resume: {resume.path} belongs to MLflow run {resume.run_id}, which is not in "
                      f"{tracking_uri}; {hint}")


class _ResumedLogger(MLFlowLogger):
    """The logger of a reopened run: its params were logged when it began and MLflow params are immutable,
    so Lightning's hyper-parameter logging at fit start is skipped (an allowed cadence change is in the
    ``nashlab.resumed`` tag instead)."""

    def log_hyperparams(self, params) -> None:
        return None


def finish_tracking(logger, config, step: int, metrics: dict, checkpoint: Path, value_model: Path | None,
                    stopped_early: str | None = None, identity=None) -> None:
    """Final metrics and the artifacts: the resolved config, the checkpoint, the interchange model (also
    registered as an MLflow model when ``identity`` is given, its ``models:/`` URI in the tag
    ``nashlab.registered_model``); a run cut short by its budget is tagged ``nashlab.stopped_early``."""
    import yaml

    client, run_id = logger.experiment, logger.run_id
    logger.log_metrics(metrics, step=step)
    config_file = checkpoint.parent / "config.yaml"
    config_file.write_text(yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False))
    client.log_artifact(run_id, str(config_file))
    client.log_artifact(run_id, str(checkpoint), artifact_path="checkpoints")
    if value_model is not None:
        client.log_artifact(run_id, str(value_model), artifact_path="model")
        if identity is not None:
            _register(logger._tracking_uri, client, run_id, value_model, identity, config.game.build().state_names)
    if stopped_early:
        client.set_tag(run_id, STOPPED_EARLY, stopped_early)
    client.set_terminated(run_id, "FINISHED")


def end_tracking(logger, interrupted=None, error: BaseException | None = None) -> None:
    """A run that did not finish: KILLED with what stopped it and where it resumes (a signal) or when an
    Optuna pruner stopped it, else FAILED with the error text (tag ``nashlab.error``)."""
    import optuna

    if isinstance(error, optuna.TrialPruned):
        logger.experiment.set_tag(logger.run_id, PRUNED, str(error) or "TrialPruned")
        logger.experiment.set_terminated(logger.run_id, "KILLED")
        return
    if error is not None:
        logger.experiment.set_tag(logger.run_id, ERROR, f"{type(error).__name__}: {error}"[:4000])
    if interrupted is not None:
        resume = f"; resume from {interrupted.checkpoint}" if interrupted.checkpoint else ""
        logger.experiment.set_tag(logger.run_id, INTERRUPTED, f"{interrupted}{resume}")
        logger.experiment.set_terminated(logger.run_id, "KILLED")
    else:
        logger.experiment.set_terminated(logger.run_id, "FAILED")
