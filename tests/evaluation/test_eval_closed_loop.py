"""Closed-loop rollouts: the LQ game's optimal feedback path, and equality with a per-trajectory reference loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from eval_helpers import LQValue, scripted, tiny_model

from evaluation.closed_loop import analytic_costates, autograd_costates, rollout
from games.registry import make_game


def lq_optimal_path(game, x0: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The LQ Nash feedback path in closed form: ``x_i(t) = x_i(0) phi_i(T - t) / phi_i(T)`` with
    ``phi(tau) = c cosh(w tau) + s sinh(w tau)`` (``x' = -P x / r`` and ``P / r = -phi'/phi``), ``[N, T, 2]``."""
    out = []
    for i in range(2):
        q, r, s = game.q[i], game.r[i], game.s[i]
        c, w = math.sqrt(q * r), math.sqrt(q / r)

        def phi(tau, c=c, w=w, s=s):
            return c * np.cosh(w * tau) + s * np.sinh(w * tau)

        out.append(x0[:, i, None] * phi(game.horizon - t)[None] / phi(game.horizon))
    return np.stack(out, axis=-1)


@pytest.fixture
def lq():
    return make_game("lq")


@pytest.fixture
def lq_starts():
    return np.array([[1.0, -0.5], [0.3, 0.8], [-1.2, 0.1]])


def test_lq_continuous_feedback_follows_the_analytic_path(lq, lq_starts):
    roll = rollout(lq, analytic_costates(lq), lq_starts, dt=0.02, integrator="rk4", hold=False)
    assert roll.x.shape == (3, 51, 2)  # T = 1 s at 0.02 s
    expected = lq_optimal_path(lq, lq_starts, roll.t.numpy())
    np.testing.assert_allclose(roll.x.numpy(), expected, atol=1e-7)
    # the model's own values along the path are the closed form, and the actual value at t=0 matches it
    # to the Riemann-sum error
    np.testing.assert_allclose(roll.model_value.numpy(), lq.value(roll.t.numpy()[None], expected), atol=1e-7)
    v0 = lq.value(0.0, lq_starts)
    left = rollout(lq, analytic_costates(lq), lq_starts, dt=0.001, integrator="rk4", hold=False, value_rule="left")
    np.testing.assert_allclose(left.value[:, 0].numpy(), v0, rtol=5e-3)


def test_lq_semi_implicit_converges_at_first_order(lq, lq_starts):
    errors = []
    for dt in (0.02, 0.01):
        roll = rollout(lq, analytic_costates(lq), lq_starts, dt=dt)
        errors.append(np.abs(roll.x.numpy() - lq_optimal_path(lq, lq_starts, roll.t.numpy())).max())
    assert errors[0] < 0.01
    assert 1.7 < errors[0] / errors[1] < 2.3


def test_lq_torchscript_value_gives_the_analytic_controller(lq, lq_starts):
    model = scripted(LQValue(list(lq.q), list(lq.r), list(lq.s), lq.horizon)).double()
    a = rollout(lq, autograd_costates(model), lq_starts, dt=0.02)
    b = rollout(lq, analytic_costates(lq), lq_starts, dt=0.02)
    np.testing.assert_allclose(a.x.numpy(), b.x.numpy(), atol=1e-12)
    np.testing.assert_allclose(a.value.numpy(), b.value.numpy(), atol=1e-12)


def _sigma(d, theta, game):
    lo, hi = game.window(theta)
    return 1 / (1 + math.exp(-game.gamma * (d - lo))) / (1 + math.exp(game.gamma * (d - hi)))


def reference_loop_intersection(game, model, x0, dt=0.02, steps=150):
    """The reference's closed loop, one trajectory, one step and one player at a time
    (docs/reference-protocol.md#evaluation)."""
    xs, us = [], []
    x = [float(v) for v in x0]
    for k in range(steps + 1):
        u = []
        for i in range(2):
            xi = torch.tensor([x], dtype=torch.float32, requires_grad=True)
            v = model(torch.tensor([k * dt], dtype=torch.float32), xi)[0, i]
            (g,) = torch.autograd.grad(v, xi)
            u.append(min(max(float(g[0, 2 * i + 1]) / 2.0, -5.0), 10.0))
        xs.append(list(x))
        us.append(u)
        if k < steps:
            for i in range(2):
                x[2 * i + 1] += u[i] * dt
                x[2 * i] += x[2 * i + 1] * dt
    theta = [1.0 if t == "a" else 5.0 for t in game.types]
    value = np.zeros((steps + 1, 2))
    for i in range(2):
        d, v = xs[-1][2 * i], xs[-1][2 * i + 1]
        terminal = game.alpha * d - (v - game.vbar) ** 2
        for j in range(steps + 1):
            total = 0.0
            for k in range(j, steps + 1):
                pen = game.b * _sigma(xs[k][0], theta[0], game) * _sigma(xs[k][2], theta[1], game)
                total += (us[k][i] ** 2 + pen) * dt
            value[j, i] = terminal - total
    return np.array(xs), np.array(us), value


