"""Supervised learning (SL): fit the ground truth's values and costates.

Batch keys: ``supervised`` at every step. Terms: ``loss_value`` and ``loss_costate``, every step.
"""

from __future__ import annotations

from modules.base import ValueLearner


class Supervised(ValueLearner):
    def batch_keys(self, step: int) -> tuple[str, ...]:
        return ("supervised",)

    def loss_terms(self, batch: dict, step: int) -> dict:
        points = batch["supervised"]
        return self.supervised_terms(points, self.problem.evaluate(points))
