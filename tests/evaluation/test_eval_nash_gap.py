"""The Nash gap: zero at the LQ game's Nash feedback, the exact best response of a perturbed profile, the
opponent's reaction inside the best response, the closed loop replayed, refused settings, the PMP open-loop gap.

The reference answers are the best responses of the *discretised* problem the rollout solves (explicit Euler for
the LQ game, the rectangle rule for the running cost), from the discrete Riccati recursion: the continuous
Riccati solution differs from it by O(dt), which would blur the small gaps checked here."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
import torch
from eval_helpers import LQValue, scripted, tiny_model

from evaluation.closed_loop import autograd_costates, rollout
from evaluation.nash_gap import (
    best_response,
    feedback_policy,
    nash_gap,
    nash_gap_metrics,
    open_loop_gap,
    replay,
    summarise,
)
from games import ops
from games.lq import LinearQuadratic
from games.registry import make_game

DT, STEPS = 0.05, 20  # T = 1 s


def riccati(A, B, Q, R, S, dt):
    """Discrete LQR ``x_{k+1} = A_k x_k + B u_k``, cost ``sum_k (x'Qx + u'Ru) dt + x_K' S x_K``: the cost-to-go
    matrix at the start and the gains ``u_k = -G_k x_k``."""
    P, gains = np.asarray(S, float), []
    for Ak in reversed(A):
        G = np.linalg.solve(R * dt + B.T @ P @ B, B.T @ P @ Ak)
        P = Q * dt + Ak.T @ P @ Ak - Ak.T @ P @ B @ G
        gains.append(G)
    return P, gains[::-1]


def lq_single_player(game, i, x0):
    """Player ``i``'s exact discrete best response in the decoupled LQ game (whatever the other does): cost
    ``P_0 x_i^2`` and the optimal control sequence ``[N, K]``."""
    q, r, s = game.q[i], game.r[i], game.s[i]
    P, gains = riccati([np.eye(1)] * STEPS, np.array([[DT]]), np.array([[q]]), np.array([[r]]), np.array([[s]]), DT)
    x, us = x0[:, i].copy(), []
    for G in gains:
        us.append(-G[0, 0] * x)
        x = x + DT * us[-1]
    return P[0, 0] * x0[:, i] ** 2, np.stack(us, axis=1)


def lq_feedback_cost(game, i, x0, scale=1.0):
    """Player ``i``'s discrete cost under the feedback of the closed-form value scaled by ``scale``:
    ``u = -scale P_i(t) x_i / r_i``."""
    q, r, s = game.q[i], game.r[i], game.s[i]
    x, J = x0[:, i].copy(), np.zeros(len(x0))
    for k in range(STEPS):
        u = -scale * game.riccati(k * DT, i) * x / r
        J += (r * u**2 + q * x**2) * DT
        x = x + DT * u
    return J + s * x**2


class Scaled(torch.nn.Module):
    """A value model's output times per-player factors (``[1, 1]``: unchanged; else a non-Nash profile). The
    factors are a float64 parameter, so the evaluation feeds the model float64 states."""

    def __init__(self, model: torch.nn.Module, factors: list[float]):
        super().__init__()
        self.model = model
        self.factors = torch.nn.Parameter(torch.tensor(factors, dtype=torch.float64), requires_grad=False)

    def forward(self, t: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return self.model(t, x) * self.factors


@pytest.fixture
def lq():
    return make_game("lq")


@pytest.fixture
def lq_model(lq):
    return scripted(Scaled(LQValue(list(lq.q), list(lq.r), list(lq.s), lq.horizon), [1.0, 1.0]))


STARTS = np.array([[1.0, -0.5], [0.3, 0.8], [-1.2, 0.1]])


@pytest.mark.slow
def test_lq_nash_feedback_has_only_the_discretisation_gap(lq, lq_model):
    results = nash_gap(lq, lq_model, STARTS, horizon_steps=STEPS, dt=DT, iterations=300)
    for i, br in enumerate(results):
        optimum, _ = lq_single_player(lq, i, STARTS)
        np.testing.assert_allclose(br.J_profile, lq_feedback_cost(lq, i, STARTS), rtol=1e-9)
        expected = br.J_profile - optimum  # the continuous Nash feedback is not quite optimal on the 0.05 s grid
        assert br.converged.all() and (br.iterations < 300).all()
        np.testing.assert_allclose(br.J_best, optimum, rtol=2e-6)
        np.testing.assert_allclose(br.gap, expected, rtol=0.02, atol=1e-7)
        assert (br.relative < 2e-3).all()  # against ~0.09 for the perturbed profile below
        assert (br.gap_raw >= -1e-12).all()


@pytest.mark.slow
def test_lq_perturbed_feedback_gap_is_the_riccati_best_response(lq, lq_model):
    """Player 1 uses half its Nash gain; its gain from deviating is the distance to the Riccati optimum, which is
    also the single-player optimal control (player 1's cost does not depend on player 2)."""
    model = scripted(Scaled(lq_model, [0.5, 1.0]))  # player 1 at half its Nash gain
    results = nash_gap(lq, model, STARTS, horizon_steps=STEPS, dt=DT, iterations=300)
    optimum, controls = lq_single_player(lq, 0, STARTS)
    br = results[0]
    np.testing.assert_allclose(br.J_profile, lq_feedback_cost(lq, 0, STARTS, scale=0.5), rtol=1e-9)
    np.testing.assert_allclose(br.gap, br.J_profile - optimum, rtol=1e-4)
    assert (br.relative > 0.05).all() and br.converged.all()
    np.testing.assert_allclose(br.controls[:, :, 0], controls, atol=2e-3)
    metrics = summarise(results, lq)
    assert metrics["nash_gap_1_mean"] == pytest.approx(float(np.mean(br.J_profile - optimum)), rel=1e-4)
    assert metrics["nash_gap_1_max"] == pytest.approx(float(np.max(br.J_profile - optimum)), rel=1e-4)
    assert metrics["nash_gap_1_rel_median"] > 25 * metrics["nash_gap_2_rel_median"]
    assert metrics["nash_gap_1_converged_fraction"] == 1.0 and metrics["nash_gap_1_br_collision_rate"] == 0.0


def test_nash_gap_metrics_is_the_summary_of_both_players(lq, lq_model):
    metrics = nash_gap_metrics(lq, lq_model, STARTS, horizon_steps=4, dt=DT, iterations=5)
    stats = ("mean", "median", "max", "rel_mean", "rel_median", "rel_max", "raw_min", "converged_fraction",
             "iterations_mean", "stationarity_max", "br_collision_rate")
    assert set(metrics) == {f"nash_gap_{p}_{s}" for p in (1, 2) for s in stats} | {"nash_gap_seconds"}
    for p in (1, 2):
        assert 0 <= metrics[f"nash_gap_{p}_median"] <= metrics[f"nash_gap_{p}_max"]
        assert 0 <= metrics[f"nash_gap_{p}_converged_fraction"] <= 1 and metrics[f"nash_gap_{p}_iterations_mean"] <= 5
    assert metrics["nash_gap_seconds"] > 0


@dataclass(frozen=True)
class CoupledLQ(LinearQuadratic):
    """Player 1 pays ``q_1 (x_1 - c x_2)^2``: its cost depends on player 2's state."""

    coupling: float = 0.8

    def state_cost(self, x, gamma=None):
        return ops.stack([self.q[0] * (x[..., 0] - self.coupling * x[..., 1]) ** 2, self.q[1] * x[..., 1] ** 2], -1)


class Tracking(torch.nn.Module):
    """``V_2 = -P_2(t) (x_2 - e x_1)^2``: player 2's feedback ``u_2 = -P_2 (x_2 - e x_1) / r_2`` reacts to player 1."""

    def __init__(self, lq_model: torch.nn.Module, e: float):
        super().__init__()
        self.lq_model, self.e = lq_model, e

    def forward(self, t: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        shifted = torch.stack([x[:, 0], x[:, 1] - self.e * x[:, 0]], dim=1)
        return torch.stack([self.lq_model(t, x)[:, 0], self.lq_model(t, shifted)[:, 1]], dim=1)


@pytest.mark.slow
def test_best_response_anticipates_the_opponents_feedback():
    """The best response to a feedback that reacts to player 1's state is a two-state Riccati problem, and it
    differs from the best response to the same opponent taken as not reacting (the test would catch a rollout
    that does not differentiate through the opponent's gradient)."""
    game, e = CoupledLQ(), 1.5
    lq_model = Scaled(LQValue(list(game.q), list(game.r), list(game.s), game.horizon), [1.0, 1.0])
    model = scripted(Tracking(lq_model, e))
    q1, r1, s1, c = game.q[0], game.r[0], game.s[0], game.coupling

    def optimum(e):
        a = [game.riccati(k * DT, 1) / game.r[1] for k in range(STEPS)]
        A = [np.array([[1.0, 0.0], [DT * a_k * e, 1.0 - DT * a_k]]) for a_k in a]
        Q = q1 * np.array([[1.0, -c], [-c, c * c]])
        P, _ = riccati(A, np.array([[DT], [0.0]]), Q, np.array([[r1]]), np.diag([s1, 0.0]), DT)
        return np.einsum("ni,ij,nj->n", STARTS, P, STARTS)

    x0 = torch.as_tensor(STARTS)
    br = best_response(game, 0, feedback_policy(game, model, 1), x0, torch.zeros(len(STARTS), STEPS, 1), dt=DT,
                       iterations=400)
    assert br.converged.all()
    np.testing.assert_allclose(br.J_best, optimum(e), rtol=1e-5)
    assert (np.abs(optimum(e) - optimum(0.0)) > 1e-2 * optimum(e)).all()


@pytest.mark.parametrize("bounds", [None, ([0.0] * 4, [200.0, 22.0, 200.0, 22.0])])
def test_closed_loop_controls_replay_the_closed_loop_and_the_gap_is_non_negative(bounds):
    """Also with state bounds that clip the speeds (the incomplete-information simulator's option)."""
    game = make_game("intersection", types=("a", "a"))
    model = tiny_model(game)
    starts = game.sample("gt", 4, np.random.default_rng(3))
    roll = rollout(game, autograd_costates(model), starts, steps=12, value_rule="left", state_bounds=bounds)
    assert bounds is None or roll.x[:, 1:, 1].max() <= 22.0 < starts[:, 1].max()
    for i in range(2):
        clip = None if bounds is None else tuple(torch.as_tensor(b, dtype=torch.float64) for b in bounds)
        x, applied = replay(game, i, roll.controls[i][:, :-1], feedback_policy(game, model, 1 - i),
                            roll.x[:, 0], 0.02, state_bounds=clip)
        # equal to the rounding of the float32 network's gradient (one seed here, vmapped seeds in the closed loop)
        np.testing.assert_allclose(x.detach().numpy(), roll.x.numpy(), rtol=1e-10)
        np.testing.assert_allclose(applied[1 - i].detach().numpy(), roll.controls[1 - i][:, :-1].numpy(), rtol=1e-6)
    results = nash_gap(game, model, starts, horizon_steps=12, iterations=8, state_bounds=bounds)
    for br in results:
        # the closed loop's cost (TorchScript re-optimises the network after its first calls: float32 rounding differs)
        np.testing.assert_allclose(br.J_profile, -roll.value[:, 0, br.player].numpy(), rtol=1e-9)
        assert (br.gap_raw >= -1e-9 * np.abs(br.J_profile)).all() and (br.gap >= 0).all()
        assert br.gap.max() > 0  # a random network is no equilibrium
        assert ((br.controls >= -5.0) & (br.controls <= 10.0)).all()
        assert br.controls.shape == (4, 12, 1) and br.x.shape == (4, 13, 4)
        assert np.isfinite(br.stationarity).all() and (br.iterations <= 8).all()


@pytest.mark.parametrize(("options", "field"), [({"gamma": math.inf}, "gamma:"), ({"iterations": 0}, "iterations:"),
                                                 ({"integrator": "leapfrog"}, "integrator:"), ({"lr": -1.0}, "lr:"),
                                                 ({"lr_final": 2.0}, "lr_final:"), ({"windows": 3}, "windows:")])
def test_refused_settings_name_their_field(lq, lq_model, options, field):
    kwargs = {"horizon_steps": 2, "dt": DT, "iterations": 3, **options}
    with pytest.raises(ValueError, match=f"^{field}"):
        nash_gap_metrics(lq, lq_model, STARTS, **kwargs)


@pytest.mark.slow
def test_pmp_ground_truth_has_a_small_open_loop_gap(real_test_set):
    """The PMP trajectories are open-loop equilibria: holding one player's ground-truth controls, the other gains
    little by deviating on the rollout's 0.02 s grid (about 1% of its cost on these starts, the discretisation:
    it falls about 4x per halving of the step), whereas a profile that is no equilibrium (both players' controls
    halved) leaves a gain many times larger."""
    from evaluation.testset import load_test_set

    test = load_test_set(real_test_set)
    gt = test.gt
    results = open_loop_gap(test.game, gt["t"], test.starts, gt["controls"], iterations=60)
    halved = open_loop_gap(test.game, gt["t"], test.starts, [0.5 * u for u in gt["controls"]], iterations=60)
    for br, off in zip(results, halved):
        assert (br.gap_raw >= 0).all() and (br.relative < 0.02).all()
        assert (off.relative > 20 * br.relative.max()).all()
