"""The Nash gap (exploitability) of a value model: how much one player gains by deviating alone.

Shapes: ``N`` starts, ``n`` state components, ``K`` steps of length ``dt``, ``m_i`` controls of player ``i``.

**Definition.** Both players follow the model's feedback policies (the Hamiltonian maximiser at the model's
gradient, exactly the closed loop of :mod:`evaluation.closed_loop`). Player ``j``'s policy is kept; player
``i`` plays its best response ``BR_i`` from each start. With ``J_i`` player ``i``'s cost (``-V_i``)::

    Gap_i(x0) = J_i(policy_i, policy_j; x0) - J_i(BR_i, policy_j; x0)  >= 0

It is zero exactly when the profile is a Nash equilibrium from ``x0`` (no unilateral deviation pays). It is
measured in the value's units, and relative to ``|V_i(x0)| = J_i(policy_i, policy_j; x0)``.

**Costs.** Those of the closed loop: the game's running loss with the *soft* penalty at ``gamma`` (the
game's own by default) and the terminal loss, summed by the rectangle rule over the ``K`` controls actually
applied (the closed loop's ``value_rule="left"``; the reference rule also charges the control computed at the
last sample, which moves nothing, so a best response would "gain" by zeroing it). The hard penalty
(``gamma = inf``) is refused: its gradient is zero almost everywhere, so a gradient-based best response could
not see a collision; pass a finite ``gamma`` for a hard-penalty game (the gap is then that of the soft game).

**Dynamics.** The same integrator and step function as the closed loop (:func:`evaluation.closed_loop.step`,
semi-implicit Euler by default), the same ``dt`` and number of steps, the controls held over each step (RK4's
continuous-feedback variant, ``hold=False``, is not offered: the deviating player's controls are held). The
fixed player reacts to the deviation: its controls are recomputed from the model's gradient at the
*deviated* states, so the rollout is differentiated through the model's gradient (second derivatives of the
model, ``create_graph=True``); where player ``j``'s control is clipped at its box its derivative is zero, as
it should be.

**Best response.** A single-player optimal control problem per start (player ``j``'s feedback is part of the
dynamics). It is solved in player ``i``'s *open-loop* control sequence ``u_i[N, K, m_i]`` (one row per step),
by Adam on the summed cost through the differentiable rollout. The starts do not interact: the summed cost
separates, and Adam's update of each row depends only on that row's gradient, so every start is its own
optimisation (each stops on its own when converged). Controls are kept in their box by **projection**
(clamping after every step): the best response is often saturated (brake or accelerate fully), and
projection reaches and leaves the bounds freely, whereas a smooth reparametrisation ``u = lo + (hi - lo)
sigmoid(z)`` starts from the closed loop's saturated controls at ``z = +-inf`` with zero gradient and could
not leave them; projection also leaves unbounded controls (the LQ game's) unchanged. Adam works in units of
a per-control scale (the smaller of the box width and the largest initial control magnitude, at least 1), with a
step that decays geometrically from ``lr`` to ``lr * lr_final`` of that scale. An open-loop best response is
enough: against a fixed feedback policy from a known start, no feedback deviation does better than the best
open-loop one (the state path is deterministic).

**Initialisation and sign.** The optimisation starts from player ``i``'s own closed-loop controls (which
reproduce the closed-loop trajectory, to the rounding of the model's gradient), and the best iterate is kept,
so the best response never costs more than the closed loop: the raw gap ``J_closed - J_BR`` can be negative
only by the rounding difference between the closed-loop rollout and its differentiable replay (``gap_raw``
keeps it, ``gap`` clips it at 0).
The game is not convex in general (Case 1: who passes first), so the result is a *local* best response near
the closed loop, and the gap a lower bound of the true exploitability.

**Convergence** per start, checked every iteration: the relative decrease of the best cost over the last
``window`` iterations is at most ``rtol``, and the stationarity is at most ``stol``. Stationarity is
``sqrt(K) * ||g_proj * scale||_2 / max(|J_closed|, tiny)`` with ``g_proj`` the gradient of ``J_i`` with
respect to the control sequence, zeroed where a control sits at a bound and the gradient pushes outward:
by Cauchy-Schwarz, the largest first-order relative gain available from a feasible change of the controls of
RMS size ``scale`` (dimensionless; 0 at a box-constrained stationary point). Reported per start:
``converged``, ``iterations`` (updates made), ``rel_change``, ``stationarity``.

:func:`nash_gap_metrics` is the entry point of the evaluation pipeline; :func:`open_loop_gap` measures the
open-loop gap of given control sequences (the PMP ground truth's).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from evaluation.closed_loop import (
    INTEGRATORS,
    actual_values,
    autograd_costates,
    model_device,
    model_dtype,
    rollout,
    step,
)

log = logging.getLogger(__name__)

#: ``(k, t[N], x[N, n]) -> u_j[N, m_j]``, differentiable in ``x``: the fixed player's controls at step ``k``
Policy = Callable[[int, torch.Tensor, torch.Tensor], torch.Tensor]
_TINY = 1e-12


# --------------------------------------------------------------------------- fixed players' policies
def feedback_policy(game, model, player: int, costate_gain: float = 1.0) -> Policy:
    """Player ``player``'s closed-loop feedback from an interchange value model, differentiable in the state:
    ``u = controls(gain * dV_player/dx)[player]`` with the gradient taken with ``create_graph=True``. The state is
    cast to the model's dtype and device and the costate back, as :func:`autograd_costates` does, so the
    controls are those of the closed loop (to the rounding of the model's gradient in its own dtype)."""
    dtype, device = model_dtype(model), model_device(model)

    def policy(k: int, t: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        with torch.enable_grad():
            xin = x.to(device, dtype)
            if not xin.requires_grad:  # the start: nothing to differentiate, but the gradient is still needed
                xin = xin.detach().requires_grad_(True)
            v = model(t.detach().to(device, dtype), xin)
            if v.shape != (x.shape[0], 2):
                raise ValueError(f"model: returned shape {tuple(v.shape)} for {x.shape[0]} states; the interchange "
                                 "value model must return [N, 2] = (V_1, V_2)")
            (g,) = torch.autograd.grad(v[:, player].sum(), xin, create_graph=True, allow_unused=True)
        g = (torch.zeros_like(xin) if g is None else g).to(x.device, x.dtype)
        # the maximiser reads only row ``player`` of the costates; the other row is a placeholder
        return game.controls(costate_gain * g[:, None, :].expand(-1, 2, -1))[player]

    return policy


def open_loop_policy(controls) -> Policy:
    """A fixed control sequence ``controls[N, K, m]`` (row ``k`` applied over step ``k``), whatever the state."""
    def policy(k: int, t: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return controls[:, k]

    return policy


# --------------------------------------------------------------------------- differentiable rollout
def replay(game, player: int, sequence: torch.Tensor, opponent: Policy, x0: torch.Tensor, dt: float,
           integrator: str = "semi_implicit", state_bounds=None):
    """Trajectories ``x[N, K+1, n]`` and applied controls (two ``[N, K, m_i]``) when ``player`` plays the open-loop
    ``sequence[N, K, m]`` and the other player ``opponent``; differentiable in ``sequence``. Each step is
    :func:`evaluation.closed_loop.step` with both controls held over it (the closed loop's default; its
    continuous-feedback RK4, ``hold=False``, has no open-loop counterpart for the deviating player)."""
    other = 1 - player
    n, steps = x0.shape[0], sequence.shape[1]
    x, xs, applied = x0, [x0], [[], []]
    for k in range(steps):
        t = torch.full((n,), k * dt, dtype=x0.dtype, device=x0.device)
        u = [None, None]
        u[player], u[other] = sequence[:, k], opponent(k, t, x)
        x = step(game, x, u, dt, integrator, state_bounds)
        xs.append(x)
        applied[0].append(u[0])
        applied[1].append(u[1])
    return torch.stack(xs, dim=1), [torch.stack(a, dim=1) for a in applied]


def cost(game, player: int, x: torch.Tensor, controls, dt: float, gamma: float) -> torch.Tensor:
    """``J_player[N]``: running loss of the ``K`` applied controls (rectangle rule) plus the terminal loss."""
    last = [torch.cat([u, u[:, -1:] * 0], dim=1) for u in controls]  # the closed loop's K+1 samples, last unused
    value, _ = actual_values(game, x, last, dt, value_rule="left", gamma=gamma)
    return -value[:, 0, player]


# --------------------------------------------------------------------------- best response
@dataclass
class BestResponse:
    """One player's best responses from ``N`` starts (numpy). ``gap = max(gap_raw, 0)``, ``gap_raw = J_profile -
    J_best``; ``relative = gap / |J_profile|``; ``controls[N, K, m]`` and ``x[N, K+1, n]`` of the best response."""

    player: int
    J_profile: np.ndarray
    J_best: np.ndarray
    gap_raw: np.ndarray
    gap: np.ndarray
    relative: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    rel_change: np.ndarray
    stationarity: np.ndarray
    controls: np.ndarray
    x: np.ndarray


def _bounds(game, player: int, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    return (torch.as_tensor(game.control_lower[player], dtype=like.dtype, device=like.device),
            torch.as_tensor(game.control_upper[player], dtype=like.dtype, device=like.device))


def best_response(game, player: int, opponent: Policy, x0, init, *, dt: float, J_profile=None, gamma=None,
                  iterations: int = 200, lr: float = 0.05, lr_final: float = 1e-3, rtol: float = 1e-7,
                  stol: float = 1e-3, window: int = 10, integrator: str = "semi_implicit",
                  state_bounds=None) -> BestResponse:
    """Player ``player``'s best response (index 0 or 1) to ``opponent`` from every start ``x0[N, n]``, starting from
    the control sequence ``init[N, K, m]`` (see the module docstring for the method and the convergence test).
    ``J_profile[N]`` is the profile's cost the gap is measured from (default: the cost of ``init`` itself)."""
    gamma = _check_settings(game, gamma, iterations, integrator, lr=lr, lr_final=lr_final, rtol=rtol, stol=stol,
                            window=window)
    x0 = torch.as_tensor(x0, dtype=torch.float64) if not torch.is_tensor(x0) else x0
    lo, hi = _bounds(game, player, x0)
    if state_bounds is not None:
        state_bounds = tuple(torch.as_tensor(b, dtype=x0.dtype, device=x0.device) for b in state_bounds)
    u0 = torch.maximum(torch.minimum(torch.as_tensor(init, dtype=x0.dtype, device=x0.device), hi), lo)
    n, steps = u0.shape[:2]
    scale = torch.minimum(hi - lo, u0.abs().amax(dim=(0, 1)).clamp(min=1.0))  # [m]: Adam works in these units
    z = (u0 / scale).clone().requires_grad_(True)
    opt = torch.optim.Adam([z], lr=lr)
    decay = lr_final ** (1.0 / max(iterations - 1, 1))

    def evaluate(zz):
        x, applied = replay(game, player, zz * scale, opponent, x0, dt, integrator, state_bounds)
        return cost(game, player, x, applied, dt, gamma), x

    if J_profile is None:
        with torch.no_grad():
            J_profile = evaluate(z)[0]
    J_ref = torch.as_tensor(J_profile, dtype=x0.dtype, device=x0.device)
    denom = J_ref.abs().clamp(min=_TINY)
    best_J, best_z = torch.full((n,), math.inf, dtype=x0.dtype, device=x0.device), z.detach().clone()
    history = []
    active = torch.ones(n, dtype=torch.bool, device=x0.device)
    done_at = torch.full((n,), iterations, dtype=torch.long, device=x0.device)
    rel_change = torch.full((n,), math.inf, dtype=x0.dtype, device=x0.device)
    stationarity = torch.full((n,), math.inf, dtype=x0.dtype, device=x0.device)
    for it in range(iterations + 1):
        J, _ = evaluate(z)
        (grad,) = torch.autograd.grad(J.sum(), z)
        with torch.no_grad():
            improved = J < best_J
            best_J = torch.where(improved, J, best_J)
            best_z[improved] = z[improved]
            history.append(best_J.clone())
            u = z * scale
            slack = 1e-9 * scale  # z * scale rounds: a clamped control may sit a hair inside its bound
            outward = ((u <= lo + slack) & (grad > 0)) | ((u >= hi - slack) & (grad < 0))
            g_proj = torch.where(outward, torch.zeros_like(grad), grad)  # d J / d z = (d J / d u) * scale
            stat = math.sqrt(steps) * g_proj.flatten(1).norm(dim=1) / denom
            stationarity = torch.where(active, stat, stationarity)
            if len(history) > window:
                change = (history[-1 - window] - best_J) / best_J.abs().clamp(min=_TINY)
                rel_change = torch.where(active, change, rel_change)
                newly = active & (rel_change <= rtol) & (stationarity <= stol)
                done_at = torch.where(newly, torch.full_like(done_at, it), done_at)
                active &= ~newly
            if it == iterations or not active.any():
                break
        frozen = z.detach().clone()
        z.grad = grad
        opt.step()
        with torch.no_grad():
            z.copy_(torch.where(active[:, None, None], torch.maximum(torch.minimum(z * scale, hi), lo) / scale, frozen))
        for group in opt.param_groups:
            group["lr"] *= decay
    with torch.no_grad():
        J_best, x_best = evaluate(best_z)  # equals best_J; recomputed for the trajectory
    gap_raw = (J_ref - J_best).cpu().numpy()
    return BestResponse(player=player, J_profile=J_ref.cpu().numpy(), J_best=J_best.cpu().numpy(), gap_raw=gap_raw,
                        gap=np.maximum(gap_raw, 0.0), relative=np.maximum(gap_raw, 0.0) / denom.cpu().numpy(),
                        converged=(~active).cpu().numpy(), iterations=done_at.cpu().numpy(),
                        rel_change=rel_change.cpu().numpy(), stationarity=stationarity.cpu().numpy(),
                        controls=(best_z * scale).cpu().numpy(), x=x_best.cpu().numpy())


OPTIMISER_OPTIONS = ("lr", "lr_final", "rtol", "stol", "window")


def _check_settings(game, gamma, iterations, integrator, **optimiser) -> float:
    """The penalty shape to use; refuses bad settings (and, among ``optimiser``, bad or unknown ones) up front."""
    unknown = sorted(set(optimiser) - set(OPTIMISER_OPTIONS))
    if unknown:
        raise ValueError(f"{unknown[0]}: not an option of the best response; known: {', '.join(OPTIMISER_OPTIONS)}")
    gamma = game.gamma if gamma is None else float(gamma)
    if not math.isfinite(gamma) or gamma <= 0:
        raise ValueError(f"gamma: {gamma} gives no gradient through the collision penalty (the hard penalty is "
                         "flat almost everywhere); give a finite positive gamma, e.g. 5, for the soft game's gap")
    if not (isinstance(iterations, int) and iterations >= 1):
        raise ValueError(f"iterations: {iterations!r} must be a positive integer")
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator: {integrator!r} is unknown; choose one of {INTEGRATORS}")
    for key in ("lr", "rtol", "stol"):
        if key in optimiser and not optimiser[key] > 0:
            raise ValueError(f"{key}: {optimiser[key]!r} must be positive")
    if "lr_final" in optimiser and not 0 < optimiser["lr_final"] <= 1:
        raise ValueError(f"lr_final: {optimiser['lr_final']!r} must be a fraction in (0, 1] of lr")
    if "window" in optimiser and not (isinstance(optimiser["window"], int) and optimiser["window"] >= 1):
        raise ValueError(f"window: {optimiser['window']!r} must be a positive integer")
    return gamma


# --------------------------------------------------------------------------- the gap of a model
def nash_gap(game, model, starts, *, horizon_steps: int | None = None, dt: float = 0.02, iterations: int = 200,
             gamma: float | None = None, integrator: str = "semi_implicit", costate_gain: float = 1.0,
             state_bounds=None, device=None, **optimiser) -> list[BestResponse]:
    """Both players' best responses to the model's feedback policies from every start ``starts[N, n]``.

    The profile's costs are those of :func:`evaluation.closed_loop.rollout` (same ``dt``, steps, integrator,
    gain), which also gives the initial control sequences; ``optimiser`` goes to :func:`best_response`
    (``lr``, ``lr_final``, ``rtol``, ``stol``, ``window``)."""
    gamma = _check_settings(game, gamma, iterations, integrator, **optimiser)  # before the rollout
    device = device or model_device(model)
    roll = rollout(game, autograd_costates(model), starts, dt=dt, steps=horizon_steps, integrator=integrator,
                   value_rule="left", gamma=gamma, state_bounds=state_bounds, device=device,
                   costate_gain=costate_gain)
    x0 = roll.x[:, 0]
    out = []
    for i in range(2):
        br = best_response(game, i, feedback_policy(game, model, 1 - i, costate_gain), x0, roll.controls[i][:, :-1],
                           dt=dt, J_profile=-roll.value[:, 0, i], gamma=gamma, iterations=iterations,
                           integrator=integrator, state_bounds=state_bounds, **optimiser)
        mismatch = np.abs(br.gap_raw.min(initial=0.0))
        if mismatch > 1e-6 * max(1.0, float(np.abs(br.J_profile).max())):
            log.warning("nash gap %d: the best response costs %.3g more than the closed loop on some start; the "
                        "differentiable replay does not reproduce the closed loop", i + 1, mismatch)
        out.append(br)
    return out


def summarise(results: list[BestResponse], game=None, prefix: str = "nash_gap") -> dict[str, float]:
    """Flat metrics ``<prefix>_<p>_<stat>`` of each player ``p``: ``mean``, ``median``, ``max`` (cost units),
    ``rel_mean``, ``rel_median``, ``rel_max`` (over ``|V_p|``), ``raw_min`` (the most negative raw gap),
    ``converged_fraction``, ``iterations_mean``, ``stationarity_max`` and, for a game with a collision test,
    ``br_collision_rate`` (share of best responses whose trajectory collides)."""
    flat = {}
    for br in results:
        key = f"{prefix}_{br.player + 1}"
        flat.update({f"{key}_mean": float(br.gap.mean()), f"{key}_median": float(np.median(br.gap)),
                     f"{key}_max": float(br.gap.max()), f"{key}_rel_mean": float(br.relative.mean()),
                     f"{key}_rel_median": float(np.median(br.relative)), f"{key}_rel_max": float(br.relative.max()),
                     f"{key}_raw_min": float(br.gap_raw.min()), f"{key}_converged_fraction": float(br.converged.mean()),
                     f"{key}_iterations_mean": float(br.iterations.mean()),
                     f"{key}_stationarity_max": float(br.stationarity.max())})
        if game is not None:
            flat[f"{key}_br_collision_rate"] = float(np.asarray(game.collides(br.x)).any(axis=1).mean())
    return flat


def nash_gap_metrics(game, model, starts, *, horizon_steps: int | None = None, dt: float = 0.02,
                     iterations: int = 200, **options) -> dict[str, float]:
    """``nash_gap_1_*`` and ``nash_gap_2_*`` (see :func:`summarise`) plus ``nash_gap_seconds`` of ``model`` (an
    interchange value model, e.g. ``LoadedModel.module``) on ``starts[N, n]``; ``options`` go to :func:`nash_gap`
    (``gamma``, ``integrator``, ``costate_gain``, ``device``, ``lr``, ``rtol``, ``stol``, ...)."""
    t0 = time.perf_counter()
    results = nash_gap(game, model, starts, horizon_steps=horizon_steps, dt=dt, iterations=iterations, **options)
    return {**summarise(results, game), "nash_gap_seconds": time.perf_counter() - t0}


def open_loop_gap(game, t, x0, controls, *, iterations: int = 200, gamma: float | None = None,
                  integrator: str = "semi_implicit", **optimiser) -> list[BestResponse]:
    """The *open-loop* gap of a control-sequence profile, e.g. the PMP ground truth: ``t[T]`` a uniform grid,
    ``x0[N, n]`` the starts, ``controls`` two ``[N, T, m_i]`` sampled on it (the last sample is not applied).
    Player ``j``'s sequence is fixed whatever the state, player ``i`` best-responds; the profile's cost is the
    replay of both sequences on the closed loop's integrator (zero-order hold), not the PMP's own value. An
    open-loop Nash equilibrium of the continuous game leaves only the discretisation (its controls are not quite
    optimal on the grid; measured on Case 1, the gap falls about 4x per halving of the step) and optimiser
    error.

    The *feedback* gap of the ground truth would need a feedback policy of it: the PMP solution from every
    state the deviating player can reach (re-solving the boundary-value problem along the deviation, or a
    value interpolated from many solved trajectories), not the sequences a data set stores."""
    t = np.asarray(t, dtype=float)
    dt = float(t[1] - t[0])
    if not np.allclose(np.diff(t), dt, rtol=1e-6, atol=1e-9):
        raise ValueError("t: the ground truth's time grid is not uniform; the open-loop gap needs one step length")
    x0 = torch.tensor(np.asarray(x0), dtype=torch.float64)
    seqs = [torch.tensor(np.asarray(u)[:, :-1], dtype=torch.float64) for u in controls]  # a copy: data may be read-only
    return [best_response(game, i, open_loop_policy(seqs[1 - i]), x0, seqs[i], dt=dt, gamma=gamma,
                          iterations=iterations, integrator=integrator, **optimiser) for i in range(2)]
