"""The interchange value model: what training exports and what ``nashlab evaluate`` accepts from anyone.

A TorchScript module with ``forward(t: [N], x: [N, n1 + n2]) -> [N, 2] = (V_1, V_2)``: time since the
start (not time to go), physical state units, values in physical units with the sign ``V = -cost``
(the network's output scale is divided out). Its attributes ``horizon``, ``state_dim`` and
``state_names`` (a comma-separated string) describe the game it was trained for.

:func:`load_value_model` accepts either such a file or a Lightning checkpoint written by ``nashlab train``
(the checkpoint's hyper-parameters hold the whole config, so the network is rebuilt from it).

What the model is travels with it (:class:`configs.identity.RunIdentity`): :func:`export_value_model` writes it
as the TorchScript extra file ``nashlab.json``; :class:`StoreTrainingData` puts the run's dataset summary
into every checkpoint under ``nashlab_training_data`` and what the run computed with (its identity's ``numerics``)
under ``nashlab_numerics`` (the config is already in its hyper-parameters).
"""

from __future__ import annotations

import copy
import warnings
import zipfile
from pathlib import Path

import pytorch_lightning as pl
import torch
from torch import nn

from modules.networks import ValueNetwork


class InterchangeValueModel(nn.Module):
    """``(t[N], x[N, n]) -> V[N, 2]`` in physical units around a trained :class:`ValueNetwork`."""

    def __init__(self, network: ValueNetwork, horizon: float, state_names: tuple[str, ...]):
        super().__init__()
        self.network = network
        self.horizon = float(horizon)
        self.state_dim = len(state_names)
        self.state_names = ",".join(state_names)

    def forward(self, t: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return self.network(self.horizon - t, x) / self.network.output_scale


def interchange_model(problem) -> torch.jit.ScriptModule:
    """A scripted, CPU, eval-mode copy of a game problem's network as the interchange model."""
    if not isinstance(getattr(problem, "network", None), ValueNetwork):
        raise ValueError("export: only differential games have an interchange value model (the toy has none)")
    network = copy.deepcopy(problem.network).cpu().eval()
    for parameter in network.parameters():
        parameter.requires_grad_(False)
    with warnings.catch_warnings():  # TorchScript is deprecated upstream but is the interchange format by design
        warnings.simplefilter("ignore", DeprecationWarning)
        return torch.jit.script(InterchangeValueModel(network, problem.game.horizon, tuple(problem.game.state_names)))


IDENTITY_FILE = "nashlab.json"
CHECKPOINT_TRAINING_DATA = "nashlab_training_data"
CHECKPOINT_NUMERICS = "nashlab_numerics"


def export_value_model(problem, path: str | Path, identity=None) -> Path:
    """Write the interchange model of ``problem`` (a learner's ``.problem``) to ``path``, with ``identity``
    (a :class:`configs.identity.RunIdentity`) as its extra file ``nashlab.json``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = interchange_model(problem)
    extra = {IDENTITY_FILE: identity.to_json()} if identity is not None else {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        model.save(str(path), _extra_files=extra)
    return path


class StoreTrainingData(pl.Callback):
    """Keeps the run's dataset summary (``datamodule.dataset_summary()``) in every checkpoint it writes, so a
    checkpoint alone says what it was trained on (evaluation's train/test overlap check reads it), and what it
    computed with (``numerics``, :func:`training.reproducible.numerics`)."""

    def __init__(self, summary: dict, numerics: dict | None = None):
        self.summary, self.numerics = summary, numerics

    def on_save_checkpoint(self, trainer, pl_module, checkpoint: dict) -> None:
        checkpoint[CHECKPOINT_TRAINING_DATA] = self.summary
        if self.numerics is not None:
            checkpoint[CHECKPOINT_NUMERICS] = self.numerics


def _is_torchscript(path: Path) -> bool:
    try:
        with zipfile.ZipFile(path) as archive:
            return any(name.endswith("/constants.pkl") or "/code/" in name for name in archive.namelist())
    except zipfile.BadZipFile:
        return False


def load_value_model(path: str | Path) -> torch.jit.ScriptModule:
    """The interchange model from a TorchScript file or a ``nashlab train`` Lightning checkpoint (CPU)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"value model: {path} does not exist")
    if _is_torchscript(path):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            return torch.jit.load(str(path), map_location="cpu")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - any unreadable file gets the same clear message
        raise ValueError(f"value model: {path} is neither a TorchScript file nor a checkpoint ({exc})") from None
    config = (checkpoint.get("hyper_parameters") or {}).get("config") if isinstance(checkpoint, dict) else None
    if config is None:
        raise ValueError(f"value model: {path} is a torch file without a nashlab config; export it with nashlab train")
    from modules.learners import learner_class

    learner = learner_class(config)(config)
    learner.load_state_dict(checkpoint["state_dict"])
    return interchange_model(learner.problem)
