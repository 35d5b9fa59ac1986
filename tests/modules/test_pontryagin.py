"""Pontryagin rollouts (PR): the costate equation from two routes, the backward rollout against closed forms and
against the PMP ground truth, the method's loss terms at the closed-form value and away from it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from configs.loader import validate
from games.integrate import step
from games.registry import make_game
from modules import losses
from modules.learners import build_learner
from modules.problems import Evaluation


def _lq_config(data: dict | None = None, **method) -> object:
    return validate({
        "game": {"name": "lq"}, "network": {"width": 16, "depth": 2, "players": "two_head"},
        "method": {"name": "pontryagin", "normalisers": {"value_rollout": 1, "costate_rollout": 1},
                   "rollout_starts": 16, "rollout_steps": 200, **method},
        **({"data": data} if data else {}), "trainer": {"max_steps": 8}})


@pytest.mark.parametrize("name, params", [("intersection", {"types": ("a", "na")}), ("narrow_road", {}), ("lq", {})])
def test_the_costate_equation_is_the_same_by_its_analytic_derivatives_and_by_autograd(name, params):
    game = make_game(name, **params)
    rng = np.random.default_rng(0)
    box = game.domain("hj")
    x = rng.uniform(box.lower, box.upper, size=(64, game.state_dim))
    if name == "intersection":  # near the collision zone, where the penalty's gradient is large
        x[:, 0] = rng.uniform(30, 42, 64)
        x[:, 2] = rng.uniform(30, 42, 64)
    p = rng.normal(size=(64, 2, game.state_dim)) * 10
    analytic = game.costate_rate(x, p)
    by_autograd = game.costate_rate(torch.tensor(x), torch.tensor(p)).numpy()
    assert np.abs(analytic).max() > 1  # not a vacuous comparison
    np.testing.assert_allclose(by_autograd, analytic, rtol=1e-9, atol=1e-9)


def _closed_loop(game, x0: torch.Tensor, dt: float, steps: int, gain: float = 1.0):
    """The LQ game's closed-form feedback Nash trajectory (costates scaled by ``gain``): x, held controls, t."""
    x, states, held = x0, [x0], []
    for k in range(steps):
        u = game.controls(gain * game.costate(torch.tensor(k * dt, dtype=x.dtype), x))
        x = step(game, x, u, dt)
        held.append(u)
        states.append(x)
    controls = [torch.stack([u[i] for u in held], 1) for i in range(2)]
    return torch.stack(states, 1), controls, dt * torch.arange(steps + 1)


def test_the_backward_costate_along_the_closed_form_trajectory_is_the_closed_form_gradient():
    game = make_game("lq")
    x0 = torch.tensor(np.random.default_rng(1).uniform(-1, 1, size=(32, 2)), dtype=torch.float64)
    for steps, tolerance in ((100, 3e-2), (400, 8e-3)):  # first order in dt: 4x the steps, ~4x closer
        dt = game.horizon / steps
        x, controls, t = _closed_loop(game, x0, dt, steps)
        costate, value = losses.pontryagin_targets(game, x, controls, dt)
        exact_costate = game.costate(t[None, :], x)
        exact_value = game.value(t[None, :], x)
        scale = exact_costate.abs().max()
        assert (costate - exact_costate).abs().max() < tolerance * scale, steps
        assert (value - exact_value).abs().max() < tolerance * exact_value.abs().max(), steps
    assert torch.equal(costate[:, :, 0, 1], torch.zeros_like(costate[:, :, 0, 1]))  # decoupled: no cross costate


def _closed_form_evaluate(game, gain: float):
    def evaluate(points: dict, create_graph: bool = True) -> Evaluation:
        t = game.horizon - points["time_to_go"]
        return Evaluation(value=gain * game.value(t, points["x"]), costate=gain * game.costate(t, points["x"]))
    return evaluate


def test_the_rollout_losses_vanish_at_the_closed_form_value_and_not_at_a_perturbed_one():
    config = _lq_config()
    starts = {"starts": torch.tensor(np.random.default_rng(2).uniform(-1, 1, size=(16, 2)), dtype=torch.float64)}
    terms = {}
    for gain in (1.0, 1.3):
        learner = build_learner(config)
        learner.problem.evaluate = _closed_form_evaluate(learner.problem.game, gain)  # the network: a closed form
        terms[gain] = {k: float(v) for k, v in learner.loss_terms(starts, 0).items()}
    assert set(terms[1.0]) == {"loss_costate_rollout", "loss_value_rollout"}
    for name in terms[1.0]:
        assert terms[1.3][name] > 20 * terms[1.0][name], (name, terms)


