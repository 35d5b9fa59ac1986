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

**The authors' further ingredients**, each off by default and on by a preset field (``intersection/pr-pno-fast``
has them all on; ``sweeps/specs/pr-ingredients.yaml`` turns each off in turn):

* **HJI terms** (``method.normalisers.hji`` and ``.boundary``): the HJI residual on collocation points of the
  time window (``data.collocation_points``, ``data.terminal_points`` of them at t = T, ``data.time_window`` the
  curriculum) and the terminal value error, the terms of SSL (:meth:`ValueLearner.physics_terms`), beside the
  rollout terms; batch keys ``starts`` and ``collocation``.
* **Terminal pre-training** (``method.pretrain_steps``): steps ``[0, pretrain_steps)`` fit only the terminal
  value (``loss_boundary``) and the terminal costate ``dV(T)/dx = -dc/dx`` (``loss_boundary_costate``) on the
  collocation points at t = T; batch key ``collocation``, no rollouts. Keep ``data.time_window.start_step`` at
  or after it so that the points are terminal.
* **Residual re-drawn starts** (``method.residual_resample``): the current starts are a module buffer; at each
  refresh those whose HJI residual (summed over the players, at the start time) is at or above their mean stay,
  in their order, and the first new uniform starts of the batch fill the rest. Draw them over the whole state
  domain with ``method.start_domain: hj``.
* **Fitted targets** (``method.target_refresh_steps`` = K): rollouts and their targets are drawn every K steps
  and fitted for K gradient steps (policy iteration: evaluate the policy, then improve it); the targets are
  module buffers.

