"""Data for a differential game: PMP ground truth and collocation points in X_HJ x the time window.

Batch entries (see :mod:`modules.problems` for the keys):

* ``supervised``: training ground-truth points, all of them every step (``data.supervised_batch: null``,
  the reference's full batch) or ``supervised_batch`` rows drawn with replacement;
* ``collocation``: ``data.collocation_points`` points uniform in the game's ``hj`` box and in time to go
  ``[0, data.time_window.value_at(step) * T]``, the last ``data.terminal_points`` at the terminal time
  (with ``data.adaptive``, part of the others from the residual-adaptive pool: :mod:`datamodules.adaptive`);
* ``starts``: ``method.rollout_starts`` states ``[N, n]`` uniform in the game's ``method.start_domain`` box
  (Pontryagin rollouts start there).

Validation entries: ``trajectories`` (held-out ground-truth trajectories: ``data.validation_share`` of
``data.dataset``, or all of ``data.validation_dataset``) and ``collocation`` (fixed points over the full
window, ``data.validation_collocation_points``).
"""

from __future__ import annotations

import numpy as np
import torch

from configs.experiment import uses_supervised
from datamodules.base import StepDataModule
from datamodules.collocation import sample_collocation, sample_rows
from datamodules.trajectories import GroundTruth, load_ground_truth, split_by_trajectory


class GameDataModule(StepDataModule):
    def __init__(self, config, game):
        super().__init__(config)
        self.game = game
        box = game.domain("hj")
        self.lower = torch.tensor(box.lower, dtype=torch.float32)
        self.upper = torch.tensor(box.upper, dtype=torch.float32)
        self.train_truth, self.validation_truth = self._ground_truth()
        if uses_supervised(config.method) and (self.train_truth is None or self.train_truth.n_trajectories == 0):
            raise ValueError(f"data.dataset: {config.method.name} needs ground-truth trajectories to train on; pass "
                             "--data DIR (a `nashlab generate` dataset) or --set data.dataset=DIR")
        # only methods that train on ground truth need its points (SSL and VH use the data for validation)
        self._train_points = (self.train_truth.points(game.horizon)
                              if self.train_truth is not None and uses_supervised(config.method) else None)
        self._on_device: dict = {}

    def _ground_truth(self) -> tuple[GroundTruth | None, GroundTruth | None]:
        data = self.config.data
        truth = load_ground_truth(data.dataset, self.game) if data.dataset else None
        if truth is not None and data.max_trajectories is not None:
            if data.max_trajectories > truth.n_trajectories:
                raise ValueError(f"data.max_trajectories: {data.max_trajectories} exceeds the {truth.n_trajectories} "
                                 f"trajectories of {data.dataset}; lower it or generate more")
            truth = truth.subset(np.argsort(truth.traj_id, kind="stable")[:data.max_trajectories])
        if data.validation_dataset:
            return truth, load_ground_truth(data.validation_dataset, self.game, "data.validation_dataset")
        if truth is None:
            return None, None
        train, validation = split_by_trajectory(truth.n_trajectories, data.validation_share, self.config.trainer.seed)
        return truth.subset(train), (truth.subset(validation) if len(validation) else None)

    def dataset_summary(self) -> dict:
        """Where the ground truth came from and how it was split (for tracking)."""
        out = {}
        for role, truth, path in (("training", self.train_truth, self.config.data.dataset),
                                  ("validation", self.validation_truth,
                                   self.config.data.validation_dataset or self.config.data.dataset)):
            if truth is not None:
                out[role] = {"path": str(path), "content_hash": truth.manifest.get("content_hash", ""),
                             "trajectories": int(truth.n_trajectories),
                             "points": int(truth.x.shape[0] * truth.x.shape[1])}
        return out

    def training_batch(self, keys, step: int, generator: torch.Generator, device: torch.device,
                       scorer=None) -> dict:
        data, batch = self.config.data, {}
        cached = self._cached(device)
        if "starts" in keys:
            method = self.config.method
            box = self.game.domain(method.start_domain)
            lower = torch.tensor(box.lower, dtype=torch.float32, device=device)
            upper = torch.tensor(box.upper, dtype=torch.float32, device=device)
            uniform = torch.rand(method.rollout_starts, lower.shape[0], generator=generator, device=device)
            batch["starts"] = lower + uniform * (upper - lower)
        if "supervised" in keys:
            batch["supervised"] = sample_rows(cached["supervised"], data.supervised_batch, generator)
        if "collocation" in keys:
            batch["collocation"] = self.collocation(step, generator, device, scorer)
        return batch

    def _cached(self, device: torch.device) -> dict:
        """The training points and the box on ``device``: moved once, kept for every later step."""
        if device not in self._on_device:
            supervised = {} if self._train_points is None else self._train_points
            self._on_device = {device: {"supervised": {k: v.to(device) for k, v in supervised.items()},
                                        "lower": self.lower.to(device), "upper": self.upper.to(device)}}
        return self._on_device[device]

    def uniform_collocation(self, n: int, n_terminal: int, window: float, generator: torch.Generator,
                            device: torch.device) -> dict:
        cached = self._cached(device)
        return sample_collocation(n, n_terminal, cached["lower"], cached["upper"], self.game.horizon, window,
                                  generator)

    def validation_points(self) -> dict:
        out = {}
        if self.validation_truth is not None:
            out["trajectories"] = self.validation_truth.points(self.game.horizon)
        n = self.config.data.validation_collocation_points
        if n:
            generator = torch.Generator().manual_seed(self.config.trainer.seed + 1)
            out["collocation"] = sample_collocation(n, 0, self.lower, self.upper, self.game.horizon, 1.0, generator)
        return out
