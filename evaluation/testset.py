"""Test sets: ground-truth datasets written by ``nashlab generate``, or bare starts from a CSV.

A ground-truth test set is a dataset directory (``manifest.json`` + parquet shards, see
:mod:`games.pmp.dataset`), normally generated on the 0.02 s grid (``--dt 0.02``, 151 samples) with a seed
that no training set uses. Its manifest names the game, its constants and types, the domain and the seed;
evaluation rebuilds the game from it, so the closed loop, the collision test and the ground truth always
refer to the same game.

**Disjointness.** A test set must not share starts with the model's training data. The training data of
a model are its recorded identity's (:class:`configs.identity.RunIdentity`, the same for a run id, a
checkpoint and an exported ``value_model.pt``; see :mod:`evaluation.models`). Each such dataset's manifest
lists its ``initial_states``; a test start equal to one of them (to 1e-6 in every component), or a test set
whose content hash equals a training dataset's, makes :func:`check_disjoint` refuse unless forced. Training
data that cannot be read, and models that record none (foreign TorchScript files), are reported as
unverified, not refused.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from games.pmp import dataset as ds
from games.registry import make_game

log = logging.getLogger(__name__)


@dataclass
class TestSet:
    """Starts ``[N, n]`` of one game, with their ground truth when there is one.

    ``gt`` (``None`` for bare starts) is :func:`games.pmp.dataset.trajectories` output: ``t[T]``,
    ``x[N, T, n]``, ``costate[N, T, 2, n]``, ``controls`` (two ``[N, T, m_i]``), ``value[N, T, 2]``.
    ``label`` names the test set in metric keys (``eval/<label>/...``): the manifest's domain by default.
    """

    __test__ = False  # not a pytest test class

    game: object
    label: str
    starts: np.ndarray
    traj_id: np.ndarray
    gt: dict | None = None
    manifest: dict | None = None
    path: Path | None = None
    content_hash: str | None = None
    selection: str = "all"

    def describe(self) -> dict:
        m = self.manifest or {}
        return {"label": self.label, "path": str(self.path) if self.path else None, "n": int(len(self.starts)),
                "selection": self.selection,
                "game": self.game.name, "types": list(getattr(self.game, "types", ()) or ()),
                "domain": m.get("domain"), "seed": m.get("seed"), "dt": m.get("dt"),
                "content_hash": self.content_hash, "has_ground_truth": self.gt is not None}


def sanitise_label(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", str(label)) or "test"


def game_from_manifest(manifest: dict, **overrides):
    """The game a dataset was generated for (its recorded constants), with optional ``overrides``."""
    constants = dict(manifest.get("constants") or {})
    name = manifest.get("game") or constants.get("game")
    if not isinstance(name, str):
        raise ValueError("test: the manifest names no game; regenerate the test set with `nashlab generate`")
    constants.pop("game", None)
    params = {k: tuple(v) if isinstance(v, list) else v for k, v in constants.items()}
    if manifest.get("types") and "types" not in params:
        params["types"] = tuple(manifest["types"])
    params.update(overrides)
    return make_game(name, **params)


def load_test_set(path, label: str | None = None, **game_overrides) -> TestSet:
    """A ground-truth test set from a dataset directory; errors name the ``test`` field."""
    path = Path(path)
    if not path.is_dir():
        raise FileNotFoundError(f"test: {path} is not a dataset directory (generate one with `nashlab generate`)")
    manifest, frame = ds.load_dataset(path, "test")  # verified: a damaged shard is refused, naming the file
    game = game_from_manifest(manifest, **game_overrides)
    if frame.empty:
        raise ValueError(f"test: {path} holds no converged trajectory")
    missing = [c for c in ds.column_names(game) if c not in frame.columns]
    if missing:
        raise ValueError(f"test: {path} lacks column(s) {', '.join(missing)} of {game.name}")
    gt = ds.trajectories(frame, game)
    n_traj, n_t = gt["x"].shape[:2]
    if n_traj * n_t != len(frame) or not np.allclose(frame["t"].to_numpy().reshape(n_traj, n_t), gt["t"]):
        raise ValueError(f"test: {path} does not hold every trajectory on one shared time grid")
    return TestSet(game=game, label=sanitise_label(label or manifest.get("domain") or "test"),
                   starts=gt["x"][:, 0, :].copy(), traj_id=gt["traj_id"], gt=gt, manifest=manifest, path=path,
                   content_hash=manifest.get("content_hash"))


def select(test: TestSet, collision_free: bool = False, limit: int | None = None) -> TestSet:
    """The starts whose ground truth does not collide (``collision_free``; the paper's Case-2 test set is
    "600 collision-free trajectories"), then the first ``limit`` of them, in ``traj_id`` order."""
    keep = np.ones(len(test.starts), dtype=bool)
    notes = []
    if collision_free:
        if test.gt is None:
            raise ValueError("collision-free: needs a ground-truth test set (--test), not bare starts")
        keep &= ~np.asarray(test.game.collides(test.gt["x"])).any(axis=-1)
        notes.append("collision-free ground truth")
    index = np.flatnonzero(keep)
    if limit is not None:
        if limit < 1 or limit > len(index):
            raise ValueError(f"limit: {limit} starts requested, the test set has {len(index)} "
                             f"{'collision-free ' if collision_free else ''}starts")
        index = index[:limit]
        notes.append(f"first {limit}")
    if len(index) == len(test.starts):
        return test
    gt = None
    if test.gt is not None:
        gt = {k: (v if k == "t" else [c[index] for c in v] if k == "controls" else v[index])
              for k, v in test.gt.items()}
    return TestSet(game=test.game, label=test.label, starts=test.starts[index], traj_id=test.traj_id[index], gt=gt,
                   manifest=test.manifest, path=test.path, content_hash=test.content_hash,
                   selection=", ".join(notes))


def starts_from_csv(path, game, label: str | None = None) -> TestSet:
    """Bare starts (no ground truth) from a CSV whose columns are the game's state names."""
    from games.pmp.generate import read_initial_states

    starts = np.asarray(read_initial_states(path, game), dtype=float)
    game.check_starts(starts, "initial-states")  # a start outside the game's physical domain (a negative speed)
    return TestSet(game=game, label=sanitise_label(label or "initial_states"), starts=starts,
                   traj_id=np.arange(len(starts)), path=Path(path))