def test_the_backward_costate_along_a_pmp_trajectory_is_its_stored_costate():
    """Case 1 (a,a): one equilibrium of the PMP solver, resampled on a fine grid, with its open-loop controls;
    integrating the costates backward along it from its terminal state reproduces the solver's costates."""
    from games.pmp.solve import Solver, SolverSettings, resample

    game = make_game("intersection", types=("a", "a"))
    result = Solver(game, SolverSettings()).solve(np.array([15.0, 18.0, 16.5, 20.0]))
    assert result.converged
    steps = 1500
    t = np.linspace(0.0, game.horizon, steps + 1)
    path = resample(game, result.chosen.sol, t)
    x = torch.tensor(path["x"])[None]
    # held controls of each step: the solver's controls at its midpoint
    mid = resample(game, result.chosen.sol, 0.5 * (t[1:] + t[:-1]))["controls"]
    costate, value = losses.pontryagin_targets(game, x, [torch.tensor(u)[None] for u in mid], game.horizon / steps)
    stored = torch.tensor(path["costate"])[None]
    assert stored.abs().max() > 1
    assert (costate - stored).abs().max() < 1e-2 * stored.abs().max()
    assert (value - torch.tensor(path["value"])[None]).abs().max() < 1e-2 * value.abs().max()


def test_one_training_step_moves_the_network_toward_the_rollout_targets():
    torch.manual_seed(0)
    config = _lq_config(rollout_steps=20)
    learner = build_learner(config).double()
    starts = {"starts": torch.tensor(np.random.default_rng(3).uniform(-1, 1, size=(16, 2)))}
    optimiser = torch.optim.Adam(learner.parameters(), lr=1e-2)
    first = None
    for _ in range(60):
        optimiser.zero_grad()
        loss = learner.total_loss(learner.loss_terms(starts, 0), 0)
        first = float(loss.detach()) if first is None else first
        loss.backward()
        optimiser.step()
    assert float(loss.detach()) < 0.3 * first



def test_resampling_re_draws_the_starts_of_largest_loss_and_keeps_its_pool_in_the_state():
    config = _lq_config(rollout_steps=10, resample_share=0.25, resample_pool=32)
    torch.manual_seed(0)
    learner = build_learner(config).double()
    assert {"pool_starts", "pool_loss"} <= set(learner.state_dict())  # in every checkpoint
    rng = np.random.default_rng(5)
    first = torch.tensor(rng.uniform(-1, 1, size=(16, 2)))
    learner.loss_terms({"starts": first}, 0)  # an empty pool: all 16 new starts go in, with their losses
    assert int(torch.isfinite(learner.pool_loss).sum()) == 16
    # each start's pool loss is its own rollout loss: the first start alone, same weights, gives the same number
    alone = build_learner(config).double()
    alone.load_state_dict(learner.state_dict(), strict=False)
    alone.pool_loss.fill_(-torch.inf)
    alone.loss_terms({"starts": first[:1]}, 0)
    index = int((learner.pool_starts == first[0]).all(1).nonzero()[0])
    assert torch.isclose(alone.pool_loss.max(), learner.pool_loss[index])
    # the next step re-draws the 4 (a quarter of 16) of largest loss, in place of its last 4 new starts
    worst = torch.topk(learner.pool_loss, 4).indices
    expected = learner.pool_starts[worst].clone()
    starts, chosen = learner._with_pool(torch.tensor(rng.uniform(-1, 1, size=(16, 2))))
    assert torch.equal(starts[12:], expected) and torch.equal(chosen, worst)
    learner.loss_terms({"starts": torch.tensor(rng.uniform(-1, 1, size=(16, 2)))}, 1)
    assert int(torch.isfinite(learner.pool_loss).sum()) == 28  # 12 new ones added, the 4 re-used updated


# ------------------------------------------------------------------ the further ingredients (PNO's)
def _closed_form_evaluate_with_time(game, gain: float):
    """The LQ closed form times ``gain`` as the network, with ``dV/dtau`` (by autograd through ``t``)."""
    def evaluate(points: dict, create_graph: bool = True) -> Evaluation:
        time_to_go = points["time_to_go"].detach().requires_grad_(True)
        with torch.enable_grad():
            value = gain * game.value(game.horizon - time_to_go, points["x"])
            dvalue_dtau = torch.stack([torch.autograd.grad(value[:, i].sum(), time_to_go, retain_graph=True)[0]
                                       for i in range(2)], dim=1)
        costate = gain * game.costate(game.horizon - time_to_go.detach(), points["x"])
        return Evaluation(value=value.detach(), costate=costate, dvalue_dtau=dvalue_dtau.detach())
    return evaluate


