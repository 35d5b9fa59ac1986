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

**Re-drawn starts** (``method.resample_share`` > 0): a pool of ``method.resample_pool`` past starts with the
loss each had when last used. Each step keeps the first ``(1 - share) B`` of the batch's new uniform starts
and adds the ``share B`` pool starts of largest loss (deterministic: the top of the pool); after the step the
re-used starts carry their new loss and the new ones replace the pool's smallest. The pool is a module
buffer, so it is in every checkpoint and resume stays exact.

Not here yet: conditioning on game parameters (one model for every type pair).
"""

from __future__ import annotations

import torch

from games.integrate import masks, step
from modules import losses
from modules.base import ValueLearner


class PontryaginRollouts(ValueLearner):
    def __init__(self, config, game=None):
        super().__init__(config, game)
        method = self.config.method
        if method.resample_share > 0:  # buffers: saved in checkpoints, moved with the module
            n = self.problem.game.state_dim
            self.register_buffer("pool_starts", torch.zeros(method.resample_pool, n))
            self.register_buffer("pool_loss", torch.full((method.resample_pool,), -torch.inf))

    def batch_keys(self, step: int) -> tuple[str, ...]:
        return ("starts",)

    def _with_pool(self, starts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``starts`` with their last ``share`` replaced by the pool's largest-loss starts; their pool indices."""
        k = round(self.config.method.resample_share * starts.shape[0])
        known = int(torch.isfinite(self.pool_loss).sum())
        k = min(k, known)
        if k == 0:
            return starts, None
        chosen = torch.topk(self.pool_loss, k).indices
        return torch.cat([starts[:starts.shape[0] - k], self.pool_starts[chosen].to(starts.dtype)]), chosen

    def _update_pool(self, starts: torch.Tensor, loss: torch.Tensor, chosen: torch.Tensor | None) -> None:
        fresh = starts.shape[0] - (0 if chosen is None else chosen.shape[0])
        if chosen is not None:
            self.pool_loss[chosen] = loss[fresh:].to(self.pool_loss.dtype)
        fresh = min(fresh, self.pool_loss.shape[0])
        replaced = torch.topk(self.pool_loss, fresh, largest=False).indices  # the smallest (never used: -inf)
        self.pool_starts[replaced] = starts[:fresh].to(self.pool_starts.dtype)
        self.pool_loss[replaced] = loss[:fresh].to(self.pool_loss.dtype)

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
        starts, chosen = batch["starts"], None
        if self.config.method.resample_share > 0:
            starts, chosen = self._with_pool(starts)
        x, controls, time_to_go = self.rollout(starts)
        costate, value = losses.pontryagin_targets(self.problem.game, x, controls, self.rollout_dt,
                                                   self.config.method.rollout_gamma)
        n, samples = x.shape[0], x.shape[1]
        points = {"time_to_go": time_to_go.repeat(n), "x": x.reshape(n * samples, -1)}
        evaluation = self.problem.evaluate(points)
        scale = self.problem.output_scale
        costate_target = scale * costate.reshape(n * samples, 2, -1)
        value_target = scale * value.reshape(n * samples, 2)
        if self.config.method.resample_share > 0 and self.training:
            weights = self.config.method.normalisers
            per_start = (losses.loss_costate(evaluation.costate.detach(), costate_target, per=n)
                         / weights.costate_rollout.value_at(step)
                         + losses.loss_value(evaluation.value.detach(), value_target, per=n)
                         / weights.value_rollout.value_at(step))
            self._update_pool(starts, per_start, chosen)
        return {"loss_costate_rollout": losses.loss_costate(evaluation.costate, costate_target),
                "loss_value_rollout": losses.loss_value(evaluation.value, value_target)}
