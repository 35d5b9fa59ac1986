"""Hybrid learning (HL): supervised learning first, then supervised plus the HJI terms.

Phase 1, steps ``[0, method.supervised_steps)``: batch key ``supervised``; terms ``loss_value`` and
``loss_costate``. Phase 2: batch keys ``supervised`` and ``collocation``; terms ``loss_value`` and
``loss_costate`` (supervised points), ``loss_boundary`` (collocation points at the terminal time) and
``loss_hji`` over every row, supervised and collocation (docs/reference-protocol.md#hybrid). Both kinds of points go
through the network in one pass.
"""

from __future__ import annotations

from modules.base import ValueLearner
from modules.problems import join_points


class Hybrid(ValueLearner):
    def in_supervised_phase(self, step: int) -> bool:
        return step < self.config.method.supervised_steps

    def batch_keys(self, step: int) -> tuple[str, ...]:
        return ("supervised",) if self.in_supervised_phase(step) else ("supervised", "collocation")

    def loss_terms(self, batch: dict, step: int) -> dict:
        supervised = batch["supervised"]
        if self.in_supervised_phase(step):
            return self.supervised_terms(supervised, self.problem.evaluate(supervised))
        collocation = batch["collocation"]
        points = join_points(supervised, collocation)
        evaluation = self.problem.evaluate(points)
        n_supervised = supervised["x"].shape[0]
        terms = self.supervised_terms(supervised, evaluation.rows(slice(0, n_supervised)))
        terms["loss_boundary"] = self.boundary_term(collocation, evaluation.value[n_supervised:])
        terms["loss_hji"] = self.hji_term(points, evaluation, step)
        return terms