def _collocation(game, n: int = 64, terminal: int = 16, seed: int = 7) -> dict:
    rng = np.random.default_rng(seed)
    time_to_go = rng.uniform(0, game.horizon, n)
    time_to_go[-terminal:] = 0.0
    return {"time_to_go": torch.tensor(time_to_go), "x": torch.tensor(rng.uniform(-1, 1, size=(n, 2)))}


INGREDIENTS = {"normalisers": {"value_rollout": 1, "costate_rollout": 1, "hji": 1, "boundary": 1,
                               "boundary_costate": 1}, "pretrain_steps": 2,
               "data": {"collocation_points": 64, "terminal_points": 16, "time_window": {"start_step": 2}}}


def test_the_hji_and_terminal_terms_vanish_at_the_closed_form_value_and_not_at_a_perturbed_one():
    config = _lq_config(**INGREDIENTS)
    game = make_game("lq")
    points = _collocation(game)
    terms = {}
    for gain in (1.0, 1.3):
        learner = build_learner(config)
        learner.problem.evaluate = _closed_form_evaluate_with_time(learner.problem.game, gain)
        terms[gain] = {**{k: float(v) for k, v in learner.physics_terms(points, 3).items()},
                       **{k: float(v) for k, v in learner.terminal_terms(points).items()}}
    assert set(terms[1.0]) == {"loss_hji", "loss_boundary", "loss_boundary_costate"}
    for name in terms[1.0]:
        assert terms[1.0][name] < 1e-12, (name, terms)
        assert terms[1.3][name] > 1e-3, (name, terms)


def test_the_phases_ask_for_their_batch_keys_and_give_their_terms():
    config = _lq_config(**INGREDIENTS, rollout_steps=10)
    learner = build_learner(config).double()
    game = learner.problem.game
    assert learner.batch_keys(0) == learner.batch_keys(1) == ("collocation",)  # pre-training: no rollouts
    assert learner.batch_keys(2) == ("starts", "collocation")
    points = _collocation(game)
    assert set(learner.loss_terms({"collocation": points}, 0)) == {"loss_boundary", "loss_boundary_costate"}
    batch = {"collocation": points, "starts": torch.tensor(np.random.default_rng(1).uniform(-1, 1, size=(16, 2)))}
    # step 2 opens the time window (its first step is boundary-only, as SSL's); from step 3 on the HJI residual
    assert set(learner.loss_terms(batch, 2)) == {"loss_costate_rollout", "loss_value_rollout", "loss_boundary"}
    assert set(learner.loss_terms(batch, 3)) == {"loss_costate_rollout", "loss_value_rollout", "loss_boundary",
                                                 "loss_hji"}


def test_residual_re_drawing_keeps_exactly_the_starts_at_or_above_the_mean_residual():
    config = _lq_config(residual_resample=True, rollout_starts=6)
    learner = build_learner(config).double()
    assert {"current_starts", "current_drawn"} <= set(learner.state_dict())  # in every checkpoint
    first = torch.arange(12.0, dtype=torch.float64).reshape(6, 2)
    assert torch.equal(learner._residual_starts(first, 0), first)  # the first time: the batch's new starts
    residual = torch.tensor([1.0, 5.0, 3.0, 7.0, 4.0, 0.0], dtype=torch.float64)  # mean 10/3: keep 5, 7, 4
    seen = {}

    def scores(points, step):
        seen["x"], seen["time_to_go"] = points["x"].clone(), points["time_to_go"].clone()
        return residual

    learner.collocation_scores = scores
    fresh = -torch.arange(12.0, dtype=torch.float64).reshape(6, 2) - 1
    chosen = learner._residual_starts(fresh, 1)
    assert torch.equal(seen["x"], first) and torch.all(seen["time_to_go"] == learner.problem.horizon)
    assert torch.equal(chosen, torch.cat([first[[1, 3, 4]], fresh[:3]]))  # kept in order, then new ones
    assert torch.equal(learner.current_starts, chosen)


def test_config_refuses_residual_and_loss_re_drawing_together_and_half_of_the_hji_terms():
    with pytest.raises(ValueError, match="method.residual_resample"):
        _lq_config(residual_resample=True, resample_share=0.5)
    with pytest.raises(ValueError, match="hji and boundary"):
        _lq_config(normalisers={"value_rollout": 1, "costate_rollout": 1, "hji": 1})
    with pytest.raises(ValueError, match="method.normalisers.boundary_costate: no term uses it"):
        _lq_config(normalisers={"value_rollout": 1, "costate_rollout": 1, "boundary_costate": 1})
    with pytest.raises(ValueError, match="method.pretrain_steps"):
        _lq_config(pretrain_steps=2)
    with pytest.raises(ValueError, match="method.costate_head: .*costate_consistency"):
        _lq_config(costate_head=True)
    with pytest.raises(ValueError, match="method.normalisers.costate_consistency: no term uses it"):
        _lq_config(normalisers={"value_rollout": 1, "costate_rollout": 1, "costate_consistency": 1})


