"""On-disk ground-truth datasets: parquet shards plus ``manifest.json``.

Layout of a dataset directory ``DIR``::

    DIR/manifest.json          written last, atomically: configuration, counts, content hash
    DIR/shards/shard-00000.parquet   one shard per block of starts, each written atomically
    DIR/shards/shard-00000.json      the shard's sidecar: its starts' outcomes, content hash, and the
                                     parquet file's sha256 and row count

Columns of every shard (one row per trajectory and time point, time since the start ``t``):
``traj_id`` (int64, global start index), ``t``, the game's state names (e.g. ``d1, v1, d2, v2``),
``costate1_<state>`` and ``costate2_<state>`` (``dV_i/d<state>``), the control names (e.g. ``u1, u2``)
and ``V1, V2`` (value = minus the cost to go). Only converged starts have rows; failed starts are listed
in the manifest with their reason.

A file is only ever created by writing ``<name>.tmp-<pid>`` and renaming it, so a reader never sees a
half-written file; the manifest's presence marks a complete dataset. A file damaged afterwards (truncated,
bytes flipped, deleted) is caught by its recorded hashes: a rerun of ``nashlab generate`` regenerates the
shard, and loading the dataset refuses it with an error naming the file.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
from pathlib import Path

import numpy as np
import pandas as pd

log = logging.getLogger(__name__)

MANIFEST = "manifest.json"
FORMAT_VERSION = 1
#: a temporary file is ``<name>.tmp-<pid>``; it is never read and a rerun removes it
TMP_MARK = ".tmp-"
REGENERATE = "rerun the `nashlab generate` command that made the dataset: it regenerates damaged shards"


def column_names(game) -> list[str]:
    states = list(game.state_names)
    controls = [c for names in game.control_names for c in names]
    costates = [f"costate{i}_{s}" for i in (1, 2) for s in states]
    return ["traj_id", "t", *states, *costates, *controls, "V1", "V2"]


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``path`` as ``<name>.tmp-<pid>``, flushed to disk, then renamed over ``path``: a reader (or a
    rerun after a kill) sees the old file or the whole new one, never a part."""
    path = Path(path)
    tmp = path.with_name(f"{path.name}{TMP_MARK}{os.getpid()}")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    fd = os.open(path.parent, os.O_RDONLY)  # make the rename itself durable (a power cut could lose it)
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems cannot fsync a directory; the rename is atomic all the same
    finally:
        os.close(fd)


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


def shard_paths(directory: Path, index: int) -> tuple[Path, Path]:
    """``(parquet, sidecar)`` of shard ``index``."""
    stem = Path(directory) / "shards" / f"shard-{index:05d}"
    return stem.with_suffix(".parquet"), stem.with_suffix(".json")


def write_shard(directory: Path, index: int, frame: pd.DataFrame, sidecar: dict) -> dict:
    """Write shard ``index``: parquet first, then its sidecar (whose presence marks the shard done), which
    records the parquet file's sha256 and row count as well as the content hash; returns the sidecar."""
    data_path, side_path = shard_paths(directory, index)
    data_path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    frame.to_parquet(buf, index=False)
    data = buf.getvalue()
    atomic_write_bytes(data_path, data)
    sidecar = {**sidecar, "index": index, "content_hash": frame_hash(frame),
               "file_sha256": hashlib.sha256(data).hexdigest(), "rows": len(frame)}
    atomic_write_json(side_path, sidecar)
    return sidecar


class DamagedShard(ValueError):
    """A shard whose files do not hold what its sidecar records; ``str()`` names the file and the damage."""

    def __init__(self, path: Path, problem: str):
        self.path, self.problem = Path(path), problem
        super().__init__(f"{self.path} {problem}")