* **Costate head** (``method.costate_head``): a separate network predicts both players' costates
  (:class:`modules.networks.CostateNetwork`, on the value network's input rows, the same width, depth and
  activation). It drives the rollouts, and wherever a costate is fitted to a target (the rollout targets, the
  terminal costate of the pre-training) the head is what is fitted; the value's gradient is fitted to the head
  (``loss_costate_consistency``, the head detached, so the head learns from Pontryagin's targets alone). The
  value network stays the product: closed-loop evaluation and the exported model act on its gradient.
* **Learnable activation slope** is a network field (``network.slope_scale``, :mod:`modules.networks`).

Everything a step carries over to the next (pool, current starts, targets) is a buffer and the head is a
module, so they are in every checkpoint and resume stays exact. Not here yet: conditioning on game parameters
(one model for every type pair).
"""

from __future__ import annotations

import torch

from games.integrate import masks, step
from modules import losses
from modules.base import ValueLearner
from modules.networks import build_costate_network


class PontryaginRollouts(ValueLearner):
    def __init__(self, config, game=None):
        super().__init__(config, game)
        method = self.config.method
        n, starts = self.problem.game.state_dim, method.rollout_starts
        self.costate_network = (build_costate_network(self.problem.network, self.config.network)
                                if method.costate_head else None)
        # buffers: saved in checkpoints, moved with the module
        if method.resample_share > 0:
            self.register_buffer("pool_starts", torch.zeros(method.resample_pool, n))
            self.register_buffer("pool_loss", torch.full((method.resample_pool,), -torch.inf))
        if method.residual_resample:
            self.register_buffer("current_starts", torch.zeros(starts, n))
            self.register_buffer("current_drawn", torch.tensor(False))
        if method.target_refresh_steps > 1:
            rows = starts * (method.rollout_steps + 1)
            self.register_buffer("fitted_time_to_go", torch.zeros(rows))
            self.register_buffer("fitted_x", torch.zeros(rows, n))
            self.register_buffer("fitted_costate", torch.zeros(rows, 2, n))
            self.register_buffer("fitted_value", torch.zeros(rows, 2))
            self.register_buffer("fitted_step", torch.tensor(-1))  # the step they were drawn at (-1: none yet)

    def in_pretraining(self, step: int) -> bool:
        return step < self.config.method.pretrain_steps

    def batch_keys(self, step: int) -> tuple[str, ...]:
        if self.in_pretraining(step):
            return ("collocation",)
        return ("starts", "collocation") if self.config.method.hji else ("starts",)

    def _residual_starts(self, fresh: torch.Tensor, step: int) -> torch.Tensor:
        """The starts of this refresh: the current ones whose HJI residual is at or above their mean, then the
        first of ``fresh[B, n]`` for the rest (all of ``fresh`` the first time); kept as the current starts."""
        if not bool(self.current_drawn):
            chosen = fresh
        else:
            current = self.current_starts.to(fresh.dtype)
            points = {"time_to_go": torch.full_like(current[:, 0], self.problem.horizon), "x": current}
            residual = self.collocation_scores(points, step)
            kept = current[residual >= residual.mean()]
            chosen = torch.cat([kept, fresh[:fresh.shape[0] - kept.shape[0]]])
        self.current_starts.copy_(chosen)
        self.current_drawn.fill_(True)
        return chosen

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

    def head_costate(self, points: dict) -> torch.Tensor:
        """The costate head's scaled costates ``s p[N, 2, n]`` at ``points``."""
        return self.costate_network(self.problem.network.input_rows(points["time_to_go"], points["x"]))

    def costate_terms(self, points: dict, evaluation, target: torch.Tensor, term: str) -> dict:
        """``term``: the costate error against ``target[N, 2, n]`` (scaled): the value gradient's, or with the head
        the head's, and then ``loss_costate_consistency``, the value gradient against the (detached) head."""
        if self.costate_network is None:
            return {term: losses.loss_costate(evaluation.costate, target)}
        predicted = self.head_costate(points)
        return {term: losses.loss_costate(predicted, target),
                "loss_costate_consistency": losses.loss_costate(evaluation.costate, predicted.detach())}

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
            if self.costate_network is None:
                costate = self.problem.evaluate(points, create_graph=False).costate.detach() / scale
            else:
                with torch.no_grad():
                    costate = self.head_costate(points) / scale
            controls = [u.detach() for u in game.controls(costate)]
            x = step(game, x, controls, dt, masks_=state_masks).detach()
            held.append(controls)
            states.append(x)
        controls = [torch.stack([u[i] for u in held], dim=1) for i in range(2)]
        return torch.stack(states, dim=1), controls, time_to_go

    def loss_terms(self, batch: dict, step: int) -> dict:
        if self.in_pretraining(step):
            return self.terminal_terms(batch["collocation"])
        terms = self.rollout_terms(batch["starts"], step)
        if self.config.method.hji:
            terms.update(self.physics_terms(batch["collocation"], step))
        return terms

    def terminal_terms(self, points: dict) -> dict:
        """``loss_boundary`` and ``loss_boundary_costate``: value and costate at the rows of ``points`` at t = T."""
        mask = self.problem.boundary_mask(points)
        terminal = {k: v[mask] for k, v in points.items()}
        evaluation = self.problem.evaluate(terminal)
        costate, _value = losses.terminal_condition(self.problem.game, terminal["x"])
        return {"loss_boundary": self.boundary_term(terminal, evaluation.value),
                **self.costate_terms(terminal, evaluation, self.problem.output_scale * costate,
                                     "loss_boundary_costate")}

    def _targets(self, starts: torch.Tensor, step: int):
        """Rollouts from ``starts`` (after re-drawing) and their targets: ``(points, costate_target[R, 2, n],
        value_target[R, 2], starts, chosen)``, scaled, ``R`` = starts x (rollout steps + 1)."""
        method, chosen = self.config.method, None
        if method.residual_resample:
            starts = self._residual_starts(starts, step)
        if method.resample_share > 0:
            starts, chosen = self._with_pool(starts)
        x, controls, time_to_go = self.rollout(starts)
        costate, value = losses.pontryagin_targets(self.problem.game, x, controls, self.rollout_dt,
                                                   method.rollout_gamma)
        n, samples = x.shape[0], x.shape[1]
        points = {"time_to_go": time_to_go.repeat(n), "x": x.reshape(n * samples, -1)}
        scale = self.problem.output_scale
        return points, scale * costate.reshape(n * samples, 2, -1), scale * value.reshape(n * samples, 2), \
            starts, chosen

    def _fitted(self, starts: torch.Tensor, step: int):
        """The targets of ``step``: new every ``method.target_refresh_steps`` steps, else those kept in the buffers;
        ``(points, costate_target, value_target, drawn)``, ``drawn`` = ``(starts, chosen)`` when new, else None."""
        every = self.config.method.target_refresh_steps
        if every > 1 and 0 <= int(self.fitted_step) and step - int(self.fitted_step) < every:
            dtype = starts.dtype
            points = {"time_to_go": self.fitted_time_to_go.to(dtype), "x": self.fitted_x.to(dtype)}
            return points, self.fitted_costate.to(dtype), self.fitted_value.to(dtype), None
        points, costate_target, value_target, drawn, chosen = self._targets(starts, step)
        if every > 1:
            self.fitted_time_to_go.copy_(points["time_to_go"])
            self.fitted_x.copy_(points["x"])
            self.fitted_costate.copy_(costate_target)
            self.fitted_value.copy_(value_target)
            self.fitted_step.fill_(step)
        return points, costate_target, value_target, (drawn, chosen)

    def rollout_terms(self, starts: torch.Tensor, step: int) -> dict:
        """``loss_costate_rollout`` and ``loss_value_rollout`` over every sample of the step's rollouts."""
        points, costate_target, value_target, drawn = self._fitted(starts, step)
        evaluation = self.problem.evaluate(points)
        terms = self.costate_terms(points, evaluation, costate_target, "loss_costate_rollout")
        if self.config.method.resample_share > 0 and self.training and drawn is not None:
            weights, (drawn_starts, chosen) = self.config.method.normalisers, drawn
            n = drawn_starts.shape[0]
            with torch.no_grad():
                fitted = evaluation.costate if self.costate_network is None else self.head_costate(points)
            per_start = (losses.loss_costate(fitted.detach(), costate_target, per=n)
                         / weights.costate_rollout.value_at(step)
                         + losses.loss_value(evaluation.value.detach(), value_target, per=n)
                         / weights.value_rollout.value_at(step))
            self._update_pool(drawn_starts, per_start, chosen)
        return {**terms, "loss_value_rollout": losses.loss_value(evaluation.value, value_target)}