HEAD = {"costate_head": True, "normalisers": {"value_rollout": 1, "costate_rollout": 1, "costate_consistency": 1}}


def test_the_costate_head_drives_the_rollouts_and_the_value_gradient_is_fitted_to_it():
    torch.manual_seed(0)
    learner = build_learner(_lq_config(**HEAD, rollout_steps=10)).double()
    starts = torch.tensor(np.random.default_rng(5).uniform(-1, 1, size=(16, 2)))
    before = learner.rollout(starts)[0]
    with torch.no_grad():  # the value network's gradient no longer steers: the trajectories do not move
        for parameter in learner.problem.network.parameters():
            parameter.mul_(3.0)
    assert torch.equal(learner.rollout(starts)[0], before)
    with torch.no_grad():
        for parameter in learner.costate_network.parameters():
            parameter.mul_(3.0)
    assert not torch.allclose(learner.rollout(starts)[0], before)
    terms = learner.loss_terms({"starts": starts}, 0)
    assert set(terms) == {"loss_costate_rollout", "loss_costate_consistency", "loss_value_rollout"}
    value_params = list(learner.problem.network.parameters())
    head_params = list(learner.costate_network.parameters())
    # the head learns from the Pontryagin targets only, the value's gradient from the head only
    grads = torch.autograd.grad(terms["loss_costate_rollout"], value_params + head_params, allow_unused=True)
    assert all(g is None for g in grads[:len(value_params)]) and any(g is not None for g in grads[len(value_params):])
    grads = torch.autograd.grad(terms["loss_costate_consistency"], value_params + head_params, allow_unused=True)
    assert any(g is not None for g in grads[:len(value_params)]) and all(g is None for g in grads[len(value_params):])


def test_with_the_costate_head_its_terms_vanish_at_the_closed_form_costate_and_not_at_a_perturbed_one():
    config = _lq_config(**HEAD)
    starts = torch.tensor(np.random.default_rng(2).uniform(-1, 1, size=(16, 2)), dtype=torch.float64)
    terms = {}
    for gain in (1.0, 1.3):
        learner = build_learner(config).double()
        game = learner.problem.game
        learner.problem.evaluate = _closed_form_evaluate(game, 1.0)

        def head(points, gain=gain, game=game):
            return gain * game.costate(game.horizon - points["time_to_go"], points["x"])
        learner.head_costate = head  # the head a closed form too (it drives the rollouts)
        terms[gain] = {k: float(v) for k, v in learner.loss_terms({"starts": starts}, 0).items()}
    assert terms[1.3]["loss_costate_rollout"] > 20 * terms[1.0]["loss_costate_rollout"], terms
    assert terms[1.0]["loss_costate_consistency"] < 1e-12 < 1e-3 < terms[1.3]["loss_costate_consistency"], terms


def test_fitted_targets_are_drawn_every_k_steps_and_a_copy_from_the_state_goes_on_with_the_same_ones():
    config = _lq_config(rollout_steps=10, target_refresh_steps=3)
    torch.manual_seed(0)
    learner = build_learner(config).double()
    assert {"fitted_x", "fitted_costate", "fitted_value", "fitted_time_to_go", "fitted_step"} <= set(
        learner.state_dict())
    drawn, rollout = [], learner.rollout

    def counted(starts):
        drawn.append(starts.clone())
        return rollout(starts)

    learner.rollout = counted
    rng = np.random.default_rng(4)
    batches = [{"starts": torch.tensor(rng.uniform(-1, 1, size=(16, 2)))} for _ in range(7)]
    terms = [learner.loss_terms(batches[k], k) for k in range(5)]
    assert len(drawn) == 2 and torch.equal(drawn[1], batches[3]["starts"])  # steps 0 and 3
    assert int(learner.fitted_step) == 3
    # a learner rebuilt from the state at step 4 fits the same targets at step 5 and draws new ones at step 6
    copy = build_learner(config).double()
    copy.load_state_dict(learner.state_dict())
    for k in (5, 6):
        a, b = learner.loss_terms(batches[k], k), copy.loss_terms(batches[k], k)
        assert all(torch.equal(a[name], b[name]) for name in a)
    assert len(drawn) == 3 and torch.equal(drawn[2], batches[6]["starts"])
    assert terms[1]["loss_value_rollout"].item() == pytest.approx(terms[0]["loss_value_rollout"].item())
