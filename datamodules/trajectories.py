"""Ground-truth (PMP) trajectories from a ``nashlab generate`` dataset, as training points.

Each saved row ``(t, x, costate_1, costate_2, V_1, V_2)`` of a trajectory becomes one point with time to
go ``tau = T - t`` computed per row (the reference reversed the whole concatenated time row, which is only
right when every trajectory has the same uniform grid; docs/reference-protocol.md#known-bugs). Train and validation
sets are split by trajectory, never by point, so no validation trajectory leaks into training through its
neighbours.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from games.pmp.dataset import load_dataset, trajectories


@dataclass(frozen=True)
class GroundTruth:
    """Per-trajectory arrays: ``time[T]`` (since the start), ``x[N, T, n]``, ``value[N, T, 2]``,
    ``costate[N, T, 2, n]``, ``traj_id[N]``; plus the dataset's manifest."""

    manifest: dict
    time: np.ndarray
    x: np.ndarray
    value: np.ndarray
    costate: np.ndarray
    traj_id: np.ndarray

    @property
    def n_trajectories(self) -> int:
        return len(self.traj_id)

    def subset(self, index: np.ndarray) -> GroundTruth:
        return GroundTruth(self.manifest, self.time, self.x[index], self.value[index], self.costate[index],
                           self.traj_id[index])

    def points(self, horizon: float, dtype=torch.float32) -> dict[str, torch.Tensor]:
        """All rows as points: ``time_to_go[M]``, ``x[M, n]``, ``value[M, 2]``, ``costate[M, 2, n]``,
        ``M = N T``."""
        n, steps = self.x.shape[:2]
        time_to_go = np.broadcast_to(horizon - self.time, (n, steps))
        arrays = {"time_to_go": time_to_go.reshape(-1), "x": self.x.reshape(n * steps, -1),
                  "value": self.value.reshape(n * steps, 2),
                  "costate": self.costate.reshape(n * steps, *self.costate.shape[2:])}
        return {k: torch.tensor(np.asarray(v), dtype=dtype) for k, v in arrays.items()}


def _canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, default=str)


def load_ground_truth(directory: str | Path, game, field: str = "data.dataset") -> GroundTruth:
    """Read (and verify) a dataset and check that it was generated for ``game`` (same name and constants);
    errors start with ``field``, the config key that named the directory."""
    manifest, frame = load_dataset(Path(directory), field)
    saved = json.loads(_canonical(manifest.get("constants") or {}))
    wanted = json.loads(_canonical(game.constants()))
    differ = sorted(k for k in set(saved) | set(wanted) if saved.get(k) != wanted.get(k))
    if manifest.get("game") != game.name or differ:
        detail = ", ".join(f"{k} {saved.get(k)!r} there, {wanted.get(k)!r} here" for k in differ)
        raise ValueError(f"{field}: {directory} holds {manifest.get('game')} ground truth that does not match the "
                         f"config's {game.name} ({detail or 'another game'}); generate a matching dataset or fix "
                         "game.params")
    if frame.empty:
        raise ValueError(f"{field}: {directory} holds no converged trajectory; regenerate it")
    n_trajectories = frame["traj_id"].nunique()
    if len(frame) % n_trajectories or frame.groupby("traj_id")["t"].size().nunique() != 1:
        raise ValueError(f"{field}: the trajectories of {directory} are not on one shared time grid; "
                         "regenerate it with `nashlab generate` (uniform --dt)")
    arrays = trajectories(frame, game)
    return GroundTruth(manifest, arrays["t"], arrays["x"], arrays["value"], arrays["costate"], arrays["traj_id"])


def split_by_trajectory(n_trajectories: int, validation_share: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices of training and validation trajectories: a seeded permutation, ``round(share * N)`` held out
    (at least one when the share is positive and there are two or more trajectories)."""
    order = np.random.default_rng(seed).permutation(n_trajectories)
    n_validation = round(validation_share * n_trajectories)
    if validation_share > 0 and n_trajectories >= 2:
        n_validation = min(max(n_validation, 1), n_trajectories - 1)
    return np.sort(order[n_validation:]), np.sort(order[:n_validation])