def check_compatible(test: TestSet, info) -> None:
    """The model's recorded game and types must be the test set's; a mismatch names the field."""
    if info.game and info.game != test.game.name:
        raise ValueError(f"game: the model was trained on {info.game} but the test set {test.path} is of "
                         f"{test.game.name}")
    test_types = tuple(getattr(test.game, "types", ()) or ())
    if info.types and test_types and tuple(info.types) != test_types:
        raise ValueError(f"types: the model was trained for types {','.join(info.types)} but the test set "
                         f"{test.path} is of types {','.join(test_types)}")


def _keys(starts) -> set:
    return {tuple(row) for row in np.round(np.asarray(starts, dtype=float), 6)}


def check_disjoint(test: TestSet, training_data: list[dict], force: bool = False) -> dict:
    """Refuse (``ValueError``) a test set sharing starts with the training data unless ``force``.

    Returns ``{"shared_starts", "checked": [dirs], "unverified": [what], "forced"}`` for the summary.
    """
    report = {"shared_starts": 0, "checked": [], "unverified": [], "forced": bool(force)}
    test_keys = _keys(test.starts)
    offenders = []
    seen = set()
    for item in training_data:
        path, digest = item.get("path"), item.get("content_hash")
        key = str(Path(path).resolve()) if path else digest
        if key in seen:
            continue
        seen.add(key)
        if digest and test.content_hash and len(digest) >= 16 and test.content_hash.startswith(digest):
            report["shared_starts"] = max(report["shared_starts"], len(test_keys))
            offenders.append(f"{path or digest} (the same dataset)")
            continue
        if path is None or not (Path(path) / ds.MANIFEST).is_file():
            report["unverified"].append(str(path or digest or item.get("via")))
            continue
        train_starts = ds.read_manifest(path).get("initial_states") or []
        shared = len(test_keys & _keys(train_starts)) if train_starts else 0
        report["checked"].append(str(path))
        if shared:
            report["shared_starts"] = max(report["shared_starts"], shared)
            offenders.append(f"{path} ({shared} shared)")
    if not training_data:
        report["unverified"].append("the model records no training data")
    if report["unverified"]:
        log.warning("test-set disjointness not verified for: %s", "; ".join(report["unverified"]))
    if offenders and not force:
        raise ValueError(f"test: {report['shared_starts']} of {len(test_keys)} test starts are in the model's "
                         f"training data: {', '.join(offenders)}; use a test set generated with another seed, "
                         "or pass --force")
    return report
