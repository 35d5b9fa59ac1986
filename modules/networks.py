"""Value networks: an MLP with a registry of activations, and the game value network around it.

:class:`MLP` is ``depth`` activated layers of ``width`` units and a linear output layer; the reference's
network (``in -> 64`` and ``3 x 64 -> 64``, all activated, then ``64 -> 1``) is ``width=64, depth=4``:
12 929 parameters for Case 1, 13 185 for Case 2.

Activations (docs/reference-protocol.md#network), each with its own weight initialisation; biases keep PyTorch's
default ``U(-1/sqrt(fan_in), 1/sqrt(fan_in))``:

* ``tanh``: Xavier-normal weights on every layer, the output layer included;
* ``relu`` and ``gelu`` (exact erf): Kaiming-normal, fan-in mode, ReLU gain, every layer;
* ``sine`` (SIREN): ``sin(omega_0 z)``; first layer ``U(-1/fan_in, 1/fan_in)``, every other layer (the
  output included) ``U(-sqrt(6/fan_in)/omega_0, sqrt(6/fan_in)/omega_0)``; ``omega_0 = 30`` by default.

**Learnable slope** (``slope_scale`` = ``n`` given; Jagtap et al.'s layer-wise adaptive activation, which the
Pontryagin Neural Operator uses): each activated layer computes ``sigma(n a z)`` with its own learnable scalar
``a``, initialised to ``1 / n`` so that the network starts as the fixed-slope one (same initial function); the
scale ``n`` makes the slope's effective learning rate ``n`` times the weights'. The slopes are parameters: the
optimiser updates them and every checkpoint holds them.

:class:`ValueNetwork` maps ``(time_to_go[N], x[N, n])`` to the *scaled* values ``s V_i`` of both players,
``[N, 2]`` (``s`` = ``output_scale``). Inside, each state component is mapped to ``[-1, 1]`` with the
game's ``hj`` box, ``2 (q - lb) / (ub - lb) - 1``; time to go enters raw, as in the reference. Two ways to
serve two players:

* ``swap`` (default, the paper's): one scalar network ``W``; ``V_1 = W(tau, x_1, x_2)`` and
  ``V_2 = W(tau, x_2, x_1)`` (own block first). Evaluated as one batch of ``2N`` rows.
* ``two_head``: ``(V_1, V_2) = W(tau, x_1, x_2)`` with two outputs.

The swap is only right when the game is symmetric under exchanging the players, ``V_2(x_1, x_2) =
V_1(x_2, x_1)``: Case 1 with equal types and Case 2. With mixed types, (a,na) or (na,a), the two players
solve different problems, so one swap network receives, for the same input ``(p, q)``, the target of "a
type-theta_1 player at p facing theta_2 at q" from player 1's rows and "a type-theta_2 player at p facing
theta_1 at q" from player 2's rows (docs/reference-protocol.md#known-bugs) and must average two different
functions; use ``two_head`` for mixed types.

Gradients: :meth:`ValueNetwork.value_and_gradients` takes one autograd pass w.r.t. the network's own
input rows (each row's gradient is its own), so both players' costates over the whole state cost one
backward pass with the swap network; gradients w.r.t. the normalised inputs are mapped back to physical
units (``* 2 / (ub - lb)``) and player 2's are put back into physical order.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import nn


class Sine(nn.Module):
    """``sin(omega_0 z)``."""

    def __init__(self, omega_0: float = 30.0):
        super().__init__()
        self.omega_0 = float(omega_0)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return torch.sin(self.omega_0 * z)


def _xavier_normal(layers: list[nn.Linear], omega_0: float) -> None:
    for layer in layers:
        nn.init.xavier_normal_(layer.weight)


def _kaiming_normal(layers: list[nn.Linear], omega_0: float) -> None:
    for layer in layers:
        nn.init.kaiming_normal_(layer.weight, a=0.0, mode="fan_in", nonlinearity="relu")


def _siren(layers: list[nn.Linear], omega_0: float) -> None:
    with torch.no_grad():
        for k, layer in enumerate(layers):
            fan_in = layer.weight.shape[1]
            bound = 1.0 / fan_in if k == 0 else math.sqrt(6.0 / fan_in) / omega_0
            layer.weight.uniform_(-bound, bound)


class LearnableSlope(nn.Module):
    """``activation(n a z)``: ``a`` a learnable scalar initialised to ``1 / n`` (so ``n a = 1`` at the start)."""

    def __init__(self, activation: nn.Module, scale: float):
        super().__init__()
        self.activation = activation
        self.scale = float(scale)
        self.slope = nn.Parameter(torch.tensor(1.0 / self.scale))

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.activation(self.scale * self.slope * z)


@dataclass(frozen=True)
class Activation:
    """An activation: its module (given ``omega_0``) and the weight initialisation it needs."""

    module: Callable[[float], nn.Module]
    initialise: Callable[[list[nn.Linear], float], None]


ACTIVATIONS: dict[str, Activation] = {
    "tanh": Activation(lambda omega_0: nn.Tanh(), _xavier_normal),
    "relu": Activation(lambda omega_0: nn.ReLU(), _kaiming_normal),
    "gelu": Activation(lambda omega_0: nn.GELU(), _kaiming_normal),
    "sine": Activation(Sine, _siren),
}


class MLP(nn.Module):
    """``depth`` activated layers of ``width`` units, then a linear layer: ``[N, in] -> [N, out]``; with
    ``slope_scale`` each activation has a learnable slope (:class:`LearnableSlope`)."""

    def __init__(self, in_features: int, out_features: int, width: int = 64, depth: int = 4,
                 activation: str = "tanh", omega_0: float = 30.0, slope_scale: float | None = None):
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"network.activation: {activation!r} is unknown; choose one of {sorted(ACTIVATIONS)}")
        kind = ACTIVATIONS[activation]
        layers: list[nn.Module] = []
        for k in range(depth):
            module = kind.module(omega_0)
            if slope_scale is not None:
                module = LearnableSlope(module, slope_scale)
            layers += [nn.Linear(in_features if k == 0 else width, width), module]
        layers.append(nn.Linear(width, out_features))
        self.layers = nn.Sequential(*layers)
        kind.initialise([m for m in self.layers if isinstance(m, nn.Linear)], omega_0)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.layers(z)


class ValueNetwork(nn.Module):
    """Scaled values of both players, ``(time_to_go[N], x[N, n]) -> s V[N, 2]`` (TorchScript-able)."""

    def __init__(self, lower: list[float], upper: list[float], player_dims: tuple[int, int], output_scale: float = 1.0,
                 players: str = "swap", width: int = 64, depth: int = 4, activation: str = "tanh",
                 omega_0: float = 30.0, slope_scale: float | None = None):
        super().__init__()
        if players not in ("swap", "two_head"):
            raise ValueError(f"network.players: {players!r} is unknown; choose 'swap' or 'two_head'")
        if players == "swap" and player_dims[0] != player_dims[1]:
            raise ValueError(f"network.players: 'swap' needs equal player state sizes, got {player_dims}; "
                             "use 'two_head'")
        n = len(lower)
        n1 = player_dims[0]
        ego_two = list(range(n1, n)) + list(range(n1))  # player 2's rows: own block first
        self.register_buffer("lower", torch.tensor(lower, dtype=torch.float32))
        self.register_buffer("span", torch.tensor(upper, dtype=torch.float32) - self.lower)
        self.register_buffer("ego_two_order", torch.tensor(ego_two, dtype=torch.long))
        self.register_buffer("physical_order", torch.argsort(self.ego_two_order))
        self.output_scale = float(output_scale)
        self.swap = players == "swap"
        self.mlp = MLP(1 + n, 1 if self.swap else 2, width, depth, activation, omega_0, slope_scale)

    def input_rows(self, time_to_go: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """Network input rows ``(tau, normalised state)``: ``[2N, 1 + n]`` (swap: player 1's rows then player
        2's, own block first) or ``[N, 1 + n]`` (two heads)."""
        z = 2.0 * (x - self.lower) / self.span - 1.0
        rows = torch.cat([time_to_go.unsqueeze(-1), z], dim=-1)
        if self.swap:
            rows = torch.cat([rows, torch.cat([time_to_go.unsqueeze(-1), z[:, self.ego_two_order]], dim=-1)], dim=0)
        return rows

    def player_values(self, out: torch.Tensor, n_points: int) -> torch.Tensor:
        """Network outputs for the input rows -> ``[N, 2]``."""
        if self.swap:
            return out[:, 0].reshape(2, n_points).t()
        return out

    def forward(self, time_to_go: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return self.player_values(self.mlp(self.input_rows(time_to_go, x)), x.shape[0])

    @torch.jit.unused
    def value_and_gradients(self, time_to_go: torch.Tensor, x: torch.Tensor, create_graph: bool = True):
        """Scaled values and their derivatives at ``N`` points.

        Returns ``value[N, 2]`` (``s V_i``), ``dvalue_dtau[N, 2]`` (``s dV_i/d tau``) and ``costate[N, 2, n]``
        (``s dV_i/dx`` in physical units and physical component order). ``create_graph`` keeps the graph for
        losses on the derivatives.
        """
        n_points = x.shape[0]
        rows = self.input_rows(time_to_go, x).detach().requires_grad_(True)
        out = self.mlp(rows)
        if self.swap:
            grad = torch.autograd.grad(out.sum(), rows, create_graph=create_graph)[0]
            dvalue_dtau = grad[:, 0].reshape(2, n_points).t()
            own, swapped = grad[:n_points, 1:], grad[n_points:, 1:]
            costate_normalised = torch.stack([own, swapped[:, self.physical_order]], dim=1)
        else:
            grads = [torch.autograd.grad(out[:, i].sum(), rows, create_graph=create_graph, retain_graph=True)[0]
                     for i in range(2)]
            dvalue_dtau = torch.stack([g[:, 0] for g in grads], dim=1)
            costate_normalised = torch.stack([g[:, 1:] for g in grads], dim=1)
        costate = costate_normalised * (2.0 / self.span)
        return self.player_values(out, n_points), dvalue_dtau, costate


class CostateNetwork(nn.Module):
    """Both players' scaled costates predicted directly (not as a gradient): a :class:`ValueNetwork`'s input rows
    ``[2N or N, 1 + n]`` -> ``s p[N, 2, n]`` (physical units, physical component order).

    An MLP of its own on the same input rows as the value network (so the same normalisation and, with ``swap``,
    the same player exchange: each row predicts its own player's costate, own block first, and player 2's is
    put back into physical order); ``n`` outputs a row with ``swap``, ``2 n`` with two heads."""

    def __init__(self, value_network: ValueNetwork, width: int = 64, depth: int = 4, activation: str = "tanh",
                 omega_0: float = 30.0, slope_scale: float | None = None):
        super().__init__()
        n = int(value_network.lower.numel())
        self.swap = value_network.swap
        self.state_dim = n
        self.register_buffer("physical_order", value_network.physical_order.clone())
        self.mlp = MLP(1 + n, n if self.swap else 2 * n, width, depth, activation, omega_0, slope_scale)

    def forward(self, rows: torch.Tensor) -> torch.Tensor:
        out = self.mlp(rows)
        if self.swap:
            n_points = rows.shape[0] // 2
            return torch.stack([out[:n_points], out[n_points:, self.physical_order]], dim=1)
        return out.reshape(rows.shape[0], 2, self.state_dim)


def build_costate_network(value_network: ValueNetwork, network_config) -> CostateNetwork:
    """A :class:`CostateNetwork` beside ``value_network``, of the same width, depth and activation."""
    return CostateNetwork(value_network, network_config.width, network_config.depth, network_config.activation,
                          network_config.sine_omega_0, network_config.slope_scale)


def build_value_network(game, network_config) -> ValueNetwork:
    """The value network of ``game`` (normalised from its ``hj`` box) as ``network_config`` describes."""
    box = game.domain("hj")
    return ValueNetwork(list(box.lower), list(box.upper), tuple(game.player_dims), network_config.output_scale,
                        network_config.players, network_config.width, network_config.depth,
                        network_config.activation, network_config.sine_omega_0, network_config.slope_scale)
