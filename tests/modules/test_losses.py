"""Loss terms on hand-made inputs, and the HJI residual on the LQ game's closed-form value."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from configs.experiment import NetworkConfig
from games.intersection import Intersection
from games.lq import LinearQuadratic
from modules import losses
from modules.problems import GameProblem


def test_terms_are_sums_not_means_and_boundary_norms_differ():
    a, b = torch.tensor([[1.0, -2.0], [0.5, 0.0]]), torch.zeros(2, 2)
    assert losses.loss_value(a, b).item() == 3.5
    assert losses.loss_costate(a.reshape(1, 2, 2), b.reshape(1, 2, 2)).item() == 3.5
    assert losses.loss_boundary(a, b, "l1").item() == 3.5
    assert losses.loss_boundary(a, b, "l2").item() == pytest.approx(np.sqrt(1 + 4 + 0.25))
    with pytest.raises(ValueError, match="boundary_norm"):
        losses.loss_boundary(a, b, "huber")
    assert losses.loss_hji(torch.tensor([[1.0, -1.0]])).item() == 2.0


def _lq_points(game, n, dtype=torch.float64, seed=0):
    generator = torch.Generator().manual_seed(seed)
    t = torch.rand(n, generator=generator, dtype=dtype) * game.horizon
    x = (torch.rand(n, 2, generator=generator, dtype=dtype) * 4 - 2)
    return t, x


def _lq_truth(game, t, x):
    """Closed-form value, dV/dtau (autograd of the closed form in t) and costate."""
    t = t.clone().requires_grad_(True)
    value = game.value(t, x)
    dvalue_dt = torch.stack([torch.autograd.grad(value[:, i].sum(), t, retain_graph=True)[0] for i in range(2)], -1)
    return value.detach(), -dvalue_dt, game.costate(t.detach(), x)


@pytest.mark.parametrize("scale", [1.0, 0.1])
def test_hji_residual_of_the_lq_closed_form_is_zero(scale):
    game = LinearQuadratic()
    t, x = _lq_points(game, 512)
    _, dvalue_dtau, costate = _lq_truth(game, t, x)
    residual = losses.hji_residual(game, x, scale * dvalue_dtau, scale * costate, scale)
    assert residual.shape == (512, 2)
    assert residual.abs().max().item() < 1e-10
    wrong = losses.hji_residual(game, x, scale * dvalue_dtau, scale * 1.1 * costate, scale)
    assert wrong.abs().mean().item() > 1e-3 * scale  # the residual does see a wrong costate


def test_a_network_fitted_to_the_lq_value_keeps_the_residual_small():
    """Fit values and costates of the closed form (the SL terms, two heads: the LQ players differ), then
    check the learner's own HJI residual on fresh points against the untrained network's."""
    torch.manual_seed(0)
    game = LinearQuadratic()
    problem = GameProblem(game, NetworkConfig(width=32, depth=3, players="two_head"))
    optimiser = torch.optim.Adam(problem.parameters(), lr=1e-2)
    decay = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, 600)

    def residual_mean(seed):
        t, x = _lq_points(game, 2048, torch.float32, seed)
        points = {"time_to_go": game.horizon - t, "x": x}
        evaluation = problem.evaluate(points, create_graph=False)
        return problem.residual(points, evaluation, None).abs().mean().item()

    before = residual_mean(99)
    for step in range(600):
        t, x = _lq_points(game, 512, torch.float64, step)
        value, _, costate = _lq_truth(game, t, x)
        points = {"time_to_go": (game.horizon - t).float(), "x": x.float(), "value": value.float(),
                  "costate": costate.float()}
        evaluation = problem.evaluate(points)
        loss = (losses.loss_value(evaluation.value, problem.value_target(points))
                + losses.loss_costate(evaluation.costate, problem.costate_target(points))) / 512
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        decay.step()
    after = residual_mean(99)
    t, x = _lq_points(game, 2048, torch.float32, 99)
    typical = game.value(t, x).abs().mean().item()  # mean |V|; a sign slip in tau would leave ~2|dV/dtau|
    assert after < 0.1 * before and after < 0.15 * typical, (before, after, typical)


def test_residual_uses_the_current_gamma_and_physical_player_indices():
    """Player 2's residual uses its own costate: swapping the two players' roles swaps the residuals."""
    game = Intersection()
    rng = np.random.default_rng(0)
    x = torch.tensor(game.sample("hj", 64, rng))
    costate = torch.randn(64, 2, 4, dtype=torch.float64)
    dvalue_dtau = torch.randn(64, 2, dtype=torch.float64)
    r = losses.hji_residual(game, x, dvalue_dtau, costate, 1.0)
    perm = [2, 3, 0, 1]
    r_swapped = losses.hji_residual(game, game.swap(x), dvalue_dtau.flip(1), costate.flip(1)[:, :, perm], 1.0)
    assert torch.allclose(r, r_swapped.flip(1))
    soft = losses.hji_residual(game, x, dvalue_dtau, costate, 1.0, gamma=0.001)
    assert not torch.allclose(r, soft)
