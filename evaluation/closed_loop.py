"""Batched closed-loop rollouts: both players act on their value model's gradient, all starts at once.

Shapes: ``N`` starts, ``n`` state components, ``K`` steps (``K + 1`` samples ``t_k = k dt``), ``m_i``
controls of player ``i``.

A *costate oracle* is any callable ``(t[N], x[N, n]) -> (V[N, 2], p[N, 2, n])`` returning both players'
values and their gradients ``p_i = dV_i/dx`` (physical units, ``V = -cost``, ``t`` = time since the
start). :func:`autograd_costates` builds one from an interchange value model (a TorchScript module or any
``nn.Module`` with ``forward(t[N], x[N, n]) -> [N, 2]``) with a single autograd call per step;
:func:`analytic_costates` from a game with a closed-form ``value``/``costate`` (the LQ game).

At every sample both players' controls are the game's Hamiltonian maximiser at the oracle's costates
(:meth:`games.base.DifferentialGame.controls`), held over the step, and the state advances by one of

* ``"semi_implicit"`` (default, the reference's scheme generalised): the components the controls drive
  (``game.driven_indices``) step first with explicit Euler, then every other component steps with the
  dynamics evaluated at the *updated* driven components. For the intersection this is the reference's
  ``v += u dt; d += v_new dt``; for the narrow road ``psi += omega dt, v += u dt`` then
  ``px += v_new cos(psi_new) dt, py += v_new sin(psi_new) dt``; for the LQ game (every component driven)
  plain explicit Euler.
* ``"euler"``: explicit Euler on the whole state.
* ``"rk4"``: classical Runge-Kutta; with ``hold=True`` (default) the controls stay those of the step's
  start (a sampled-data controller, zero-order hold), with ``hold=False`` they are recomputed from the
  oracle at every stage (the continuous-time feedback law, four oracle calls per step).
* ``"trapezoid"`` (the incomplete-information simulator's): driven components by Euler, the others by
  the trapezoid of the dynamics before and after, e.g. ``d += (v_k + v_{k+1}) dt / 2``.

Optional ``state_bounds`` clip the driven components after their update (the incomplete-information
simulator clips speeds to ``[0, 40]``).

"Actual" values along the closed-loop trajectory (docs/reference-protocol.md#evaluation; they colour the
trajectory figures):
``V_i(t_j) = V_i^T(x_K) - sum_{k=j..K} l_i(x_k, u_k) dt`` with the game's running loss (soft penalty,
the game's ``gamma``, 5 by default) -- the reference's right-inclusive Riemann sum over all ``K + 1``
samples (``value_rule="reference"``; the control at the last sample is computed but never applied).
``value_rule="left"`` sums ``k = j..K-1`` only, the rectangle rule of the piecewise-constant controls
that were actually applied (``V(t_K)`` is then the terminal value).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from evaluation.choices import INTEGRATORS, VALUE_RULES
from games import integrate
from games.integrate import masks

log = logging.getLogger(__name__)

CostateOracle = Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


# --------------------------------------------------------------------------- costate oracles
def model_dtype(model, default: torch.dtype = torch.float32) -> torch.dtype:
    """The floating dtype of a module's first parameter (``default`` for parameter-free modules)."""
    for p in getattr(model, "parameters", lambda: [])():
        if p.is_floating_point():
            return p.dtype
    return default


def model_device(model, default: str | torch.device = "cpu") -> torch.device:
    for p in getattr(model, "parameters", lambda: [])():
        return p.device
    return torch.device(default)


def prepare_model(module):
    """Put a value model in evaluation form: ``eval()`` and parameters frozen (``requires_grad=False``), so
    that autograd (eager or TorchScript's differentiable graphs) differentiates only with respect to the
    state -- about 1.3x faster for scripted models. Returns the module."""
    module.eval()
    for p in module.parameters():
        p.requires_grad_(False)
    return module