def reference_loop_narrow_road(game, model, x0, dt=0.02, steps=150):
    """The reference's Case-2 loop (docs/reference-protocol.md#narrow-road-evaluation): psi, v first, then positions
    with the new psi and v."""
    xs = []
    x = [float(v) for v in x0]
    for k in range(steps + 1):
        xs.append(list(x))
        if k == steps:
            break
        ctrl = []
        for i in range(2):
            xi = torch.tensor([x], dtype=torch.float32, requires_grad=True)
            v = model(torch.tensor([k * dt], dtype=torch.float32), xi)[0, i]
            (g,) = torch.autograd.grad(v, xi)
            o = 4 * i
            omega = min(max(float(g[0, o + 2]) / (2 * game.k), -1.0), 1.0)
            acc = min(max(float(g[0, o + 3]) / 2.0, -5.0), 10.0)
            ctrl.append((omega, acc))
        for i in range(2):
            o = 4 * i
            x[o + 2] += ctrl[i][0] * dt
            x[o + 3] += ctrl[i][1] * dt
            x[o] += x[o + 3] * math.cos(x[o + 2]) * dt
            x[o + 1] += x[o + 3] * math.sin(x[o + 2]) * dt
    return np.array(xs)


def test_batched_rollout_equals_per_trajectory_loop_intersection():
    game = make_game("intersection", types=("a", "na"))
    model = tiny_model(game, seed=3)
    starts = game.sample("gt", 3, np.random.default_rng(5))
    roll = rollout(game, autograd_costates(model), starts).numpy()
    for j in range(len(starts)):
        xs, us, value = reference_loop_intersection(game, model, starts[j])
        np.testing.assert_allclose(roll["x"][j], xs, rtol=1e-6, atol=1e-5)
        np.testing.assert_allclose(np.concatenate(roll["controls"], -1)[j], us, atol=1e-4)
        np.testing.assert_allclose(roll["value"][j], value, rtol=1e-5, atol=1e-3)


def test_batched_rollout_equals_per_trajectory_loop_narrow_road():
    game = make_game("narrow_road")
    model = tiny_model(game, seed=4)
    starts = game.sample("gt", 2, np.random.default_rng(6))
    roll = rollout(game, autograd_costates(model), starts).numpy()
    assert roll["x"].shape == (2, 151, 8)
    for j in range(len(starts)):
        np.testing.assert_allclose(roll["x"][j], reference_loop_narrow_road(game, model, starts[j]),
                                   rtol=1e-6, atol=1e-5)


def test_rollout_rejects_bad_input():
    game = make_game("intersection")
    model = tiny_model(game)
    with pytest.raises(ValueError, match="integrator"):
        rollout(game, autograd_costates(model), np.zeros((1, 4)), integrator="leapfrog")
    with pytest.raises(ValueError, match=r"\[N, 4\]"):
        rollout(game, autograd_costates(model), np.zeros((1, 3)))


@pytest.mark.parametrize("batched_grad", [True, False])
def test_costates_are_each_players_gradient(batched_grad):
    game = make_game("narrow_road")
    model = tiny_model(game, seed=7)
    x = torch.as_tensor(game.sample("gt", 5, np.random.default_rng(8)))
    t = torch.linspace(0.0, 3.0, 5, dtype=torch.float64)
    v, p = autograd_costates(model, batched_grad=batched_grad)(t, x)
    assert v.shape == (5, 2) and p.shape == (5, 2, 8) and p.dtype == torch.float64
    for i in range(2):
        xi = x.float().requires_grad_(True)
        (g,) = torch.autograd.grad(model(t.float(), xi)[:, i].sum(), xi)
        np.testing.assert_allclose(p[:, i].numpy(), g.numpy(), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(v.numpy(), model(t.float(), x.float()).detach().numpy(), rtol=1e-6)


class _Scaled(torch.nn.Module):
    def __init__(self, inner: torch.nn.Module, factor: float):
        super().__init__()
        self.inner, self.factor = inner, factor

    def forward(self, t: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return self.inner(t, x) * self.factor


def test_costate_gain_acts_like_a_scaled_value_for_the_controls():
    """The reference script's fixed inverse scale (gain s/10) is the feedback law of the value scaled by the
    gain: same trajectories and controls; the model's own values stay unscaled; the default gain is the law."""
    game = make_game("intersection")
    model = tiny_model(game)
    x0 = game.sample("gt", 8, np.random.default_rng(3))
    buggy = rollout(game, autograd_costates(model), x0, costate_gain=0.1)
    scaled = rollout(game, autograd_costates(_Scaled(model, 0.1)), x0)
    plain = rollout(game, autograd_costates(model), x0)
    torch.testing.assert_close(buggy.x, scaled.x)
    torch.testing.assert_close(buggy.controls[0], scaled.controls[0])
    torch.testing.assert_close(buggy.model_value, scaled.model_value / 0.1)  # values are not rescaled
    assert not torch.allclose(buggy.x, plain.x)
    torch.testing.assert_close(rollout(game, autograd_costates(model), x0, costate_gain=1.0).x, plain.x)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="costate_gain"):
            rollout(game, autograd_costates(model), x0, costate_gain=bad)
