"""Case 1 with the player types as part of the state: one value over every type pair (parametric Case 1).

State ``x = (d1, v1, theta1, d2, v2, theta2)``: each player's block is its distance [m], speed [m/s] and
type ``theta`` (1 = aggressive ``a``, 5 = non-aggressive ``na``; any value between), which never changes
(``theta' = 0``, no control). Everything else is :mod:`games.intersection` with ``theta_i`` read from the
state instead of fixed: the windows ``sigma(d; theta)``, ``penalty`` shared or per player, the terminal
loss, the collision box (the reference's type-a box). So a value network on this state is conditioned on
the types, and ``nashlab generate`` over a domain whose ``theta`` ranges are ``[1, 5]`` is ground truth over
the type range. Horizon 3 s, time since the start, ``V_i = -(cost to go)``. Domains: ``gt``/``xp``/``hj``
with ``theta`` in ``[1, 5]``, and ``gt-a-a``, ``gt-a-na``, ``gt-na-a``, ``gt-na-na`` (and ``xp-...``) with the
types fixed, for per-configuration test sets. At fixed types the values and the ``(d, v)`` costates are
Case 1's (tested); the ``theta`` costates are ``dV_i/dtheta``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from games import ops
from games.base import Box, DifferentialGame
from games.intersection import THETA, Intersection

_D, _V, _T = (0, 3), (1, 4), (2, 5)  # the d, v and theta indices of the two players


def _domains() -> dict[str, Box]:
    out = {}
    for name, (lo, hi) in {"gt": ((15, 18), (20, 25)), "xp": ((15, 18), (30, 25)), "hj": ((15, 15), (105, 32))}.items():
        out[name] = Box((*lo, 1.0, *lo, 1.0), (*hi, 5.0, *hi, 5.0))
        if name != "hj":
            for t1 in THETA:
                for t2 in THETA:
                    a, b = THETA[t1], THETA[t2]
                    out[f"{name}-{t1}-{t2}"] = Box((*lo, a, *lo, b), (*hi, a, *hi, b))
    return out


@dataclass(frozen=True)
class IntersectionTypes(DifferentialGame):
    gamma: float = 5.0
    penalty: str = "shared"
    R: float = 70.0
    L: float = 3.0
    W: float = 1.5
    b: float = 1e4
    alpha: float = 1e-6
    vbar: float = 18.0
    horizon: float = 3.0

    name = "intersection_types"
    state_names = ("d1", "v1", "theta1", "d2", "v2", "theta2")
    player_dims = (3, 3)
    control_names = (("u1",), ("u2",))
    control_lower = ((-5.0,), (-5.0,))
    control_upper = ((10.0,), (10.0,))
    effort_weights = ((1.0,), (1.0,))
    driven_states = ((1,), (1,))
    projection = (0, 3)
    distances = (0, 3)
    physical_bounds = {"v1": (0.0, math.inf, DifferentialGame.NO_REVERSING),
                       "v2": (0.0, math.inf, DifferentialGame.NO_REVERSING),
                       "theta1": (1.0, 5.0, "a type lies between a (theta 1) and na (theta 5)"),
                       "theta2": (1.0, 5.0, "a type lies between a (theta 1) and na (theta 5)")}
    domains = _domains()
    # the windows and their sigmoids are Case 1's, with theta an array (read from the state) or a number
    window = Intersection.window
    _sigma = Intersection._sigma

    def __post_init__(self):
        super().__post_init__()
        if self.penalty not in ("shared", "per_player"):
            raise ValueError(f"penalty: {self.penalty!r} is unknown; choose one of ('shared', 'per_player')")

    def constants(self) -> dict:
        keys = ("gamma", "penalty", "R", "L", "W", "b", "alpha", "vbar", "horizon")
        return {"game": self.name, **{k: getattr(self, k) for k in keys}}

    def _factors(self):
        """Per player: ((d index, theta index or a fixed theta), ...) of its two window factors."""
        if self.penalty == "shared":
            return (((0, 2), (3, 5)), ((0, 2), (3, 5)))
        return (((0, 2), (3, 1.0)), ((3, 5), (0, 1.0)))

    def _theta(self, x, t):
        return x[..., t] if isinstance(t, int) else t

    def drift(self, x):
        zero = x[..., 1] * 0
        return ops.stack([x[..., 1], zero, zero, x[..., 4], zero, zero], axis=-1)

    def drift_jacobian(self, x):
        jac = np.zeros(x.shape[:-1] + (6, 6))
        jac[..., 0, 1] = jac[..., 3, 4] = 1.0
        return jac

    def drift_curvature(self, x, p):
        return np.zeros(x.shape[:-1] + (6, 6))

    def state_cost(self, x, gamma=None):
        g = self._gamma(gamma)
        return ops.stack([self.b * self._sigma(x[..., i], self._theta(x, ti), g)
                          * self._sigma(x[..., j], self._theta(x, tj), g) for (i, ti), (j, tj) in self._factors()], -1)

    def _window_derivatives(self, x, d, t, g):
        """A window's value and its gradient and Hessian over ``(d, theta)`` (theta fixed: no theta row)."""
        lo, hi = self.window(self._theta(x, t))
        s1, s2 = ops.sigmoid(g * (x[..., d] - lo)), ops.sigmoid(-g * (x[..., d] - hi))
        g1, g2 = g * s1 * (1 - s1), -g * s2 * (1 - s2)  # d/dd of each sigmoid; d lo/d theta = -W/2
        h1, h2 = g * g1 * (1 - 2 * s1), -g * g2 * (1 - 2 * s2)
        w = self.W / 2
        grad = {d: g1 * s2 + s1 * g2}
        hess = {(d, d): h1 * s2 + 2 * g1 * g2 + s1 * h2}
        if isinstance(t, int):
            grad[t] = w * g1 * s2
            hess[(t, t)] = w * w * h1 * s2
            hess[(d, t)] = w * (h1 * s2 + g1 * g2)
        return s1 * s2, grad, hess

    def state_cost_derivatives(self, x, gamma=None):
        g = self._gamma(gamma)
        grad, hess = np.zeros(x.shape[:-1] + (2, 6)), np.zeros(x.shape[:-1] + (2, 6, 6))
        for p, ((i, ti), (j, tj)) in enumerate(self._factors()):
            (sa, ga, ha), (sb, gb, hb) = self._window_derivatives(x, i, ti, g), self._window_derivatives(x, j, tj, g)
            for (grads, s_other) in ((ga, sb), (gb, sa)):
                for k, v in grads.items():
                    grad[..., p, k] += self.b * v * s_other
            for (hs, s_other) in ((ha, sb), (hb, sa)):
                for (k, m), v in hs.items():
                    hess[..., p, k, m] += self.b * v * s_other
                    if k != m:
                        hess[..., p, m, k] += self.b * v * s_other
            for k, vk in ga.items():
                for m, vm in gb.items():
                    hess[..., p, k, m] += self.b * vk * vm
                    hess[..., p, m, k] += self.b * vk * vm
        return grad, hess

    def terminal_loss(self, x):
        return ops.stack([-self.alpha * x[..., d] + (x[..., v] - self.vbar) ** 2 for d, v in zip(_D, _V)], axis=-1)

    def terminal_derivatives(self, x):
        grad, hess = np.zeros(x.shape[:-1] + (2, 6)), np.zeros(x.shape[:-1] + (2, 6, 6))
        for p, (d, v) in enumerate(zip(_D, _V)):
            grad[..., p, d], grad[..., p, v] = -self.alpha, 2 * (x[..., v] - self.vbar)
            hess[..., p, v, v] = 2.0
        return grad, hess

    def box(self):
        return self.window(1.0), self.window(1.0)  # the reference's rule: the type-a box for every type pair

    # Case 1's collision test on (d1, d2), at their indices here
    collides, separation = Intersection.collides, Intersection.separation
    segment_collides = Intersection.segment_collides

    def collision_boxes(self):
        (lo1, hi1), (lo2, hi2) = self.box()
        return [((lo1, hi1), (lo2, hi2), "collision")]
