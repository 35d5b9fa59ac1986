"""Helpers of the evaluation tests: tiny TorchScript value models and hand-made datasets."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from configs.identity import RunIdentity, TrainingData
from games.pmp import dataset as ds


class SwapMLP(torch.nn.Module):
    """A small swap-symmetric interchange value model: ``V_i = net(t, x_i, x_-i) * scale``, ``[N, 2]``."""

    def __init__(self, n1: int, width: int = 16, scale: float = 10.0):
        super().__init__()
        self.n1 = n1
        self.scale = scale
        self.net = torch.nn.Sequential(torch.nn.Linear(2 * n1 + 1, width), torch.nn.Tanh(),
                                       torch.nn.Linear(width, width), torch.nn.Tanh(), torch.nn.Linear(width, 1))

    def forward(self, t: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        own = torch.cat([t[:, None], x], dim=1) / 50.0
        swapped = torch.cat([t[:, None], x[:, self.n1:], x[:, :self.n1]], dim=1) / 50.0
        return torch.cat([self.net(own), self.net(swapped)], dim=1) * self.scale


class LinearSpeedValue(torch.nn.Module):
    """``V_1 = c1 * x[:, i1]``, ``V_2 = c2 * x[:, i2]``: constant costates, for hand-computed beliefs."""

    def __init__(self, c1: float, c2: float, i1: int = 1, i2: int = 3):
        super().__init__()
        self.c1, self.c2, self.i1, self.i2 = c1, c2, i1, i2

    def forward(self, t: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return torch.stack([self.c1 * x[:, self.i1], self.c2 * x[:, self.i2]], dim=1) + 0.0 * t[:, None]


class LQValue(torch.nn.Module):
    """TorchScript wrapper of the LQ game's closed-form value ``V_i = -P_i(t) x_i^2``."""

    def __init__(self, q: list[float], r: list[float], s: list[float], horizon: float):
        super().__init__()
        self.q, self.r, self.s, self.horizon = q, r, s, horizon

    def forward(self, t: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        cols = []
        for i in range(2):
            c = (self.q[i] * self.r[i]) ** 0.5
            w = (self.q[i] / self.r[i]) ** 0.5
            th = torch.tanh(w * (self.horizon - t))
            p = c * (self.s[i] + c * th) / (c + self.s[i] * th)
            cols.append(-p * x[:, i] ** 2)
        return torch.stack(cols, dim=1)


class ZeroValue(torch.nn.Module):
    """``V = 0``: zero costates, so both players coast at constant speed."""

    def forward(self, t: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return torch.zeros(x.shape[0], 2, dtype=x.dtype) + 0.0 * x[:, :2] + 0.0 * t[:, None]


def scripted(module: torch.nn.Module) -> torch.jit.ScriptModule:
    with warnings.catch_warnings():  # TorchScript is deprecated upstream but is the interchange format
        warnings.simplefilter("ignore", DeprecationWarning)
        return torch.jit.script(module.eval())


def tiny_model(game, seed: int = 0, width: int = 16) -> torch.jit.ScriptModule:
    torch.manual_seed(seed)
    return scripted(SwapMLP(game.player_dims[0], width))


def identity(game: str = "intersection", types: str | None = "a,a", method: str = "supervised", seed: int = 0,
             training: tuple = (), activation: str = "tanh", boundary_norm: str | None = None) -> RunIdentity:
    """A run identity as ``nashlab train`` records it; ``training`` = ``(path, content_hash)`` pairs."""
    data = tuple(TrainingData("training", str(path), digest, 1) for path, digest in training)
    return RunIdentity(game=game, game_params=(("types", tuple(types.split(","))),) if types else (),
                       types=tuple(types.split(",")) if types else None, method=method, preset="test",
                       activation=activation, boundary_norm=boundary_norm, seed=seed, training_data=data)


def save_model(module, path: Path, ident: RunIdentity | None = None) -> Path:
    """A TorchScript file, with ``ident`` as its ``nashlab.json`` as ``nashlab train`` exports it."""
    extra = {"nashlab.json": ident.to_json()} if ident else {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.jit.save(module, str(path), _extra_files=extra)
    return path


def write_dataset(directory: Path, game, t, x, value, controls, domain: str = "gt", seed: int = 0) -> dict:
    """A dataset in the :mod:`games.pmp.dataset` format from given arrays (``x[N, T, n]``, ``value[N, T, 2]``,
    ``controls`` two ``[N, T, m_i]``; costates zero), with a manifest like ``nashlab generate`` writes."""
    directory = Path(directory)
    N, T, n = x.shape
    cols = {"traj_id": np.repeat(np.arange(N), T), "t": np.tile(np.asarray(t, float), N)}
    for k, name in enumerate(game.state_names):
        cols[name] = x[..., k].reshape(-1)
    for i in (1, 2):
        for name in game.state_names:
            cols[f"costate{i}_{name}"] = np.zeros(N * T)
    for i, names in enumerate(game.control_names):
        for k, name in enumerate(names):
            cols[name] = np.asarray(controls[i])[..., k].reshape(-1)
    cols["V1"], cols["V2"] = value[..., 0].reshape(-1), value[..., 1].reshape(-1)
    frame = pd.DataFrame(cols)[ds.column_names(game)]
    ds.write_shard(directory, 0, frame, {"outcomes": []})
    sidecar = ds.read_shard_sidecar(directory, 0)
    manifest = {"format_version": ds.FORMAT_VERSION, "game": game.name, "types": list(getattr(game, "types", ())),
                "constants": json.loads(json.dumps(game.constants())), "state_names": list(game.state_names),
                "columns": ds.column_names(game), "domain": domain, "seed": seed, "dt": float(t[1] - t[0]),
                "n_time": T, "n_shards": 1, "shard_hashes": [sidecar["content_hash"]],
                "content_hash": sidecar["content_hash"], "initial_states": x[:, 0, :].tolist()}
    ds.atomic_write_json(directory / ds.MANIFEST, manifest)
    return manifest
