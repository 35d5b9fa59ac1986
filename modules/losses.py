"""Loss terms as pure functions of tensors.

Every term is a **sum** over points (never a mean), as in the reference; the learner divides each by its
normaliser from the config and adds them up. All inputs are in the network's scaled units: values
``s V``, costates ``s dV/dx``, derivatives in time to go ``s dV/d tau`` (``s`` = output scale), so the
reference's normalisers apply unchanged.

* :func:`loss_value`: ``sum |V_hat - s V*|`` over points and players.
* :func:`loss_costate`: ``sum |lambda_hat - s lambda*|`` over points, players and every state component
  (the reference's L1 sum; the paper writes a norm).
* :func:`loss_boundary`: the terminal (Dirichlet) error ``V_hat(tau=0) - s V(T, x)``: ``l1`` sums its
  absolute values, ``l2`` is its Euclidean norm (not squared), the reference's choice in HL.
* :func:`hji_residual` / :func:`loss_hji`: the HJI residual in time to go of each player
  (docs/reference-protocol.md#conventions),
  ``r_i = dV_hat_i/dtau - s h_i(x, lambda_hat / s, u*)`` with ``h_i = lambda_i . f(x, u*) - l_i(x, u*; gamma)``
  and ``u* = game.controls(lambda_hat / s)``, the game's closed-form maximiser applied to the network's own
  de-scaled gradients; running loss at the penalty shape ``gamma`` (value hardening's current one).
  ``r_i = 0`` is ``dV/dt + lambda . f - l = 0`` since ``dV/dt = -dV/dtau``. Each player's running loss
  and dynamics use the physical player indices (docs/reference-protocol.md#conventions), so player 2's
  Hamiltonian uses its own costate.
* :func:`source_residual`: the toy's ``V' - s delta_a(x)``.
* :func:`pontryagin_targets`: the costates and values of a Pontryagin rollout, integrated backward from the
  terminal condition along given trajectories (the targets of ``loss_costate_rollout`` and
  ``loss_value_rollout``, which are :func:`loss_costate` and :func:`loss_value` of them).
"""

from __future__ import annotations

import torch


def loss_value(value: torch.Tensor, value_target: torch.Tensor, per: int | None = None) -> torch.Tensor:
    """``sum |value - value_target|``; both ``[N, P]`` (P players). ``per=G``: the sums of ``G`` equal
    consecutive groups of rows, ``[G]`` (e.g. each rollout's samples)."""
    error = (value - value_target).abs()
    return error.sum() if per is None else error.reshape(per, -1).sum(1)


def loss_costate(costate: torch.Tensor, costate_target: torch.Tensor, per: int | None = None) -> torch.Tensor:
    """``sum |costate - costate_target|``; both ``[N, P, n]``; ``per`` as in :func:`loss_value`."""
    error = (costate - costate_target).abs()
    return error.sum() if per is None else error.reshape(per, -1).sum(1)


def loss_boundary(value: torch.Tensor, terminal_value: torch.Tensor, norm: str) -> torch.Tensor:
    """Terminal-condition error of the boundary rows; ``value``, ``terminal_value`` ``[N_b, P]``.

    ``norm="l1"``: ``sum |value - terminal_value|``; ``"l2"``: ``||value - terminal_value||_2`` over all
    entries (a norm, not its square).
    """
    error = value - terminal_value
    if norm == "l1":
        return error.abs().sum()
    if norm == "l2":
        return error.square().sum().sqrt()
    raise ValueError(f"method.boundary_norm: {norm!r} is unknown; choose 'l1' or 'l2'")


def hji_residual(game, x: torch.Tensor, dvalue_dtau: torch.Tensor, costate: torch.Tensor, output_scale: float,
                 gamma: float | None = None) -> torch.Tensor:
    """HJI residual of both players in time to go, ``[N, 2]``.

    ``x[N, n]`` physical states; ``dvalue_dtau[N, 2]`` and ``costate[N, 2, n]`` in scaled units (``s dV/d tau``,
    ``s dV/dx``); ``gamma=None`` uses the game's own penalty shape.
    """
    physical_costate = costate / output_scale
    controls = game.controls(physical_costate)
    hamiltonian = game.hamiltonian(x, physical_costate, controls, gamma)
    return dvalue_dtau - output_scale * hamiltonian


def source_residual(toy, x: torch.Tensor, dvalue_dx: torch.Tensor, output_scale: float,
                    a: float | None = None) -> torch.Tensor:
    """The toy's residual ``s V' - s delta_a(x)``; ``x``, ``dvalue_dx`` ``[N, 1]`` (scaled)."""
    return dvalue_dx - output_scale * toy.source(x, a)


def loss_hji(residual: torch.Tensor) -> torch.Tensor:
    """``sum |r|`` over points and players; ``residual[N, P]``."""
    return residual.abs().sum()


def terminal_condition(game, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Pontryagin's terminal condition at ``x[N, n]``: costates ``p_i(T) = dV_i(T)/dx = -dc_i/dx`` ``[N, 2, n]``
    and values ``V_i(T) = -c_i`` ``[N, 2]``, physical units, without gradients (targets)."""
    with torch.enable_grad():
        terminal_x = x.detach().requires_grad_(True)
        terminal = game.terminal_value(terminal_x)
        costate = torch.stack([torch.autograd.grad(terminal[:, i].sum(), terminal_x, retain_graph=i == 0)[0]
                               for i in range(2)], dim=1)
    return costate.detach(), terminal.detach()


def pontryagin_targets(game, x: torch.Tensor, controls: list[torch.Tensor], dt: float,
                       gamma: float | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Backward Pontryagin costates ``[N, K+1, 2, n]`` and values ``[N, K+1, 2]`` (physical units) along
    trajectories ``x[N, K+1, n]`` driven by ``controls`` (two ``[N, K, m_i]``, held over each step).

    Terminal condition ``p_i(T) = dV_i(T)/dx = -dc_i/dx``, ``V_i(T) = -c_i``; backward in time the costate
    follows :meth:`games.base.DifferentialGame.costate_rate` (Heun's predictor-corrector, second order) and
    the value ``dV_i/dt = l_i(x, u)`` (trapezoid over each step with its held control). Nothing here carries
    gradients: these are targets.
    """
    n_steps = x.shape[1] - 1
    costate, terminal = terminal_condition(game, x[:, -1])
    # the costate equation is linear in the costates: its factors along the whole trajectory in one batch,
    # and the running losses of every step, before the (sequential) backward recursion
    jacobian, cost_gradient = game.costate_rate_terms(x, gamma)  # [N, K+1, n, n], [N, K+1, 2, n]
    step_loss = 0.5 * (game.running_loss(x[:, :-1], controls, gamma) + game.running_loss(x[:, 1:], controls, gamma))

    def rate(k, p):
        return game.costate_rate(x[:, k], p, gamma, cost_gradient=cost_gradient[:, k], drift_jacobian=jacobian[:, k])

    costates, values = [costate], [terminal.detach()]
    for k in range(n_steps - 1, -1, -1):
        late = rate(k + 1, costates[-1])
        guess = costates[-1] - dt * late
        costates.append(costates[-1] - 0.5 * dt * (late + rate(k, guess)))
        values.append(values[-1] - dt * step_loss[:, k])
    return torch.stack(costates[::-1], dim=1).detach(), torch.stack(values[::-1], dim=1).detach()
