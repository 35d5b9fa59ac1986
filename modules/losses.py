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
"""

from __future__ import annotations

import torch


def loss_value(value: torch.Tensor, value_target: torch.Tensor) -> torch.Tensor:
    """``sum |value - value_target|``; both ``[N, P]`` (P players)."""
    return (value - value_target).abs().sum()


def loss_costate(costate: torch.Tensor, costate_target: torch.Tensor) -> torch.Tensor:
    """``sum |costate - costate_target|``; both ``[N, P, n]``."""
    return (costate - costate_target).abs().sum()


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
