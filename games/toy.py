"""The paper's 1-D toy: a value with a jump, the smallest picture of the Case-1/2 difficulty.

Problem: ``V'(x) = delta(x)`` on ``[-1, 1]`` with ``V(1) = 0``. Exact solution ``V = -1`` for ``x < 0``,
``0`` for ``x > 0`` (``-1/2`` at ``x = 0``, the limit of the soft solutions below). The Dirac delta is
approximated by the Cauchy kernel ``delta_a(x) = a / (pi (x^2 + a^2))`` (the reference's SSL uses
``a = 1e-7``; value hardening anneals ``a`` from 0.5 to 1e-6). The soft problem ``V' = delta_a``,
``V(1) = 0`` is solved exactly by ``V_a(x) = (atan(x / a) - atan(1 / a)) / pi``, which tends to the
exact solution as ``a -> 0``. Supervised learning uses the two points ``(x, V) = (-0.75, -1)`` and
``(0.25, 0)`` with gradient target 0.

Not a :class:`games.base.DifferentialGame` (no players, no time); every function takes numpy arrays
or torch tensors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from games import ops

#: the reference's supervised points ``(x, V(x))``
SUPERVISED_POINTS = ((-0.75, -1.0), (0.25, 0.0))


@dataclass(frozen=True)
class Toy1D:
    domain: tuple[float, float] = (-1.0, 1.0)
    boundary_x: float = 1.0
    a: float = 1e-7

    supervised_points = SUPERVISED_POINTS

    def source(self, x, a=None):
        """``delta_a(x) = a / (pi (x^2 + a^2))``."""
        a = self.a if a is None else a
        return a / (math.pi * (x**2 + a**2))

    def exact_value(self, x):
        """``-1`` left of 0, ``0`` right of it, ``-1/2`` at 0."""
        return (ops.namespace(x).sign(x) - 1) / 2

    def soft_value(self, x, a=None):
        """The solution of ``V' = delta_a`` with ``V(boundary_x) = 0``."""
        a = self.a if a is None else a
        return (ops.namespace(x).arctan(x / a) - math.atan(self.boundary_x / a)) / math.pi
