"""What a learner needs to know about the equation it learns: evaluation, targets, residual.

A *problem* owns the value network and answers, for a batch of points, the questions every method asks:
the network's scaled values and derivatives (:class:`Evaluation`), the supervised targets, which rows sit
on the terminal boundary and what the value must be there, and the PDE residual at a penalty shape.
The four methods (one file each) are written against this interface only, so the same methods train a
differential game (:class:`GameProblem`) and the paper's 1-D toy (:class:`ToyProblem`).

Batches are dicts of tensors:

* game points: ``time_to_go[N]``, ``x[N, n]``; supervised ones add ``value[N, 2]`` and ``costate[N, 2, n]``
  (physical units);
* toy points: ``x[N, 1]``; supervised ones add ``value[N, 1]`` and ``costate[N, 1, 1]`` (``dV/dx``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from modules import losses
from modules.networks import MLP, build_value_network

#: the keys of a batch that locate a point (the rest are targets)
POINT_KEYS = ("time_to_go", "x")


@dataclass
class Evaluation:
    """Scaled network outputs at ``N`` points: ``value[N, P]``, ``costate[N, P, n]`` (``s dV/dx``) and, for
    games, ``dvalue_dtau[N, P]``; ``P`` players (1 for the toy)."""

    value: torch.Tensor
    costate: torch.Tensor
    dvalue_dtau: torch.Tensor | None = None

    def rows(self, index: slice) -> Evaluation:
        return Evaluation(self.value[index], self.costate[index],
                          None if self.dvalue_dtau is None else self.dvalue_dtau[index])


def join_points(*batches: dict) -> dict:
    """The point locations of several batches stacked into one (one network pass instead of several)."""
    keys = [k for k in POINT_KEYS if k in batches[0]]
    return {k: torch.cat([b[k] for b in batches], dim=0) for k in keys}


class GameProblem(nn.Module):
    """A :class:`games.base.DifferentialGame` learned with a :class:`~modules.networks.ValueNetwork`."""

    def __init__(self, game, network_config):
        super().__init__()
        self.game = game
        self.network = build_value_network(game, network_config)
        self.output_scale = network_config.output_scale

    @property
    def horizon(self) -> float:
        return float(self.game.horizon)

    def values(self, points: dict) -> torch.Tensor:
        """Scaled values only (no derivatives), ``[N, 2]``."""
        return self.network(points["time_to_go"], points["x"])

    def evaluate(self, points: dict, create_graph: bool = True) -> Evaluation:
        value, dvalue_dtau, costate = self.network.value_and_gradients(points["time_to_go"], points["x"],
                                                                       create_graph)
        return Evaluation(value=value, costate=costate, dvalue_dtau=dvalue_dtau)

    def value_target(self, points: dict) -> torch.Tensor:
        return self.output_scale * points["value"]

    def costate_target(self, points: dict) -> torch.Tensor:
        return self.output_scale * points["costate"]

    def boundary_mask(self, points: dict) -> torch.Tensor:
        """Rows on the terminal boundary: time to go exactly 0, ``[N]`` bool."""
        return points["time_to_go"] == 0

    def boundary_target(self, points: dict) -> torch.Tensor:
        """``s V(T, x) = -s c(x)``, ``[N, 2]``."""
        return self.output_scale * self.game.terminal_value(points["x"])

    def residual(self, points: dict, evaluation: Evaluation, gamma: float | None) -> torch.Tensor:
        return losses.hji_residual(self.game, points["x"], evaluation.dvalue_dtau, evaluation.costate,
                                   self.output_scale, gamma)


class ToyProblem(nn.Module):
    """The paper's toy ``V'(x) = delta_a(x)``, ``V(boundary_x) = 0`` (:class:`games.toy.Toy1D`); the hardening
    parameter ("gamma") is the source width ``a``."""

    def __init__(self, toy, network_config):
        super().__init__()
        self.game = toy
        lower, upper = toy.domain
        self.register_buffer("lower", torch.tensor(float(lower)))
        self.register_buffer("span", torch.tensor(float(upper - lower)))
        self.network = MLP(1, 1, network_config.width, network_config.depth, network_config.activation,
                           network_config.sine_omega_0, network_config.slope_scale)
        self.output_scale = network_config.output_scale

    @property
    def horizon(self) -> float:
        """Length of the window's range: the collocation window grows from the boundary over the domain."""
        return float(self.span)

    def value(self, x: torch.Tensor) -> torch.Tensor:
        """Scaled value ``s V(x)``, ``[N, 1]`` for ``x[N, 1]``."""
        return self.network(2.0 * (x - self.lower) / self.span - 1.0)

    def values(self, points: dict) -> torch.Tensor:
        return self.value(points["x"])

    def evaluate(self, points: dict, create_graph: bool = True) -> Evaluation:
        x = points["x"].detach().requires_grad_(True)
        value = self.value(x)
        dvalue_dx = torch.autograd.grad(value.sum(), x, create_graph=create_graph)[0]
        return Evaluation(value=value, costate=dvalue_dx.unsqueeze(-1))

    def value_target(self, points: dict) -> torch.Tensor:
        return self.output_scale * points["value"]

    def costate_target(self, points: dict) -> torch.Tensor:
        return self.output_scale * points["costate"]

    def boundary_mask(self, points: dict) -> torch.Tensor:
        return points["x"][:, 0] == self.game.boundary_x

    def boundary_target(self, points: dict) -> torch.Tensor:
        return torch.zeros_like(points["x"])  # V(boundary_x) = 0

    def residual(self, points: dict, evaluation: Evaluation, gamma: float | None) -> torch.Tensor:
        return losses.source_residual(self.game, points["x"], evaluation.costate[:, :, 0], self.output_scale, gamma)


def build_problem(config, game=None) -> GameProblem | ToyProblem:
    """The problem of an :class:`~configs.experiment.ExperimentConfig` (``game``: the config's game, already
    built, so that a caller who also needs it builds it once)."""
    from configs.experiment import TOY_GAME

    game = game if game is not None else config.game.build()
    cls = ToyProblem if config.game.name == TOY_GAME else GameProblem
    return cls(game, config.network)
