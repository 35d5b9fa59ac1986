"""Value hardening (VH): self-supervised learning while the collision penalty hardens.

Batch keys and terms: those of :class:`~modules.self_supervised.SelfSupervised`; the running loss inside
``loss_hji`` uses the penalty shape ``method.hardening_gamma.value_at(step)`` (the toy: the source width).
One continuous run is the reference's warm start with the optimiser state kept across gamma steps.
"""

from __future__ import annotations

from modules.self_supervised import SelfSupervised


class ValueHardening(SelfSupervised):
    def hardening_gamma(self, step: int) -> float:
        return self.config.method.hardening_gamma.value_at(step)
