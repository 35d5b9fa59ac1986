"""On-disk ground-truth datasets: parquet shards plus ``manifest.json``.

Layout of a dataset directory ``DIR``::

    DIR/manifest.json          written last, atomically: configuration, counts, content hash
    DIR/shards/shard-00000.parquet   one shard per block of starts, each written atomically
    DIR/shards/shard-00000.json      the shard's sidecar: its starts' outcomes and content hash

Columns of every shard (one row per trajectory and time point, time since the start ``t``):
``traj_id`` (int64, global start index), ``t``, the game's state names (e.g. ``d1, v1, d2, v2``),
``costate1_<state>`` and ``costate2_<state>`` (``dV_i/d<state>``), the control names (e.g. ``u1, u2``)
and ``V1, V2`` (value = minus the cost to go). Only converged starts have rows; failed starts are listed
in the manifest with their reason.

A file is only ever created by writing ``<name>.tmp-<pid>`` and renaming it, so a reader never sees a
half-written shard; the manifest's presence marks a complete dataset.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pandas as pd

MANIFEST = "manifest.json"
FORMAT_VERSION = 1


def column_names(game) -> list[str]:
    states = list(game.state_names)
    controls = [c for names in game.control_names for c in names]
    costates = [f"costate{i}_{s}" for i in (1, 2) for s in states]
    return ["traj_id", "t", *states, *costates, *controls, "V1", "V2"]


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path = Path(path)
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def atomic_write_json(path: Path, obj) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def frame_hash(frame: pd.DataFrame) -> str:
    """sha256 of the numeric content (column names, dtypes and values), independent of parquet bytes."""
    h = hashlib.sha256()
    for name in frame.columns:
        col = np.ascontiguousarray(frame[name].to_numpy())
        h.update(name.encode())
        h.update(str(col.dtype).encode())
        h.update(col.tobytes())
    return h.hexdigest()


def write_shard(directory: Path, index: int, frame: pd.DataFrame, sidecar: dict) -> None:
    """Write shard ``index``: parquet first, then its sidecar (whose presence marks the shard done)."""
    shards = Path(directory) / "shards"
    shards.mkdir(parents=True, exist_ok=True)
    stem = shards / f"shard-{index:05d}"
    import io

    buf = io.BytesIO()
    frame.to_parquet(buf, index=False)
    atomic_write_bytes(stem.with_suffix(".parquet"), buf.getvalue())
    atomic_write_json(stem.with_suffix(".json"), {**sidecar, "index": index, "content_hash": frame_hash(frame)})


def read_shard_sidecar(directory: Path, index: int) -> dict | None:
    """The sidecar of a finished shard, or None when the shard is missing or incomplete."""
    stem = Path(directory) / "shards" / f"shard-{index:05d}"
    side, data = stem.with_suffix(".json"), stem.with_suffix(".parquet")
    if not (side.exists() and data.exists()):
        return None
    try:
        return json.loads(side.read_text())
    except json.JSONDecodeError:
        return None


def read_manifest(directory: Path) -> dict:
    path = Path(directory) / MANIFEST
    if not path.exists():
        raise FileNotFoundError(f"dataset: {directory} has no {MANIFEST}; generate it with `nashlab generate` "
                                "(an interrupted generation resumes when rerun)")
    return json.loads(path.read_text())


def load_dataset(directory: Path, verify: bool = False) -> tuple[dict, pd.DataFrame]:
    """Manifest and all rows of a complete dataset, ordered by ``traj_id`` then ``t``."""
    manifest = read_manifest(directory)
    frames = []
    for index in range(manifest["n_shards"]):
        frame = pd.read_parquet(Path(directory) / "shards" / f"shard-{index:05d}.parquet")
        if verify and frame_hash(frame) != manifest["shard_hashes"][index]:
            raise ValueError(f"dataset: shard {index} of {directory} does not match its recorded hash; regenerate it")
        frames.append(frame)
    frame = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=manifest["columns"])
    return manifest, frame


def trajectories(frame: pd.DataFrame, game) -> dict[str, np.ndarray]:
    """Arrays per trajectory on a shared grid: ``t[T]``, ``x[N, T, n]``, ``costate[N, T, 2, n]``,
    ``controls`` (list of two ``[N, T, m_i]``), ``value[N, T, 2]``, ``traj_id[N]``."""
    ids = np.unique(frame["traj_id"].to_numpy())
    n_t = len(frame) // max(len(ids), 1)
    states = list(game.state_names)

    def block(cols):
        return frame[cols].to_numpy().reshape(len(ids), n_t, len(cols))

    costate = np.stack([block([f"costate{i}_{s}" for s in states]) for i in (1, 2)], axis=2)
    controls = [block(list(names)) for names in game.control_names]
    return {
        "traj_id": ids,
        "t": frame["t"].to_numpy()[:n_t],
        "x": block(states),
        "costate": costate,
        "controls": controls,
        "value": block(["V1", "V2"]),
    }
