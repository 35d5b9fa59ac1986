"""Finding and loading the value model to evaluate, and what is known about it.

``--model`` accepts

* an interchange **TorchScript file** (``forward(t[N], x[N, n]) -> [N, 2] = (V_1, V_2)``, physical units,
  ``V = -cost``, ``t`` = time since the start). If the file carries the extra file ``nashlab.json``
  (``torch.jit.save(m, path, _extra_files={"nashlab.json": ...})``) its keys ``game``, ``types``,
  ``game_params``, ``method``, ``activation``, ``boundary_norm``, ``seed`` and ``training_data``
  (a list of ``{"path": DIR, "content_hash": H}``) describe the model;
* a **Lightning checkpoint** (``.ckpt``), turned into the interchange model by
  :func:`modules.export.load_value_model`;
* an **MLflow run id** (or ``runs:/<id>``): the run's artifact ``model/value_model.pt`` (or
  ``value_model.pt`` anywhere in the run) is downloaded, and the run's tags and params describe the model
  (see :func:`run_identity`), its dataset inputs and params name the training data (see
  :func:`training_data_of_run`).

Exported models carry the attributes ``state_names`` (comma-separated), ``state_dim`` and ``horizon``;
:func:`check_state_dimension` compares them with the game evaluated.
"""

from __future__ import annotations

import json
import logging
import re
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote, urlparse

import torch

from evaluation.closed_loop import model_dtype, prepare_model

log = logging.getLogger(__name__)

EXTRA_FILE = "nashlab.json"
ARTIFACT = "value_model.pt"
#: where runs keep it: ``nashlab train`` logs ``model/value_model.pt``; the run root is accepted too
ARTIFACT_PATHS = ("model/value_model.pt", "value_model.pt")
METHODS = {"sl": "SL", "supervised": "SL", "ssl": "SSL", "self_supervised": "SSL", "selfsupervised": "SSL",
           "hl": "HL", "hybrid": "HL", "vh": "VH", "value_hardening": "VH", "valuehardening": "VH"}
_RUN_ID = re.compile(r"^(runs:/)?([0-9a-f]{32})/?$")


@dataclass
class ModelInfo:
    """What is known about a model: where it came from and what it was trained for (``None`` = unknown)."""

    source: str
    kind: str  # "torchscript" | "checkpoint" | "mlflow"
    run_id: str | None = None
    game: str | None = None
    types: tuple[str, ...] | None = None
    game_params: dict = field(default_factory=dict)
    method: str | None = None
    activation: str | None = None
    boundary_norm: str | None = None
    seed: str | None = None
    training_data: list[dict] = field(default_factory=list)

    def identity(self) -> dict:
        return {k: getattr(self, k) for k in ("game", "types", "method", "activation", "boundary_norm", "seed")}


@dataclass
class LoadedModel:
    module: torch.nn.Module
    info: ModelInfo
    path: Path


# --------------------------------------------------------------------------- parsing helpers
def parse_types(value) -> tuple[str, ...] | None:
    """``"a,na"``, ``"a_na"``, ``"('a', 'na')"``, ``["a", "na"]`` -> ``("a", "na")``; ``None`` if none found."""
    if value is None:
        return None
    if isinstance(value, list | tuple):
        value = ",".join(map(str, value))
    found = re.findall(r"(?<![A-Za-z])(na|a)(?![A-Za-z])", str(value))
    return tuple(found) or None


def normalise_method(value) -> str | None:
    if value is None:
        return None
    key = re.sub(r"[\s-]", "_", str(value).strip().lower())
    return METHODS.get(key, str(value).strip())


def _lookup(mappings, *names):
    """First value whose key is one of ``names``, or whose last ``.``/``/`` component is (shortest key first)."""
    for name in names:
        for mapping in mappings:
            if name in mapping:
                return mapping[name]
        for mapping in mappings:
            hits = sorted((k for k in mapping if re.split(r"[./]", k)[-1] == name), key=len)
            if hits:
                return mapping[hits[0]]
    return None


def run_identity(tags: dict, params: dict) -> dict:
    """Game, types, method, activation, boundary norm and seed of a training run.

    Looked up in the tags, then the params, by exact key or by the key's last ``.``/``/`` component:
    ``game`` (or ``game.name``), ``types``, ``method``, ``activation``, ``boundary_norm``, ``seed``.
    """
    maps = (tags, params)
    game = _lookup(maps, "game", "game_name")
    if isinstance(game, str) and game.startswith("{"):
        try:
            game = json.loads(game).get("game")
        except json.JSONDecodeError:
            pass
    norm = _lookup(maps, "boundary_norm", "dirichlet_norm")
    return {
        "game": game,
        "types": parse_types(_lookup(maps, "types")),
        "method": normalise_method(_lookup(maps, "method", "method_name")),
        "activation": _lookup(maps, "activation"),
        "boundary_norm": str(norm).upper() if norm is not None else None,
        "seed": _lookup(maps, "seed"),
    }


def _local_path(uri: str) -> Path | None:
    parsed = urlparse(uri)
    if parsed.scheme in ("", "file"):
        return Path(unquote(parsed.path if parsed.scheme else uri))
    return None


