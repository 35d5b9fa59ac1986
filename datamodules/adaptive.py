"""Residual-adaptive collocation: part of each batch drawn where the current network's PDE residual is large.

With ``data.adaptive`` set (:class:`configs.experiment.AdaptiveConfig`), the ``n - n_terminal`` non-terminal
collocation points of a step are split: ``floor(share * (n - n_terminal))`` rows come from a *pool*, the
rest are the uniform ones of :mod:`datamodules.collocation`, and the ``n_terminal`` rows at the terminal
time are unchanged. The pool is

* ``pool_points`` candidates drawn uniformly (the datamodule's own uniform sampler, so in X_HJ x the time
  window of the step it is built at), scored by the learner's ``|residual|`` summed over players
  (:meth:`modules.base.ValueLearner.collocation_scores`: no parameter graph, in chunks, on the device);
* rebuilt on the first step of every block ``[k * refresh_steps, (k + 1) * refresh_steps)`` that draws
  adaptive points: at ``k * refresh_steps`` itself unless that step draws no collocation points (HL's
  supervised phase) or sits in the boundary-only pre-training (window 0, every point at the terminal time);
* drawn from with replacement, row ``j`` with probability ``w_j / sum w`` where ``w_j = (r_j / max r) ** power``
  (``torch.multinomial`` with the datamodule's generator).

The time window only grows (:class:`configs.schedules.TimeWindow`), so a pool built at step ``b`` lies inside
the window of every later step of its block: no adaptive point lies beyond ``window * T``. The part of the
window opened since ``b`` is covered by the uniform rows until the next rebuild.

Determinism: the pool is a function of (the step it is built at, the generator's state then, the network's
weights then), and both it and that step travel in the checkpoint (:meth:`AdaptivePool.state_dict`), so a
resumed run draws exactly the batches an uninterrupted one draws. Nothing here counts steps: which pool is
current is decided from the global step alone.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

#: draw(n, n_terminal, generator) -> points: the datamodule's uniform sampler at the current window and device
UniformDraw = Callable[[int, int, torch.Generator], dict]
#: scorer(points, step) -> [N] non-negative residual magnitudes (the learner's collocation_scores)
Scorer = Callable[[dict, int], torch.Tensor]


def adaptive_rows(settings, n: int, n_terminal: int) -> int:
    """How many of a step's ``n`` collocation points (``n_terminal`` of them terminal) come from the pool."""
    if settings is None:
        return 0
    return math.floor(settings.share * (n - n_terminal))


class AdaptivePool:
    """The scored candidates of the current refresh block; empty until the first step that needs them."""

    def __init__(self, settings):
        self.settings = settings
        self.built_at: int | None = None
        self.points: dict[str, torch.Tensor] | None = None
        self.weights: torch.Tensor | None = None

    def block_start(self, step: int) -> int:
        return step - step % self.settings.refresh_steps

    def is_current(self, step: int) -> bool:
        """Whether the pool was built inside ``step``'s refresh block."""
        return self.built_at is not None and self.block_start(self.built_at) == self.block_start(step)

    def rebuild(self, step: int, candidates: dict[str, torch.Tensor], scores: torch.Tensor) -> None:
        scores = scores.detach().reshape(-1)
        first = next(iter(candidates.values()))
        if scores.shape[0] != first.shape[0]:
            raise ValueError(f"data.adaptive: the scorer gave {scores.shape[0]} scores for {first.shape[0]} "
                             f"candidates")
        if not torch.isfinite(scores).all():
            raise FloatingPointError(f"data.adaptive: the network's residual is not finite at step {step} (the run "
                                     f"diverged); lower the learning rate or resume from an earlier checkpoint")
        self.points = {k: v.detach() for k, v in candidates.items()}
        self.weights = pool_weights(scores, self.settings.power)
        self.built_at = step

    def draw(self, n: int, generator: torch.Generator) -> dict[str, torch.Tensor]:
        """``n`` pool rows with replacement, row ``j`` with probability ``w_j / sum w``."""
        index = torch.multinomial(self.weights, n, replacement=True, generator=generator)
        return {k: v[index] for k, v in self.points.items()}

    def to(self, device: torch.device) -> AdaptivePool:
        if self.weights is not None and self.weights.device != torch.device(device):
            self.points = {k: v.to(device) for k, v in self.points.items()}
            self.weights = self.weights.to(device)
        return self

    # ------------------------------------------------------------------------ checkpoint
    def state_dict(self) -> dict:
        if self.built_at is None:
            return {}
        return {"built_at": self.built_at, "points": {k: v.cpu() for k, v in self.points.items()},
                "weights": self.weights.cpu()}

    def load_state_dict(self, state: dict) -> None:
        if not state:
            self.built_at, self.points, self.weights = None, None, None
            return
        self.built_at = int(state["built_at"])
        self.points = dict(state["points"])
        self.weights = state["weights"]


def pool_weights(scores: torch.Tensor, power: float) -> torch.Tensor:
    """``(r / max r) ** power`` (all ones when every residual is 0): proportional to ``r ** power`` without
    overflow, and the largest weight is 1, so the sum is never 0."""
    top = scores.max()
    if not top > 0:
        return torch.ones_like(scores)
    return (scores / top).pow(power)


def mixed_collocation(settings, pool: AdaptivePool | None, n: int, n_terminal: int, step: int, window: float,
                      uniform: UniformDraw, scorer: Scorer | None, generator: torch.Generator,
                      device: torch.device) -> dict[str, torch.Tensor]:
    """A step's collocation points: uniform rows, then the pool's rows, then the terminal rows.

    With no adaptive rows (``data.adaptive`` unset, ``share`` 0, or the boundary-only window 0) this is
    ``uniform(n, n_terminal, generator)`` exactly, drawing the same random numbers.
    """
    n_pool = adaptive_rows(settings, n, n_terminal) if window > 0 else 0
    if n_pool == 0:
        return uniform(n, n_terminal, generator)
    pool.to(device)
    if not pool.is_current(step):
        if scorer is None:
            raise ValueError("data.adaptive: scoring the pool needs the learner's residual; pass "
                             "scorer=learner.collocation_scores to training_batch")
        candidates = uniform(settings.pool_points, 0, generator)
        pool.rebuild(step, candidates, scorer(candidates, step))
    base = uniform(n - n_pool, n_terminal, generator)
    extra = pool.draw(n_pool, generator)
    split = n - n_pool - n_terminal
    return {k: torch.cat([base[k][:split], extra[k], base[k][split:]]) for k in base}
