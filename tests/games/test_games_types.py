"""The parametric Case 1 (``intersection_types``: the player types in the state): exact derivatives, and at
fixed types the same equilibria, values and costates as Case 1 itself."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from games.pmp.solve import Solver, SolverSettings, resample
from games.registry import make_game


@pytest.mark.parametrize("penalty", ["shared", "per_player"])
def test_the_state_cost_derivatives_over_distances_and_types_are_exact(penalty):
    game = make_game("intersection_types", penalty=penalty)
    rng = np.random.default_rng(0)
    box = game.domain("hj")
    x = rng.uniform(box.lower, box.upper, size=(64, 6))
    x[:, 0], x[:, 3] = rng.uniform(30, 42, 64), rng.uniform(30, 42, 64)  # inside the windows' slopes
    grad, hess = game.state_cost_derivatives(x)
    xt = torch.tensor(x, requires_grad=True)
    q = game.state_cost(xt)
    for p in range(2):
        g = torch.autograd.grad(q[:, p].sum(), xt, create_graph=True)[0]
        h = torch.stack([torch.autograd.grad(g[:, k].sum(), xt, retain_graph=True)[0] for k in range(6)], 1)
        np.testing.assert_allclose(g.detach().numpy(), grad[:, p], rtol=1e-9, atol=1e-9 * np.abs(grad).max())
        np.testing.assert_allclose(h.detach().numpy(), hess[:, p], rtol=1e-9, atol=1e-9 * np.abs(hess).max())
    assert np.abs(grad[:, :, [2, 5]]).max() > 1  # the types matter: dq/dtheta is not zero


@pytest.mark.parametrize("types, thetas", [(("a", "na"), (1.0, 5.0)), (("na", "na"), (5.0, 5.0))])
def test_at_fixed_types_the_equilibrium_is_case_1s(types, thetas):
    case1, parametric = make_game("intersection", types=types), make_game("intersection_types")
    x0 = np.array([17.0, 22.0, 18.0, 21.0])
    fixed = Solver(case1, SolverSettings()).solve(x0)
    typed = Solver(parametric, SolverSettings()).solve(np.array([*x0[:2], thetas[0], *x0[2:], thetas[1]]))
    assert fixed.converged and typed.converged and len(fixed.equilibria) == len(typed.equilibria)
    np.testing.assert_allclose(typed.chosen.values, fixed.chosen.values, rtol=1e-5)
    t = np.linspace(0, 3, 31)
    a, b = resample(case1, fixed.chosen.sol, t), resample(parametric, typed.chosen.sol, t)
    dv = [0, 1, 3, 4]
    np.testing.assert_allclose(b["x"][:, dv], a["x"], atol=1e-3)
    np.testing.assert_allclose(b["costate"][:, :, dv], a["costate"], atol=1e-3 * np.abs(a["costate"]).max())
    np.testing.assert_allclose(b["x"][:, [2, 5]], np.tile(thetas, (31, 1)))  # the types never change


def test_the_fixed_type_domains_hold_the_types_and_the_open_ones_span_them():
    game = make_game("intersection_types")
    starts = game.sample("gt-a-na", 50, np.random.default_rng(1))
    assert np.all(starts[:, 2] == 1.0) and np.all(starts[:, 5] == 5.0)
    spread = game.sample("gt", 200, np.random.default_rng(1))
    assert spread[:, [2, 5]].min() < 1.2 and spread[:, [2, 5]].max() > 4.8
    assert game.collides(np.array([36.0, 20.0, 5.0, 36.0, 20.0, 1.0]))  # the type-a box whatever the types
    assert not game.collides(np.array([33.0, 20.0, 5.0, 36.0, 20.0, 5.0]))