def read_shard(directory: Path, index: int) -> tuple[dict, pd.DataFrame]:
    """Sidecar and rows of shard ``index``, verified: the parquet's sha256 against the sidecar's
    ``file_sha256`` before it is parsed, then the parsed rows against its ``content_hash`` and ``rows``.

    Shards written before ``file_sha256`` was recorded are verified by the last two checks alone
    (readable, same row count, same content hash). Raises :class:`FileNotFoundError` when the sidecar
    is missing (the shard was never finished) and :class:`DamagedShard` for anything else that is wrong.
    """
    data_path, side_path = shard_paths(directory, index)
    if not side_path.exists():
        raise FileNotFoundError(f"{side_path} does not exist")
    try:
        sidecar = json.loads(side_path.read_text())
        recorded = sidecar["content_hash"]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError):
        raise DamagedShard(side_path, "is not a readable shard sidecar") from None
    if not data_path.exists():
        raise DamagedShard(data_path, f"is missing (its sidecar {side_path.name} exists)")
    data = data_path.read_bytes()
    if "file_sha256" in sidecar and hashlib.sha256(data).hexdigest() != sidecar["file_sha256"]:
        raise DamagedShard(data_path, f"is damaged: its sha256 differs from the one {side_path.name} records "
                                      f"({len(data)} bytes)")
    try:
        frame = pd.read_parquet(io.BytesIO(data))
    except Exception as exc:  # pyarrow raises several types for a damaged file; all mean the same here
        raise DamagedShard(data_path, f"is not a readable parquet file ({type(exc).__name__})") from None
    if "rows" in sidecar and len(frame) != sidecar["rows"]:
        raise DamagedShard(data_path, f"holds {len(frame)} rows, its sidecar records {sidecar['rows']}")
    if frame_hash(frame) != recorded:
        raise DamagedShard(data_path, f"does not hold the content its sidecar {side_path.name} records")
    return sidecar, frame


def read_shard_sidecar(directory: Path, index: int) -> dict | None:
    """The sidecar of shard ``index`` when it is finished and intact, else None (to be generated).
    A damaged shard is logged as a warning naming the file, and will be regenerated."""
    try:
        return read_shard(directory, index)[0]
    except FileNotFoundError:
        return None  # never finished (a kill between the parquet and its sidecar lands here too)
    except DamagedShard as exc:
        log.warning("shard %s; regenerating it", exc)
        return None


def read_manifest(directory: Path, field: str = "dataset") -> dict:
    """The manifest of a complete dataset; errors start with ``field`` (the option or key that named it)."""
    path = Path(directory) / MANIFEST
    if not path.exists():
        raise FileNotFoundError(f"{field}: {directory} has no {MANIFEST}; generate it with `nashlab generate` "
                                "(an interrupted generation resumes when rerun)")
    try:
        manifest = json.loads(path.read_text())
        if not isinstance(manifest, dict):
            raise TypeError
    except (UnicodeDecodeError, json.JSONDecodeError, TypeError):
        raise ValueError(f"{field}: {path} is not a readable manifest; rerun the `nashlab generate` command "
                         "that made the dataset to rewrite it") from None
    return manifest


def load_dataset(directory: Path, field: str = "dataset") -> tuple[dict, pd.DataFrame]:
    """Manifest and all rows of a complete dataset, ordered by ``traj_id`` then ``t``.

    Every shard is verified (see :func:`read_shard`) and must hold the content hash the manifest lists
    for it; anything else raises ``ValueError`` naming the shard file. Errors start with ``field``."""
    manifest = read_manifest(directory, field)
    try:
        n_shards, hashes = int(manifest["n_shards"]), list(manifest["shard_hashes"])
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"{field}: {Path(directory) / MANIFEST} lacks n_shards or shard_hashes; rerun the "
                         "`nashlab generate` command that made the dataset to rewrite it") from None
    if len(hashes) != n_shards:
        raise ValueError(f"{field}: {Path(directory) / MANIFEST} lists {len(hashes)} shard hashes for {n_shards} "
                         "shards; rerun the `nashlab generate` command that made the dataset to rewrite it")
    frames = []
    for index in range(n_shards):
        try:
            sidecar, frame = read_shard(directory, index)
        except (FileNotFoundError, DamagedShard) as exc:
            raise ValueError(f"{field}: shard {exc}; {REGENERATE}") from None
        if sidecar["content_hash"] != hashes[index]:
            raise ValueError(f"{field}: shard {shard_paths(directory, index)[0]} does not hold the content "
                             f"{MANIFEST} records for it; {REGENERATE}")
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
