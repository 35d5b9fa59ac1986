"""Finding and loading the value model to evaluate, and what is known about it.

``--model`` accepts

* an interchange **TorchScript file** (``forward(t[N], x[N, n]) -> [N, 2] = (V_1, V_2)``, physical units,
  ``V = -cost``, ``t`` = time since the start). ``nashlab train`` exports it with its
  :class:`configs.identity.RunIdentity` as the extra file ``nashlab.json``; a file from elsewhere without
  one is accepted, its identity unknown (``--game``/``--types`` fill in game and types);
* a **Lightning checkpoint** (``.ckpt``, or any name), turned into the interchange model by
  :func:`modules.export.load_value_model`; its identity is built from the config in its hyper-parameters and
  the dataset summary ``nashlab train`` stores beside it;
* an **MLflow run id** (or ``runs:/<id>``): the run's artifact ``model/value_model.pt`` (or
  ``value_model.pt`` anywhere in the run) is downloaded; its identity is the run's ``nashlab.*`` tags
  (:meth:`RunIdentity.from_tags`), else the downloaded file's own;
* a **registered model** ``models:/NAME/VERSION`` or ``models:/NAME@ALIAS`` (``nashlab train`` registers every
  run's model as ``nashlab-<game>-<types>-<method>``, see :mod:`training.tracking`): the version's source run,
  loaded as its run id above.

Each form is read in exactly one way; nothing is inferred from names or parameters. Exported models carry the
attributes ``state_names`` (comma-separated), ``state_dim`` and ``horizon``; :func:`check_state_dimension`
compares them with the game evaluated.
"""

from __future__ import annotations

import hashlib
import logging
import re
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch

from configs.identity import RunIdentity
from evaluation.closed_loop import model_dtype, prepare_model
from evaluation.testset import sanitise_label

log = logging.getLogger(__name__)

EXTRA_FILE = "nashlab.json"
ARTIFACT = "value_model.pt"
#: where runs keep it: ``nashlab train`` logs ``model/value_model.pt``; the run root is accepted too
ARTIFACT_PATHS = ("model/value_model.pt", "value_model.pt")
_RUN_ID = re.compile(r"^(runs:/)?([0-9a-f]{32})/?$")
_REGISTERED = re.compile(r"^models:/([^/@]+)(?:/(\d+)|@([\w-]+))/?$")


@dataclass
class ModelInfo:
    """What is known about a model: where it came from and its recorded identity (``None`` = unknown).

    ``game`` and ``types`` start as the identity's; for a model without one, ``--game``/``--types`` fill them in.
    ``key`` names the model in output directories: the run id, or the file's stem and content hash.
    """

    source: str
    kind: str  # "torchscript" | "checkpoint" | "mlflow"
    run_id: str | None = None
    identity: RunIdentity | None = None
    game: str | None = None
    types: tuple[str, ...] | None = None
    key: str = "model"

    def __post_init__(self):
        if self.identity is not None:
            self.game = self.game or self.identity.game
            self.types = self.types or self.identity.types

    @property
    def method(self) -> str | None:
        return self.identity.method_label if self.identity else None

    @property
    def training_data(self) -> list[dict]:
        """The recorded training datasets, as :func:`evaluation.testset.check_disjoint` takes them."""
        if self.identity is None:
            return []
        return [{"path": Path(d.path), "content_hash": d.content_hash or None, "via": f"{self.kind} identity"}
                for d in self.identity.datasets("training")]

    def describe(self) -> dict:
        ident = self.identity
        return {"source": self.source, "kind": self.kind, "run_id": self.run_id, "key": self.key,
                "game": self.game, "types": list(self.types) if self.types else None, "method": self.method,
                "activation": ident.activation if ident else None, "seed": ident.seed if ident else None,
                "boundary_norm": ident.boundary_norm.upper() if ident and ident.boundary_norm else None,
                "identity": ident.to_dict() if ident else None}


@dataclass
class LoadedModel:
    module: torch.nn.Module
    info: ModelInfo
    path: Path


def parse_types(value: str) -> tuple[str, ...]:
    """``"a,na"`` -> ``("a", "na")`` (the game checks the names)."""
    return tuple(part.strip() for part in str(value).split(",") if part.strip())


