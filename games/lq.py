"""A two-player linear-quadratic game with a closed-form Nash value, for testing the maths.

State ``x = (x1, x2)``, one scalar per player, dynamics ``x_i' = u_i`` (``u_i`` unconstrained; the box is
``+-1e9``). Running loss ``l_i = r_i u_i^2 + q_i x_i^2``, terminal loss ``c_i = s_i x_i^2``, horizon ``T = 1``;
time since the start. Value ``V_i = -(cost to go)``.

The costs and dynamics are decoupled: player i's loss depends only on ``(x_i, u_i)``. This matters
because the Pontryagin conditions give the *open-loop* Nash equilibrium, the HJI equations the
*feedback* one; with coupled costs they differ (the feedback costate equation gains the terms
``dh_i/du_j * du_j*/dx``, so PMP's cross costates ``lambda_ij`` are not the feedback value's gradient
``dV_i/dx_j``). Here ``dV_i/dx_j = 0`` for ``j != i`` under both, so the two equilibria coincide and
the closed form checks the PMP solver, the HJI residual and the learners alike.

Each player solves a scalar LQ problem: with cost to go ``J_i = P_i(t) x_i^2`` the Riccati equation is
``P' = P^2/r - q``, ``P(T) = s``. With ``c = sqrt(q r)``, ``w = sqrt(q/r)`` and ``tau = T - t``,

    P(t) = c (s + c tanh(w tau)) / (c + s tanh(w tau)),

so ``V_i = -P_i x_i^2``, ``dV_i/dx_i = -2 P_i x_i`` and the feedback control ``u_i = -P_i x_i / r_i``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from games import ops
from games.base import Box, DifferentialGame

BIG = 1e9


@dataclass(frozen=True)
class LinearQuadratic(DifferentialGame):
    q: tuple[float, float] = (1.0, 2.0)
    r: tuple[float, float] = (1.0, 0.5)
    s: tuple[float, float] = (0.5, 1.5)
    horizon: float = 1.0
    gamma: float = 5.0  # unused (no collision penalty); kept so every game takes the same parameter

    name = "lq"
    state_names = ("x1", "x2")
    player_dims = (1, 1)
    control_names = (("u1",), ("u2",))
    control_lower = ((-BIG,), (-BIG,))
    control_upper = ((BIG,), (BIG,))
    driven_states = ((0,), (0,))
    domains = {"gt": Box((-1, -1), (1, 1)), "xp": Box((-2, -2), (2, 2)), "hj": Box((-2, -2), (2, 2))}

    def __post_init__(self):
        super().__post_init__()
        for field, strict in (("q", True), ("r", True), ("s", False)):
            value = tuple(float(v) for v in getattr(self, field))
            if len(value) != 2 or not all(v > 0 if strict else v >= 0 for v in value):
                raise ValueError(f"{field}: {value!r} must be two {'positive' if strict else 'non-negative'} numbers")
            object.__setattr__(self, field, value)

    @property
    def effort_weights(self):
        return ((self.r[0],), (self.r[1],))

    def constants(self) -> dict:
        return {"game": self.name, **{f.name: getattr(self, f.name) for f in fields(self)}}

    def riccati(self, t, i: int):
        """``P_i(t)``, the cost-to-go coefficient ``J_i = P_i x_i^2`` (closed form above; needs q_i > 0)."""
        q, r, s = self.q[i], self.r[i], self.s[i]
        c, w = math.sqrt(q * r), math.sqrt(q / r)
        th = ops.namespace(t).tanh(w * (self.horizon - t))
        return c * (s + c * th) / (c + s * th)

    def value(self, t, x):
        """``V_i(t, x) = -P_i(t) x_i^2``, ``[..., 2]``; ``t`` broadcasts against ``x[..., 0]``."""
        t = ops.as_like(t, x)
        return ops.stack([-self.riccati(t, i) * x[..., i] ** 2 for i in (0, 1)], axis=-1)

    def costate(self, t, x):
        """``p_i = dV_i/dx``, ``[..., 2, 2]``: only the own component ``-2 P_i x_i`` is non-zero."""
        g1, g2 = (-2 * self.riccati(ops.as_like(t, x), i) * x[..., i] for i in (0, 1))
        return ops.stack([ops.stack([g1, 0 * g1], -1), ops.stack([0 * g2, g2], -1)], -2)

    def feedback_controls(self, t, x):
        """The Nash feedback ``u_i = -P_i(t) x_i / r_i`` (the Hamiltonian maximiser at the costate)."""
        return self.controls(self.costate(t, x))

    def drift(self, x):
        return x * 0

    def drift_jacobian(self, x):
        return np.zeros(x.shape[:-1] + (2, 2))

    def drift_curvature(self, x, p):
        return np.zeros(x.shape[:-1] + (2, 2))

    def state_cost(self, x, gamma=None):
        return ops.stack([self.q[i] * x[..., i] ** 2 for i in (0, 1)], axis=-1)

    def state_cost_derivatives(self, x, gamma=None):
        return self._quadratic_derivatives(x, self.q)

    def terminal_loss(self, x):
        return ops.stack([self.s[i] * x[..., i] ** 2 for i in (0, 1)], axis=-1)

    def terminal_derivatives(self, x):
        return self._quadratic_derivatives(x, self.s)

    def _quadratic_derivatives(self, x, weights):
        grad, hess = np.zeros(x.shape[:-1] + (2, 2)), np.zeros(x.shape[:-1] + (2, 2, 2))
        for i in (0, 1):
            grad[..., i, i], hess[..., i, i, i] = 2 * weights[i] * x[..., i], 2 * weights[i]
        return grad, hess

    def collides(self, x):
        return x[..., 0] * 0 > 1  # all False, numpy or torch

    def separation(self, x):
        return np.full(np.shape(x)[:-1], np.inf)  # no collision set
