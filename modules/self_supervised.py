"""Self-supervised learning (SSL): the HJI equation and its terminal condition only (DeepReach-style).

Batch keys: ``collocation`` at every step (the datamodule draws them in the expanding time window).
Terms: ``loss_boundary`` on the points at the terminal time, every step; ``loss_hji`` on all points,
except while every point sits at the terminal time (the boundary-only pre-training and the first
curriculum step), when only values are evaluated.
"""

from __future__ import annotations

from modules.base import ValueLearner


class SelfSupervised(ValueLearner):
    def batch_keys(self, step: int) -> tuple[str, ...]:
        return ("collocation",)

    def loss_terms(self, batch: dict, step: int) -> dict:
        return self.physics_terms(batch["collocation"], step)