def training_data_of_run(run) -> list[dict]:
    """Training datasets a run records: ``[{"path": Path | None, "content_hash": str | None, "via": ...}]``.

    Read from the run's MLflow dataset inputs (``source`` holding a local path/URI, ``digest`` the
    content hash; inputs tagged with a context other than training are skipped) and from params whose
    value is a directory holding ``manifest.json``.
    """
    found = []
    for inp in getattr(getattr(run, "inputs", None), "dataset_inputs", None) or []:
        context = {t.key: t.value for t in inp.tags}.get("mlflow.data.context", "")
        if context and not context.lower().startswith("train"):
            continue
        ds, path = inp.dataset, None
        try:
            source = json.loads(ds.source)
        except (json.JSONDecodeError, TypeError):
            source = {"uri": ds.source}
        for key in ("path", "uri", "url"):
            if isinstance(source, dict) and source.get(key):
                path = _local_path(str(source[key]))
                break
        found.append({"path": path, "content_hash": ds.digest or None, "via": f"dataset input {ds.name!r}"})
    for key, value in run.data.params.items():
        lowered = key.lower()
        if "data" in lowered and "valid" not in lowered and isinstance(value, str) and value \
                and not value.startswith("{"):
            path = _local_path(value)
            if path is not None and (path / "manifest.json").is_file():
                found.append({"path": path, "content_hash": None, "via": f"param {key!r}"})
    return found


# --------------------------------------------------------------------------- loading
def load_torchscript(path: Path, device="cpu") -> tuple[torch.nn.Module, dict]:
    """A TorchScript value model and its ``nashlab.json`` metadata (``{}`` when it has none)."""
    extra = {EXTRA_FILE: ""}
    with warnings.catch_warnings():  # TorchScript is deprecated upstream but is the interchange format
        warnings.simplefilter("ignore", DeprecationWarning)
        module = torch.jit.load(str(path), map_location=device, _extra_files=extra)
    raw = extra[EXTRA_FILE]
    meta = json.loads(raw.decode() if isinstance(raw, bytes) else raw) if raw else {}
    return module, meta


def _load_checkpoint(path: Path, device) -> torch.nn.Module:
    from modules.export import load_value_model

    return load_value_model(path).to(device)


def _checkpoint_meta(path: Path) -> dict:
    """What a ``nashlab train`` checkpoint's config says about the model (``{}`` when it says nothing)."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
        config = (ckpt.get("hyper_parameters") or {}).get("config")
        if hasattr(config, "model_dump"):
            config = config.model_dump(mode="json")
        game, method = config.get("game") or {}, config.get("method") or {}
    except Exception:  # noqa: BLE001 - not a nashlab checkpoint: nothing known
        return {}
    meta = {"game": game.get("name"), "types": (game.get("params") or {}).get("types"), "method": method.get("name"),
            "activation": (config.get("network") or {}).get("activation"),
            "boundary_norm": method.get("boundary_norm"), "seed": (config.get("trainer") or {}).get("seed")}
    dataset = (config.get("data") or {}).get("dataset")
    if dataset:
        meta["training_data"] = [{"path": dataset}]
    return meta


def _info_from_meta(info: ModelInfo, meta: dict) -> None:
    info.game = meta.get("game") or info.game
    info.types = parse_types(meta.get("types")) or info.types
    info.game_params = dict(meta.get("game_params") or info.game_params)
    for key in ("activation", "boundary_norm", "seed"):
        if meta.get(key) is not None:
            setattr(info, key, str(meta[key]).upper() if key == "boundary_norm" else meta[key])
    info.method = normalise_method(meta.get("method")) or info.method
    for item in meta.get("training_data") or []:
        path = item.get("path")
        info.training_data.append({"path": Path(path) if path else None, "content_hash": item.get("content_hash"),
                                   "via": f"{EXTRA_FILE} in the model file"})


def load_model(spec: str, tracking_uri: str | None = None, device="cpu", download_dir=None) -> LoadedModel:
    """Load ``spec`` (file path, checkpoint or MLflow run id); errors name the ``model`` field."""
    spec = str(spec)
    path = Path(spec)
    if path.exists():
        if path.is_dir():
            raise ValueError(f"model: {path} is a directory; give the value_model.pt file, a checkpoint or a run id")
        module, meta = None, None
        if path.suffix != ".ckpt":  # anything else may be either kind: TorchScript first
            try:
                module, meta = load_torchscript(path, device)
            except RuntimeError:
                pass
        info = ModelInfo(source=spec, kind="torchscript" if module is not None else "checkpoint")
        if module is None:
            try:
                module = _load_checkpoint(path, device)
            except Exception as exc:
                raise ValueError(f"model: {path} is neither a TorchScript value model nor a Lightning checkpoint "
                                 f"({type(exc).__name__}: {str(exc).splitlines()[0][:120]})") from None
            meta = _checkpoint_meta(path)  # a checkpoint of any name says what it was trained on
        _info_from_meta(info, meta)
        return LoadedModel(prepare_model(module), info, path)
    match = _RUN_ID.match(spec)
    if not match:
        raise FileNotFoundError(f"model: {spec} is neither an existing file nor an MLflow run id")
    return _load_from_run(match.group(2), tracking_uri, device, download_dir)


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


def _load_from_run(run_id: str, tracking_uri: str | None, device, download_dir) -> LoadedModel:
    from mlflow.exceptions import MlflowException
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=tracking_uri)
    try:
        run = client.get_run(run_id)
    except MlflowException:
        raise FileNotFoundError(f"model: no MLflow run {run_id} in {tracking_uri}; check --tracking-uri") from None
    local = download_value_model(client, run_id, download_dir or tempfile.mkdtemp(prefix="nashlab-model-"))
    module, meta = load_torchscript(local, device)
    ident = run_identity(run.data.tags, run.data.params)
    info = ModelInfo(source=run_id, kind="mlflow", run_id=run_id, game=ident["game"], types=ident["types"],
                     method=ident["method"], activation=ident["activation"], boundary_norm=ident["boundary_norm"],
                     seed=ident["seed"])
    _info_from_meta(info, meta)  # the file's own metadata, where present, is the more specific
    info.training_data.extend(training_data_of_run(run))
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