# --------------------------------------------------------------------------- loading
def load_torchscript(path: Path, device="cpu") -> tuple[torch.nn.Module, RunIdentity | None]:
    """A TorchScript value model and its ``nashlab.json`` identity (``None`` when it carries none)."""
    extra = {EXTRA_FILE: ""}
    with warnings.catch_warnings():  # TorchScript is deprecated upstream but is the interchange format
        warnings.simplefilter("ignore", DeprecationWarning)
        module = torch.jit.load(str(path), map_location=device, _extra_files=extra)
    raw = extra[EXTRA_FILE]
    if not raw:
        return module, None
    try:
        return module, RunIdentity.from_json(raw)
    except ValueError as exc:
        raise ValueError(f"model: {path}'s {EXTRA_FILE} is not a nashlab identity ({exc})") from None


def _checkpoint_identity(path: Path) -> RunIdentity | None:
    """A ``nashlab train`` checkpoint's identity: its hyper-parameters' config, its stored dataset summary and
    numerics."""
    from configs.loader import validate
    from modules.export import CHECKPOINT_NUMERICS, CHECKPOINT_TRAINING_DATA

    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    config = validate(ckpt["hyper_parameters"]["config"])
    summary = ckpt.get(CHECKPOINT_TRAINING_DATA)
    if summary is None and config.data.dataset:  # written before checkpoints stored it: the config's path
        summary = {"training": {"path": config.data.dataset, "content_hash": "", "trajectories": 0}}
    return RunIdentity.from_config(config, training_data=summary, numerics=ckpt.get(CHECKPOINT_NUMERICS))


def _file_key(path: Path) -> str:
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:8]
    return f"{sanitise_label(path.stem)}-{digest}"


def load_model(spec: str, tracking_uri: str | None = None, device="cpu", download_dir=None) -> LoadedModel:
    """Load ``spec`` (file path, checkpoint, MLflow run id or ``models:/`` URI); errors name the ``model`` field."""
    from modules.export import load_value_model

    spec = str(spec)
    path = Path(spec)
    if path.exists():
        if path.is_dir():
            raise ValueError(f"model: {path} is a directory; give the value_model.pt file, a checkpoint or a run id")
        module, identity = None, None
        if path.suffix != ".ckpt":  # anything else may be either kind: TorchScript first
            try:
                module, identity = load_torchscript(path, device)
            except RuntimeError:
                pass
        kind = "torchscript" if module is not None else "checkpoint"
        if module is None:
            try:
                module = load_value_model(path).to(device)
                identity = _checkpoint_identity(path)
            except Exception as exc:
                raise ValueError(f"model: {path} is neither a TorchScript value model nor a Lightning checkpoint "
                                 f"({type(exc).__name__}: {str(exc).splitlines()[0][:120]})") from None
        info = ModelInfo(source=spec, kind=kind, identity=identity, key=_file_key(path))
        return LoadedModel(prepare_model(module), info, path)
    if spec.startswith("models:/"):
        loaded = _load_from_run(registered_run_id(spec, tracking_uri), tracking_uri, device, download_dir)
        loaded.info.source = spec
        return loaded
    match = _RUN_ID.match(spec)
    if not match:
        raise FileNotFoundError(f"model: {spec} is neither an existing file, an MLflow run id nor a models:/ URI")
    return _load_from_run(match.group(2), tracking_uri, device, download_dir)


def registered_run_id(uri: str, tracking_uri: str | None) -> str:
    """The run a registered model version (``models:/NAME/VERSION`` or ``models:/NAME@ALIAS``) was logged by."""
    from mlflow.exceptions import MlflowException

    match = _REGISTERED.match(uri)
    if not match:
        raise ValueError(f"model: {uri} is not models:/NAME/VERSION or models:/NAME@ALIAS")
    name, version, alias = match.group(1), match.group(2), match.group(3)
    client = _client(uri, tracking_uri)
    try:
        found = (client.get_model_version(name, version) if version
                 else client.get_model_version_by_alias(name, alias))
    except MlflowException:
        known = ", ".join(sorted(m.name for m in client.search_registered_models(max_results=50))) or "none"
        raise FileNotFoundError(f"model: no registered model version {uri} in {tracking_uri} (registered: "
                                f"{known}); check the name, version and --tracking-uri") from None
    if not found.run_id:
        raise ValueError(f"model: {uri} was not logged by an MLflow run; give its value_model.pt file")
    return found.run_id


