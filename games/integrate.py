"""One integration step of a game's dynamics under held controls: the closed-loop evaluation, the Nash-gap
best response and the Pontryagin-rollout learner all advance states with this one function.

Written against :mod:`games.ops`, so it steps numpy arrays and torch tensors alike (autograd flows through
it). Shapes: ``x[N, n]``, ``controls`` a list of two ``[N, m_i]`` (:meth:`DifferentialGame.controls`).

Integrators (``integrator``):

* ``"semi_implicit"`` (default, the reference's scheme generalised): the components the controls drive
  (``game.driven_indices``) step first with explicit Euler, then every other component steps with the
  dynamics evaluated at the *updated* driven components (the intersection: ``v += u dt; d += v_new dt``);
* ``"trapezoid"`` (the incomplete-information simulator's): driven components by Euler, the others by
  the trapezoid of the dynamics before and after;
* ``"euler"``: explicit Euler on the whole state;
* ``"rk4"``: classical Runge-Kutta, controls held or (``oracle_controls`` with ``t``) recomputed at every
  stage.

``state_bounds`` (``None`` or ``(lower[n], upper[n])``) clip the driven components after their update.
"""

from __future__ import annotations

import numpy as np

from games import ops

INTEGRATORS = ("semi_implicit", "euler", "rk4", "trapezoid")


def masks(game, like) -> tuple:
    """0/1 masks ``[n]`` (``like``'s kind, dtype and device) of the control-driven components and the others."""
    driven = np.zeros(game.state_dim)
    driven[[*game.driven_indices(0), *game.driven_indices(1)]] = 1.0
    driven = ops.as_like(driven, like)
    return driven, 1.0 - driven


def clip_states(x, bounds):
    if bounds is None:
        return x
    xp = ops.namespace(x)
    return xp.maximum(xp.minimum(x, bounds[1]), bounds[0])


def step(game, x, controls, dt: float, integrator: str = "semi_implicit", state_bounds=None, masks_=None,
         oracle_controls=None, t=None):
    """One step ``x[N, n] -> x[N, n]`` of length ``dt`` under ``controls``; ``masks_`` the precomputed
    :func:`masks` (recomputed when None)."""
    driven, rest = masks_ if masks_ is not None else masks(game, x)
    if integrator == "semi_implicit":
        half = clip_states(x + dt * game.dynamics(x, controls) * driven, state_bounds)
        return half + dt * game.dynamics(half, controls) * rest
    if integrator == "trapezoid":
        f = game.dynamics(x, controls)
        half = clip_states(x + dt * f * driven, state_bounds)
        return half + 0.5 * dt * (f + game.dynamics(half, controls)) * rest
    if integrator == "euler":
        return clip_states(x + dt * game.dynamics(x, controls), state_bounds)
    if integrator == "rk4":
        def f(s, y):
            u = controls if oracle_controls is None else oracle_controls(t + s, y)
            return game.dynamics(y, u)

        k1 = f(0.0, x)
        k2 = f(0.5 * dt, x + 0.5 * dt * k1)
        k3 = f(0.5 * dt, x + 0.5 * dt * k2)
        k4 = f(dt, x + dt * k3)
        return clip_states(x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4), state_bounds)
    raise ValueError(f"integrator: {integrator!r} is unknown; choose one of {INTEGRATORS}")
