"""Pontryagin rollouts (PR): learning the values from the network's own closed-loop trajectories, with no
ground truth (the idea of Zhang et al., *Pontryagin Neural Operator ...*, L4DC 2024, in nashlab's terms).

Each step:

1. **Forward**: ``method.rollout_starts`` starts (batch key ``starts``, uniform in ``method.start_domain``)
   are rolled over the horizon in ``method.rollout_steps`` steps, both players applying the Hamiltonian
   maximiser at the network's own (de-scaled) costates, held over each step, advanced by the closed loop's
   integrator (:func:`games.integrate.step`, semi-implicit).
2. **Backward**: along each trajectory, each player's costate and value are integrated backward from the
   terminal condition (:func:`modules.losses.pontryagin_targets`, Pontryagin's costate equation
   :meth:`games.base.DifferentialGame.costate_rate`, the same one the PMP solver integrates). The costate
   equation feels the gradient of the collision penalty (at ``method.rollout_gamma``, the game's own shape
   by default), which uniform HJI collocation rarely samples where it matters.
3. **Loss**: ``loss_costate_rollout`` = ``sum |s dV_hat/dx - s p|`` and ``loss_value_rollout`` =
   ``sum |V_hat - s V|`` over every rollout sample, each divided by its normaliser.

**What carries gradients.** Only the network's evaluation in step 3. The trajectories (step 1) and the
backward costates and values (step 2) are *targets*, computed without gradients: differentiating through
them would ask the network to move its trajectories toward its own predictions as well as its predictions
toward the trajectories (a second, unstable route that rewards self-consistency of a wrong policy). With
targets held, one step is a fitted policy-evaluation step: the network learns the Pontryagin costate of
the policy it currently induces; as it does, the policy changes and the targets move. A fixed point
satisfies both the network's feedback law and Pontryagin's necessary conditions along its own trajectories
(open-loop conditions, as for the PMP ground truth).

Not here yet: re-drawing starts toward where this loss is large (the paper's sampler), and conditioning on
game parameters (one model for every type pair).
"""

from __future__ import annotations

import torch

from games.integrate import masks, step
from modules import losses
from modules.base import ValueLearner


class PontryaginRollouts(ValueLearner):
    def batch_keys(self, step: int) -> tuple[str, ...]:
        return ("starts",)

    @property
    def rollout_dt(self) -> float:
        return self.problem.horizon / self.config.method.rollout_steps

    def rollout(self, starts: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor], torch.Tensor]:
        """The network's closed loop from ``starts[N, n]``: ``x[N, K+1, n]``, held controls (two ``[N, K, m_i]``)
        and the time to go of every sample ``[K+1]``; no gradients."""
        game, scale, dt = self.problem.game, self.problem.output_scale, self.rollout_dt
        n_steps = self.config.method.rollout_steps
        time_to_go = self.problem.horizon - dt * torch.arange(n_steps + 1, dtype=starts.dtype, device=starts.device)
        x, states, held = starts, [starts], []
        state_masks = masks(game, starts)
        for k in range(n_steps):
            points = {"time_to_go": time_to_go[k].expand(x.shape[0]), "x": x}
            costate = self.problem.evaluate(points, create_graph=False).costate.detach() / scale
            controls = [u.detach() for u in game.controls(costate)]
            x = step(game, x, controls, dt, masks_=state_masks).detach()
            held.append(controls)
            states.append(x)
        controls = [torch.stack([u[i] for u in held], dim=1) for i in range(2)]
        return torch.stack(states, dim=1), controls, time_to_go

    def loss_terms(self, batch: dict, step: int) -> dict:
        x, controls, time_to_go = self.rollout(batch["starts"])
        costate, value = losses.pontryagin_targets(self.problem.game, x, controls, self.rollout_dt,
                                                   self.config.method.rollout_gamma)
        n, samples = x.shape[0], x.shape[1]
        points = {"time_to_go": time_to_go.repeat(n), "x": x.reshape(n * samples, -1)}
        evaluation = self.problem.evaluate(points)
        scale = self.problem.output_scale
        return {"loss_costate_rollout": losses.loss_costate(evaluation.costate,
                                                            scale * costate.reshape(n * samples, 2, -1)),
                "loss_value_rollout": losses.loss_value(evaluation.value, scale * value.reshape(n * samples, 2))}