def download_value_model(client, run_id: str, target) -> Path:
    """The run's interchange model file, downloaded into ``target`` (``FileNotFoundError`` if it has none)."""
    target = Path(target)
    target.mkdir(parents=True, exist_ok=True)
    candidates = list(ARTIFACT_PATHS)

    def walk(path=None):
        for item in client.list_artifacts(run_id, path):
            if item.is_dir:
                walk(item.path)
            elif Path(item.path).name == ARTIFACT and item.path not in candidates:
                candidates.append(item.path)

    for attempt in range(2):
        for artifact in candidates:
            try:
                return Path(client.download_artifacts(run_id, artifact, str(target)))
            except Exception:  # noqa: BLE001 - MlflowException or OSError: try the next place
                continue
        if attempt == 0:
            candidates = []
            walk()
    raise FileNotFoundError(f"model: MLflow run {run_id} has no artifact {ARTIFACT}")


def _client(spec: str, tracking_uri: str | None):
    """The store's client; a sqlite store that does not exist is refused, not created empty."""
    from mlflow.tracking import MlflowClient

    if tracking_uri and tracking_uri.startswith("sqlite:///"):
        db = Path(tracking_uri.removeprefix("sqlite:///"))
        if not db.is_file():
            raise FileNotFoundError(f"model: {spec}: no MLflow store at {db} (nothing was trained there); pass the "
                                    "--workdir or --tracking-uri of the run")
    return MlflowClient(tracking_uri=tracking_uri)


def _load_from_run(run_id: str, tracking_uri: str | None, device, download_dir) -> LoadedModel:
    from mlflow.exceptions import MlflowException

    client = _client(run_id, tracking_uri)
    try:
        run = client.get_run(run_id)
    except MlflowException:
        raise FileNotFoundError(f"model: no MLflow run {run_id} in {tracking_uri}; check --tracking-uri") from None
    local = download_value_model(client, run_id, download_dir or tempfile.mkdtemp(prefix="nashlab-model-"))
    module, file_identity = load_torchscript(local, device)
    try:
        identity = RunIdentity.from_tags(run.data.tags) or file_identity
    except ValueError as exc:
        raise ValueError(f"model: run {run_id}: {exc}") from None
    info = ModelInfo(source=run_id, kind="mlflow", run_id=run_id, identity=identity, key=run_id)
    return LoadedModel(prepare_model(module), info, local)


def check_state_dimension(module, game, device="cpu") -> None:
    """The model must be one of ``game``'s states: its recorded ``state_dim``/``state_names``/``horizon``
    (exported models carry them) must match, and a probe on one state must return ``[1, 2]``."""
    dim, names, horizon = (getattr(module, k, None) for k in ("state_dim", "state_names", "horizon"))
    if isinstance(dim, int) and dim != game.state_dim:
        raise ValueError(f"state dimension: the model takes {dim} state components, {game.name} has "
                         f"{game.state_dim} ({', '.join(game.state_names)})")
    if isinstance(names, str) and names and tuple(names.split(",")) != tuple(game.state_names):
        raise ValueError(f"state names: the model was trained on ({names.replace(',', ', ')}), {game.name} has "
                         f"({', '.join(game.state_names)})")
    if isinstance(horizon, float) and abs(horizon - game.horizon) > 1e-9:
        raise ValueError(f"horizon: the model was trained for T = {horizon}, {game.name} has T = {game.horizon}")
    dtype = model_dtype(module)
    x = torch.as_tensor([list(game.domain(next(iter(game.domains))).lower)], dtype=dtype, device=device)
    t = torch.zeros(1, dtype=dtype, device=device)
    try:
        with torch.no_grad():
            out = module(t, x)
    except Exception as exc:  # TorchScript raises plain RuntimeErrors for shape mismatches
        first = str(exc).strip().splitlines()
        detail = next((line for line in reversed(first) if line.strip()), type(exc).__name__)[:160]
        raise ValueError(f"state dimension: the model does not accept {game.name} states of dimension "
                         f"{game.state_dim} ({', '.join(game.state_names)}): {detail}") from None
    if tuple(out.shape) != (1, 2):
        raise ValueError(f"model: output shape {tuple(out.shape)} for one {game.name} state; the interchange value "
                         "model must return [N, 2] = (V_1, V_2)")