def autograd_costates(model, dtype: torch.dtype | None = None, chunk: int = 8192,
                      batched_grad: bool = True) -> CostateOracle:
    """Costate oracle of an interchange value model ``model(t[N], x[N, n]) -> V[N, 2]``.

    One forward pass and one batched backward pass (``is_grads_batched``: the two players' output seeds
    are vmapped), so no loop over players; with ``batched_grad=False``, or for a model whose operators lack
    batching rules, one backward pass through the batch stacked twice instead (rows ``[:N]`` differentiate
    ``V_1``, rows ``[N:]`` ``V_2``; one more forward pass). Inputs are moved to the model's device and dtype,
    the results back to the state's; batches above ``chunk`` states are processed in chunks. For speed,
    pass a module through :func:`prepare_model`.
    """
    dtype = dtype or model_dtype(model)
    device = model_device(model)
    batched = [batched_grad]

    def grads(t, x):
        n = x.shape[0]
        if batched[0]:
            xx = x.requires_grad_(True)
            v = model(t, xx)
            _check(v, n)
            if not v.requires_grad:  # a model that ignores the state
                return v, torch.zeros(n, 2, x.shape[1], dtype=x.dtype, device=x.device)
            seeds = torch.eye(2, dtype=v.dtype, device=v.device)[:, None, :].expand(2, n, 2)
            try:
                (g,) = torch.autograd.grad(v, xx, grad_outputs=seeds, is_grads_batched=True, allow_unused=True)
                return v, (torch.zeros_like(x).expand(2, n, -1) if g is None else g).transpose(0, 1)
            except RuntimeError as exc:  # an operator without a batching rule
                log.info("batched gradient unavailable (%s); stacking the batch instead", str(exc).splitlines()[0])
                batched[0] = False
        xx = x.detach().repeat(2, 1).requires_grad_(True)
        v = model(t.repeat(2), xx)
        _check(v, 2 * n)
        if not v.requires_grad:
            return v[:n], torch.zeros(n, 2, x.shape[1], dtype=x.dtype, device=x.device)
        (g,) = torch.autograd.grad(torch.cat([v[:n, 0], v[n:, 1]]).sum(), xx, allow_unused=True)
        g = torch.zeros_like(xx) if g is None else g
        return v[:n], torch.stack([g[:n], g[n:]], dim=1)

    def oracle(t: torch.Tensor, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if x.shape[0] > chunk:
            parts = [oracle(t[i:i + chunk], x[i:i + chunk]) for i in range(0, x.shape[0], chunk)]
            return torch.cat([v for v, _ in parts]), torch.cat([p for _, p in parts])
        with torch.enable_grad():
            v, p = grads(t.detach().to(device, dtype), x.detach().to(device, dtype))
        return v.detach().to(x.device, x.dtype), p.detach().to(x.device, x.dtype)

    return oracle


def _check(v: torch.Tensor, n: int) -> None:
    if v.shape != (n, 2):
        raise ValueError(f"model: returned shape {tuple(v.shape)} for {n} states; the interchange value model "
                         "must return [N, 2] = (V_1, V_2)")


def analytic_costates(game) -> CostateOracle:
    """Costate oracle of a game with closed-form ``value(t, x) -> [N, 2]`` and ``costate(t, x) -> [N, 2, n]``."""

    def oracle(t: torch.Tensor, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return game.value(t, x), game.costate(t, x)

    return oracle


# --------------------------------------------------------------------------- integration
def _masks(game, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    return masks(game, like)


def step(game, x: torch.Tensor, controls, dt: float, integrator: str = "semi_implicit", state_bounds=None,
         masks=None, oracle_controls=None, t: torch.Tensor | None = None) -> torch.Tensor:
    """One step of :func:`games.integrate.step` (the one integrator of closed loop, Nash gap and rollouts)."""
    return integrate.step(game, x, controls, dt, integrator, state_bounds, masks, oracle_controls, t)


# --------------------------------------------------------------------------- rollouts
@dataclass
class Rollout:
    """A batch of closed-loop trajectories (torch tensors on the rollout's device).

    ``t[K+1]``, ``x[N, K+1, n]``, ``controls``: list of two ``[N, K+1, m_i]`` (the controls at every
    sample; the last one is never applied), ``model_value[N, K+1, 2]`` (the model's own ``V_hat``),
    ``value[N, K+1, 2]`` (the "actual" value of the module docstring), ``running_loss[N, K+1, 2]``.
    """

    t: torch.Tensor
    x: torch.Tensor
    controls: list[torch.Tensor]
    model_value: torch.Tensor
    value: torch.Tensor
    running_loss: torch.Tensor

    def numpy(self) -> dict[str, np.ndarray]:
        out = {k: getattr(self, k).detach().cpu().numpy() for k in ("t", "x", "model_value", "value", "running_loss")}
        out["controls"] = [u.detach().cpu().numpy() for u in self.controls]
        return out


def actual_values(game, x: torch.Tensor, controls, dt: float, value_rule: str = "reference", gamma=None):
    """"Actual" values ``[N, K+1, 2]`` and running losses ``[N, K+1, 2]`` along trajectories ``x[N, K+1, n]``."""
    if value_rule not in VALUE_RULES:
        raise ValueError(f"value_rule: {value_rule!r} is unknown; choose one of {VALUE_RULES}")
    loss = game.running_loss(x, controls, gamma)
    summed = loss if value_rule == "reference" else torch.cat([loss[:, :-1], torch.zeros_like(loss[:, -1:])], 1)
    to_go = torch.flip(torch.cumsum(torch.flip(summed, [1]), 1), [1]) * dt
    return game.terminal_value(x[:, -1:, :]) - to_go, loss


def rollout(game, oracle: CostateOracle, x0, dt: float = 0.02, steps: int | None = None,
            integrator: str = "semi_implicit", hold: bool = True, value_rule: str = "reference",
            gamma: float | None = None, state_bounds=None, device=None, dtype=torch.float64,
            costate_gain: float = 1.0) -> Rollout:
    """Closed-loop trajectories of every start in ``x0[N, n]`` at once.

    ``costate_gain`` multiplies the costates before the Hamiltonian maximiser (``u = controls(gain p)``);
    1 is the correct feedback law. The reference's tanh closed-loop script divides the network's scaled
    gradient by a hard-wired 10 whatever the model's output scale ``s`` (docs/reference-protocol.md#evaluation),
    i.e. its ``gain = s / 10``: 0.1 for the (a,a) SL/HL models (s = 1). Setting it reproduces that script's numbers.

    ``steps`` defaults to ``round(horizon / dt)`` (150 for the 3 s games at 0.02 s). The state is kept in
    ``dtype`` (float64 by default; the oracle casts to the model's dtype); ``device`` defaults to the
    model's device when the oracle came from :func:`autograd_costates`, else CPU. ``gamma`` is the
    penalty shape of the value bookkeeping (the game's own by default).
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator: {integrator!r} is unknown; choose one of {INTEGRATORS}")
    if not (math.isfinite(costate_gain) and costate_gain > 0):
        raise ValueError(f"costate_gain: {costate_gain!r} must be a positive finite number (1 = the feedback law)")
    x = torch.as_tensor(np.asarray(x0) if not torch.is_tensor(x0) else x0, dtype=dtype,
                        device=device or getattr(x0, "device", "cpu"))
    if x.ndim != 2 or x.shape[1] != game.state_dim:
        raise ValueError(f"initial states: shape {tuple(x.shape)}; {game.name} needs [N, {game.state_dim}] "
                         f"({', '.join(game.state_names)})")
    if steps is None:
        steps = int(round(game.horizon / dt))
    if state_bounds is not None:
        state_bounds = tuple(torch.as_tensor(b, dtype=dtype, device=x.device) for b in state_bounds)
    masks = _masks(game, x)
    n = x.shape[0]

    def controls_of(p):
        return game.controls(costate_gain * p)

    def controls_at(t, y):
        return controls_of(oracle(t, y)[1])

    xs, us, vs = [x], [], []
    with torch.no_grad():
        for k in range(steps + 1):
            tk = torch.full((n,), k * dt, dtype=dtype, device=x.device)
            v, p = oracle(tk, x)
            u = controls_of(p)
            us.append(u)
            vs.append(v)
            if k == steps:
                break
            x = step(game, x, u, dt, integrator, state_bounds, masks,
                     oracle_controls=None if hold else controls_at, t=tk)
            xs.append(x)
    traj = torch.stack(xs, dim=1)
    controls = [torch.stack([u[i] for u in us], dim=1) for i in range(2)]
    value, loss = actual_values(game, traj, controls, dt, value_rule, gamma)
    t = torch.arange(steps + 1, dtype=dtype, device=x.device) * dt
    return Rollout(t=t, x=traj, controls=controls, model_value=torch.stack(vs, dim=1), value=value,
                   running_loss=loss)
