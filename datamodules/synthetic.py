"""Synthetic datasets in the ground-truth format: real layout and sizes, made-up trajectories.

For benchmarks at the reference's point counts and for tests of the data plumbing, where solving 1 000
boundary-value problems would cost more than the thing being measured. States move at their initial
drift from starts in X_GT; values and costates are smooth functions of time with noise. The manifest
says ``"synthetic": true``. Never train a model you mean to evaluate on these.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pandas as pd

from games.pmp import dataset as ds


def write_synthetic_dataset(directory: str | Path, game, n_trajectories: int, dt: float = 0.1, seed: int = 0,
                            shard_size: int = 250) -> dict:
    """Write ``n_trajectories`` trajectories on the grid ``0, dt, ..., T`` to ``directory``; returns the manifest."""
    directory = Path(directory)
    rng = np.random.default_rng(seed)
    time = np.linspace(0.0, game.horizon, round(game.horizon / dt) + 1)
    starts = game.sample("gt", n_trajectories, rng)
    n, steps, dim = n_trajectories, len(time), game.state_dim
    x = starts[:, None, :] + time[None, :, None] * game.drift(starts)[:, None, :]
    value = -(1.0 + rng.random((n, 1, 2))) * (game.horizon - time)[None, :, None] - game.terminal_loss(x)
    costate = rng.normal(size=(n, steps, 2, dim))
    controls = game.controls(costate)
    columns = {"traj_id": np.repeat(np.arange(n), steps), "t": np.tile(time, n)}
    columns.update({name: x[..., k].reshape(-1) for k, name in enumerate(game.state_names)})
    for i in (0, 1):
        columns.update({f"costate{i + 1}_{name}": costate[:, :, i, k].reshape(-1)
                        for k, name in enumerate(game.state_names)})
    for u, names in zip(controls, game.control_names):
        columns.update({name: u[..., k].reshape(-1) for k, name in enumerate(names)})
    columns.update({"V1": value[..., 0].reshape(-1), "V2": value[..., 1].reshape(-1)})
    frame = pd.DataFrame(columns)[ds.column_names(game)]
    hashes = []
    for index, start in enumerate(range(0, n, shard_size)):
        shard = frame[(frame["traj_id"] >= start) & (frame["traj_id"] < start + shard_size)].reset_index(drop=True)
        ds.write_shard(directory, index, shard, {"n_starts": int(shard["traj_id"].nunique()), "synthetic": True})
        hashes.append(ds.frame_hash(shard))
    manifest = {"format_version": ds.FORMAT_VERSION, "synthetic": True, "game": game.name,
                "types": list(game.types), "constants": game.constants(), "state_names": list(game.state_names),
                "columns": ds.column_names(game), "dt": dt, "n_time": steps, "n_shards": len(hashes),
                "shard_hashes": hashes, "content_hash": hashlib.sha256("".join(hashes).encode()).hexdigest(),
                "counts": {"requested": n, "converged": n, "failed": 0}}
    ds.atomic_write_json(directory / ds.MANIFEST, manifest)
    return manifest
