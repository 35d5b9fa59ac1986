"""What a trained model is: the one record written as MLflow run tags and into the exported model.

A :class:`RunIdentity` is built once from the run's config and its datamodule's dataset summary
(:meth:`RunIdentity.from_config`), and travels in three forms that are read back exactly, never guessed:

* MLflow run tags (:meth:`to_tags` / :meth:`from_tags`): ``nashlab.game``, ``nashlab.game_params`` (JSON),
  ``nashlab.types`` (``a,na``; empty when the game has none), ``nashlab.method`` (the config's method name,
  e.g. ``hybrid``), ``nashlab.preset``, ``nashlab.activation``, ``nashlab.boundary_norm`` (empty for SL),
  ``nashlab.seed``, ``nashlab.training_data`` (JSON list), ``nashlab.collocation`` (``uniform``, or ``adaptive``
  with ``data.adaptive``; absent on older runs, read as ``uniform``), ``nashlab.numerics`` (JSON: what the run
  computed with, :func:`training.reproducible.numerics`; absent on older runs, read as empty); plus the plain
  ``game``, ``types``, ``method`` and ``preset`` tags users filter on in the MLflow UI;
* JSON (:meth:`to_json` / :meth:`from_json`), stored as the TorchScript extra file ``nashlab.json`` of the
  exported interchange model;
* a Lightning checkpoint: its hyper-parameters hold the config, and ``nashlab train`` stores the dataset
  summary beside it (see :mod:`modules.export`).

No torch import here: the HTTP API validates and shows identities without loading the trainer.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

TAG_PREFIX = "nashlab."
#: the config's method names and the labels the tables use
METHOD_LABELS = {"supervised": "SL", "self_supervised": "SSL", "hybrid": "HL", "value_hardening": "VH",
                 "pontryagin": "PR"}
_FIELDS = ("game", "game_params", "types", "method", "preset", "activation", "boundary_norm", "seed",
           "training_data")
#: fields added later, with the value a record written before them has
_OPTIONAL = {"collocation": "uniform", "numerics": {}}
#: fields written as JSON in the tags
_JSON_TAGS = ("game_params", "training_data", "numerics")


@dataclass(frozen=True)
class TrainingData:
    """One dataset a run used, in one role (``training`` or ``validation``)."""

    role: str
    path: str
    content_hash: str
    trajectories: int


@dataclass(frozen=True)
class RunIdentity:
    game: str
    #: the config's game parameters, sorted by name, lists as tuples (hashable); :meth:`params` as a dict
    game_params: tuple[tuple[str, object], ...]
    types: tuple[str, ...] | None
    method: str
    preset: str
    activation: str
    boundary_norm: str | None
    seed: int
    training_data: tuple[TrainingData, ...] = ()
    #: "uniform" collocation, or "adaptive" (``data.adaptive``: residual-adaptive); a label of its own in the tables
    collocation: str = "uniform"
    #: what the run's numbers depend on beyond its config and data (torch, its CPU kernel level, BLAS and MKL's
    #: code path, threads, device, CPU, ``reproducible``, and their ``key``: runs of the same config, seed and
    #: data with equal keys should be bit-identical), as sorted pairs; :attr:`numerics_dict` as a dict; empty
    #: for a run recorded before the field, or one not from :func:`training.fit.fit`
    numerics: tuple[tuple[str, str], ...] = ()

    # ------------------------------------------------------------------------ building
    @classmethod
    def from_config(cls, config, training_data: dict | None = None, numerics: dict | None = None) -> RunIdentity:
        """The identity of a run of ``config`` (an :class:`configs.experiment.ExperimentConfig`);
        ``training_data`` is ``datamodule.dataset_summary()``: ``{role: {path, content_hash, trajectories}}``;
        ``numerics`` is :func:`training.reproducible.numerics` of the process that trained it."""
        params = dict(config.game.params)
        types = params.get("types") or getattr(config.game.build(), "types", None) or None
        return cls(game=config.game.name, game_params=_frozen_params(params),
                   types=tuple(types) if types else None, method=config.method.name, preset=config.name,
                   activation=config.network.activation, boundary_norm=getattr(config.method, "boundary_norm", None),
                   seed=int(config.trainer.seed), training_data=_training_data(training_data or {}),
                   collocation="adaptive" if getattr(config.data, "adaptive", None) is not None else "uniform",
                   numerics=_numerics(numerics or {}))

    @property
    def numerics_dict(self) -> dict[str, str]:
        return dict(self.numerics)

    @property
    def params(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self.game_params}

    @property
    def method_label(self) -> str:
        """``SL``, ``SSL``, ``HL`` or ``VH`` (the tables' names); ``SSL-adaptive`` etc. with adaptive collocation."""
        label = METHOD_LABELS.get(self.method, self.method)
        return label if self.collocation == "uniform" else f"{label}-{self.collocation}"

    def datasets(self, role: str = "training") -> list[TrainingData]:
        return [d for d in self.training_data if d.role == role]

    # ------------------------------------------------------------------------ JSON
    def to_dict(self) -> dict:
        out = asdict(self)
        out["game_params"] = self.params
        out["types"] = list(self.types) if self.types else None
        out["numerics"] = self.numerics_dict
        return out

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict) -> RunIdentity:
        missing = [k for k in _FIELDS if k not in data]
        if missing:
            raise ValueError(f"identity: {', '.join(missing)} missing; not an identity nashlab wrote")
        return cls(game=str(data["game"]), game_params=_frozen_params(data["game_params"] or {}),
                   types=tuple(data["types"]) if data["types"] else None, method=str(data["method"]),
                   preset=str(data["preset"]), activation=str(data["activation"]),
                   boundary_norm=data["boundary_norm"] or None, seed=int(data["seed"]),
                   training_data=tuple(TrainingData(role=str(d["role"]), path=str(d["path"]),
                                                    content_hash=str(d["content_hash"]),
                                                    trajectories=int(d["trajectories"]))
                                       for d in data["training_data"]),
                   collocation=str(data.get("collocation") or _OPTIONAL["collocation"]),
                   numerics=_numerics(data.get("numerics") or {}))

    @classmethod
    def from_json(cls, text: str | bytes) -> RunIdentity:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"identity: not JSON ({exc})") from None
        if not isinstance(data, dict):
            raise ValueError("identity: not a JSON object")
        try:
            return cls.from_dict(data)
        except (KeyError, TypeError) as exc:
            raise ValueError(f"identity: malformed ({type(exc).__name__}: {exc})") from None

    # ------------------------------------------------------------------------ MLflow tags
    def to_tags(self) -> dict[str, str]:
        data = self.to_dict()
        tags = {TAG_PREFIX + k: json.dumps(data[k], sort_keys=True) if k in _JSON_TAGS
                else ",".join(data[k]) if k == "types" and data[k] else "" if data[k] is None else str(data[k])
                for k in (*_FIELDS, *_OPTIONAL)}
        # the plain tags users filter on (``tags.method = 'hybrid'``) keep their names
        tags.update(game=self.game, types=tags[TAG_PREFIX + "types"], method=self.method, preset=self.preset)
        return tags

    @classmethod
    def from_tags(cls, tags: dict) -> RunIdentity | None:
        """The identity :meth:`to_tags` wrote, ``None`` when the run carries none (not a nashlab training run)."""
        if TAG_PREFIX + "game" not in tags:
            return None
        raw = {k: tags.get(TAG_PREFIX + k, "") for k in (*_FIELDS, *_OPTIONAL)}
        try:
            data = {**raw, "game_params": json.loads(raw["game_params"] or "{}"),
                    "training_data": json.loads(raw["training_data"] or "[]"),
                    "numerics": json.loads(raw["numerics"] or "{}"),
                    "types": raw["types"].split(",") if raw["types"] else None}
            return cls.from_dict(data)
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"identity: the run's {TAG_PREFIX}* tags are malformed ({exc})") from None


def _frozen_params(params: dict) -> tuple[tuple[str, object], ...]:
    return tuple(sorted((str(k), tuple(v) if isinstance(v, list | tuple) else v) for k, v in params.items()))


def _numerics(record: dict) -> tuple[tuple[str, str], ...]:
    if not isinstance(record, dict):
        raise ValueError(f"identity: numerics is not an object ({record!r})")
    return tuple(sorted((str(k), str(v)) for k, v in record.items()))


def _training_data(summary: dict) -> tuple[TrainingData, ...]:
    # paths resolved where the run started, so an evaluation from another directory still finds the manifests
    return tuple(TrainingData(role=role, path=str(Path(info["path"]).resolve()),
                              content_hash=str(info.get("content_hash") or ""),
                              trajectories=int(info.get("trajectories") or 0))
                 for role, info in sorted(summary.items()))
