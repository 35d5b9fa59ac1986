"""Data for the paper's 1-D toy (:class:`games.toy.Toy1D`, docs/reference-protocol.md#toy).

* ``supervised``: the toy's supervised points ``(x, V)`` with gradient target 0 (the reference's
  ``(-0.75, -1)`` and ``(0.25, 0)``), every step;
* ``collocation``: ``data.collocation_points`` points, the last ``data.terminal_points`` at the boundary
  ``x = 1``, the others uniform in ``[1 - w (1 - lo), 1]`` with ``w = data.time_window.value_at(step)``:
  the window grows from the boundary like the games' time window (``w = 1``: the whole domain); with
  ``data.adaptive``, part of the others from the residual-adaptive pool (:mod:`datamodules.adaptive`).

Validation: ``trajectories`` = a grid over the domain with the exact (jump) value and gradient 0 (the
point x = 0 left out), ``collocation`` = fixed uniform points for the residual.
"""

from __future__ import annotations

import torch

from datamodules.base import StepDataModule


class ToyDataModule(StepDataModule):
    def __init__(self, config, toy):
        super().__init__(config)
        self.toy = toy
        x, value = zip(*toy.supervised_points)
        self._supervised = {"x": torch.tensor(x).unsqueeze(-1), "value": torch.tensor(value).unsqueeze(-1)}
        self._supervised["costate"] = torch.zeros(len(x), 1, 1)

    def dataset_summary(self) -> dict:
        return {}

    def _collocation(self, n: int, n_terminal: int, window: float, generator: torch.Generator, device) -> dict:
        lower, boundary = self.toy.domain[0], self.toy.boundary_x
        distance = torch.rand(n, 1, generator=generator, device=device) * (window * (boundary - lower))
        if n_terminal:
            distance[n - n_terminal:] = 0.0
        return {"x": boundary - distance}

    def uniform_collocation(self, n: int, n_terminal: int, window: float, generator: torch.Generator,
                            device: torch.device) -> dict:
        return self._collocation(n, n_terminal, window, generator, device)

    def training_batch(self, keys, step: int, generator: torch.Generator, device: torch.device,
                       scorer=None) -> dict:
        batch = {}
        if "supervised" in keys:
            batch["supervised"] = {k: v.to(device) for k, v in self._supervised.items()}
        if "collocation" in keys:
            batch["collocation"] = self.collocation(step, generator, device, scorer)
        return batch

    def validation_points(self) -> dict:
        lower, upper = self.toy.domain
        x = torch.linspace(lower, upper, 200).unsqueeze(-1)  # an even count: 0 is not on the grid
        out = {"trajectories": {"x": x, "value": self.toy.exact_value(x), "costate": torch.zeros(200, 1, 1)}}
        n = self.config.data.validation_collocation_points
        if n:
            generator = torch.Generator().manual_seed(self.config.trainer.seed + 1)
            out["collocation"] = self._collocation(n, 0, 1.0, generator, "cpu")
        return out
