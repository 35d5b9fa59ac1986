"""The game API: controls, derivatives, backends, symmetry, penalties, closed forms, registry."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp

from games.base import Box
from games.intersection import Intersection
from games.lq import LinearQuadratic
from games.narrow_road import NarrowRoad
from games.registry import GAMES, make_game
from games.toy import SUPERVISED_POINTS, Toy1D

TYPE_PAIRS = [("a", "a"), ("a", "na"), ("na", "a"), ("na", "na")]
INTERSECTIONS = {f"intersection-{t1}-{t2}-{pen}": Intersection(types=(t1, t2), penalty=pen)
                 for t1, t2 in TYPE_PAIRS for pen in ("shared", "per_player")}
GAME_CASES = {name: make_game(name) for name in GAMES} | INTERSECTIONS
every_game = pytest.mark.parametrize("game", list(GAME_CASES.values()), ids=list(GAME_CASES))


def states(game, n=16, seed=0):
    """``n`` states from X_HJ and ``n`` near the collision region (where the penalty curvature is large)."""
    rng = np.random.default_rng(seed)
    x, near = game.sample("hj", n, rng), game.sample("hj", n, rng)
    if isinstance(game, Intersection):
        near[:, [0, 2]] = rng.uniform(30.0, 40.0, (n, 2))
    elif isinstance(game, NarrowRoad):
        rho, phi = rng.uniform(0.3, 3.0, n), rng.uniform(0, 2 * np.pi, n)
        near[:, 4] = game.R - near[:, 0] - rho * np.cos(phi)
        near[:, 5] = near[:, 1] + rho * np.sin(phi)
    return np.concatenate([x, near])


def control_grid_box(game, i):
    """Per control of player i: the box, with unbounded (+-1e9) controls replaced by [-100, 100]."""
    lo, hi = np.array(game.control_lower[i]), np.array(game.control_upper[i])
    wide = hi - lo > 1e6
    return np.where(wide, -100.0, lo), np.where(wide, 100.0, hi), wide


def close(actual, desired, rtol=1e-8):
    actual, desired = np.asarray(actual, dtype=float), np.asarray(desired, dtype=float)
    np.testing.assert_allclose(actual, desired, rtol=rtol, atol=rtol * max(1.0, np.abs(desired).max(initial=0)))


# ---------------------------------------------------------------- Hamiltonian maximiser
@every_game
def test_controls_maximise_the_hamiltonian_over_a_grid(game):
    rng = np.random.default_rng(1)
    m_states, n = 4, game.state_dim
    x = game.sample("hj", m_states, rng)
    costates = rng.normal(scale=10.0, size=(m_states, 2, n))
    fixed = []
    for i in (0, 1):
        lo, hi, wide = control_grid_box(game, i)
        span_lo, span_hi = np.where(wide, -60.0, lo - 0.3 * (hi - lo)), np.where(wide, 60.0, hi + 0.3 * (hi - lo))
        target = rng.uniform(span_lo, span_hi, (m_states, len(lo)))  # inside the box and beyond it
        costates[:, i, game.driven_indices(i)] = 2 * np.array(game.effort_weights[i]) * target
        fixed.append(rng.uniform(np.where(wide, -60.0, lo), np.where(wide, 60.0, hi), (m_states, len(lo))))
    u = game.controls(costates)
    for i in (0, 1):
        lo, hi, _ = control_grid_box(game, i)
        sizes = [20001] if len(lo) == 1 else [201, 301]
        axes = [np.linspace(lo[k], hi[k], sizes[k]) for k in range(len(lo))]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(lo))
        trial = list(fixed)
        trial[i] = np.broadcast_to(grid, (m_states,) + grid.shape)
        trial[1 - i] = np.broadcast_to(fixed[1 - i][:, None, :], (m_states, len(grid), fixed[1 - i].shape[-1]))
        h = game.hamiltonian(x[:, None, :], costates[:, None], trial)[..., i]
        best = grid[h.argmax(-1)]
        spacing = (hi - lo) / (np.array(sizes) - 1)
        assert np.all(np.abs(best - u[i]) <= spacing / 2 + 1e-9), (best, u[i])
        at_u = list(fixed)
        at_u[i] = u[i]
        h_star = game.hamiltonian(x, costates, at_u)[..., i]
        assert np.all(h_star >= h.max(-1) - 1e-9 * (1 + np.abs(h_star)))
        assert np.all((u[i] >= np.array(game.control_lower[i])) & (u[i] <= np.array(game.control_upper[i])))


# ---------------------------------------------------------------- analytic derivatives vs autograd
def autograd(fn, x, *args):
    """Batched Jacobian and Hessian of ``fn(x_row, *args_row)`` with respect to the row, float64."""
    xt = torch.tensor(x, dtype=torch.float64)
    at = [torch.tensor(a, dtype=torch.float64) for a in args]
    jac = torch.func.vmap(torch.func.jacrev(fn))(xt, *at)
    hess = torch.func.vmap(torch.func.jacrev(torch.func.jacrev(fn)))(xt, *at)  # reverse over reverse: no jit warning
    return jac.numpy(), hess.numpy()


@every_game
def test_drift_derivatives_match_autograd(game):
    x = states(game)
    p = np.random.default_rng(2).normal(size=x.shape) * 10
    jac, _ = autograd(game.drift, x)
    close(game.drift_jacobian(x), jac)
    _, curv = autograd(lambda xr, pr: (pr * game.drift(xr)).sum(), x, p)
    close(game.drift_curvature(x, p), curv)


@every_game
@pytest.mark.parametrize("gamma", [5.0, 0.5])
def test_state_cost_derivatives_match_autograd(game, gamma):
    x = states(game)
    grad, hess = autograd(lambda xr: game.state_cost(xr, gamma), x)
    g, h = game.state_cost_derivatives(x, gamma)
    close(g, grad)
    close(h, hess)


@every_game
def test_terminal_derivatives_match_autograd(game):
    x = states(game)
    grad, hess = autograd(game.terminal_loss, x)
    g, h = game.terminal_derivatives(x)
    close(g, grad)
    close(h, hess)


# ---------------------------------------------------------------- numpy and torch agree
@every_game
def test_numpy_and_torch_agree(game):
    x = states(game)
    rng = np.random.default_rng(3)
    p = rng.normal(scale=30.0, size=x.shape[:-1] + (2, game.state_dim))
    u = game.controls(p)
    xt, pt, ut = torch.tensor(x), torch.tensor(p), [torch.tensor(c) for c in u]
    for gamma in (None, 0.5, math.inf):
        close(game.state_cost(xt, gamma).numpy(), game.state_cost(x, gamma), rtol=1e-12)
        close(game.running_loss(xt, ut, gamma).numpy(), game.running_loss(x, u, gamma), rtol=1e-12)
        close(game.hamiltonian(xt, pt, ut, gamma).numpy(), game.hamiltonian(x, p, u, gamma), rtol=1e-12)
    close(game.terminal_loss(xt).numpy(), game.terminal_loss(x), rtol=1e-12)
    close(game.dynamics(xt, ut).numpy(), game.dynamics(x, u), rtol=1e-12)
    for ct, c in zip(game.controls(pt), u):
        close(ct.numpy(), c, rtol=1e-12)
    assert np.array_equal(game.collides(xt).numpy(), game.collides(x))


# ---------------------------------------------------------------- swap and symmetry
@every_game
def test_swap_exchanges_blocks_and_is_an_involution(game):
    x = states(game)
    n1, n2 = game.player_dims
    sx = game.swap(x)
    assert np.array_equal(sx[:, :n2], x[:, n1:]) and np.array_equal(sx[:, n2:], x[:, :n1])
    assert np.array_equal(game.swap(sx), x)
    assert torch.equal(game.swap(game.swap(torch.tensor(x))), torch.tensor(x))


def test_narrow_road_is_swap_symmetric():
    game = NarrowRoad()
    x = states(game)
    close(game.distance(game.swap(x)), game.distance(x), rtol=1e-14)
    for gamma in (None, math.inf):
        close(game.state_cost(game.swap(x), gamma), game.state_cost(x, gamma)[:, ::-1], rtol=1e-14)
    close(game.terminal_loss(game.swap(x)), game.terminal_loss(x)[:, ::-1], rtol=1e-14)
    assert np.array_equal(game.collides(game.swap(x)), game.collides(x))


@pytest.mark.parametrize("penalty", ["shared", "per_player"])
@pytest.mark.parametrize("types", TYPE_PAIRS)
def test_intersection_swap_exchanges_the_types(types, penalty):
    game, mirrored = Intersection(types=types, penalty=penalty), Intersection(types=types[::-1], penalty=penalty)
    x = states(game)
    close(game.state_cost(game.swap(x)), mirrored.state_cost(x)[:, ::-1], rtol=1e-14)
    close(game.terminal_loss(game.swap(x)), game.terminal_loss(x)[:, ::-1], rtol=1e-14)


@pytest.mark.parametrize("types", TYPE_PAIRS)
def test_intersection_penalties(types):
    shared, per_player = Intersection(types=types), Intersection(types=types, penalty="per_player")
    x = states(shared)
    q = shared.state_cost(x)
    assert np.array_equal(q[:, 0], q[:, 1])

    def sigma(d, theta, g=5.0):  # the paper's window, written out
        return 1 / (1 + np.exp(-g * (d - 35 + theta * 0.75))) / (1 + np.exp(g * (d - 35 - 0.75 - 3)))

    t1, t2 = (1.0 if t == "a" else 5.0 for t in types)
    d1, d2 = x[:, 0], x[:, 2]
    close(q[:, 0], 1e4 * sigma(d1, t1) * sigma(d2, t2))
    close(per_player.state_cost(x), np.stack([1e4 * sigma(d1, t1) * sigma(d2, 1.0),
                                              1e4 * sigma(d2, t2) * sigma(d1, 1.0)], -1))


# ---------------------------------------------------------------- hard penalty and collision test
# (d1, d2) -> (shared (a,na) pays, per-player (a,na) player 1 pays, player 2 pays, reference collision)
HAND_MADE = [
    ((36.0, 36.0), (1, 1, 1, True)),     # inside both type-a windows
    ((34.25, 38.75), (1, 1, 1, True)),   # on the edges (closed windows)
    ((36.0, 32.0), (1, 0, 1, False)),    # player 2 inside its na window only
    ((32.0, 36.0), (0, 0, 0, False)),    # player 1 outside its a window
    ((34.2, 36.0), (0, 0, 0, False)),    # just outside
    ((36.0, 38.8), (0, 0, 0, False)),    # just outside the far edge
]


@pytest.mark.parametrize("ds,expected", HAND_MADE)
def test_intersection_hard_penalty_and_collisions(ds, expected):
    x = np.array([ds[0], 20.0, ds[1], 20.0])
    shared, per_player = Intersection(types=("a", "na")), Intersection(types=("a", "na"), penalty="per_player")
    assert np.array_equal(shared.state_cost(x, math.inf), 1e4 * np.array([expected[0]] * 2))
    assert np.array_equal(per_player.state_cost(x, math.inf), 1e4 * np.array(expected[1:3]))
    assert shared.collides(x) == expected[3]
    assert shared.state_cost(torch.tensor(x), math.inf).tolist() == shared.state_cost(x, math.inf).tolist()
    # collision_box="types" uses each player's own window: (36, 32) collides for (a, na)
    assert Intersection(types=("a", "na"), collision_box="types").collides(x) == (expected[0] == 1)


@pytest.mark.parametrize("dx,dy,inside", [(1.0, 0.0, True), (1.5, 0.0, True), (0.0, -1.5, True), (0.0, 1.5, True),
                                          (1.6, 0.0, False), (0.0, 1.51, False), (1.2, 1.2, False), (0.0, 0.0, True)])
def test_narrow_road_hard_penalty_and_collisions(dx, dy, inside):
    game = NarrowRoad()
    px1, py1 = 30.0, 35.0
    x = np.array([px1, py1, 0.0, 20.0, game.R - px1 - dx, py1 + dy, 0.01, 19.0])
    assert game.distance(x) == pytest.approx(math.hypot(dx, dy), abs=1e-12)
    assert np.array_equal(game.state_cost(x, math.inf), np.full(2, 1e4 * inside))
    assert game.collides(x) == inside
    assert game.collides(game.swap(x)) == inside


def test_lq_never_collides():
    game = LinearQuadratic()
    x = states(game)
    assert not game.collides(x).any() and not game.collides(torch.tensor(x)).any()


# ---------------------------------------------------------------- LQ closed form
def test_lq_riccati_closed_form_matches_numerical_integration():
    game = LinearQuadratic()
    ts = np.linspace(0.0, game.horizon, 11)
    for i in (0, 1):
        q, r, s = game.q[i], game.r[i], game.s[i]
        sol = solve_ivp(lambda t, P, q=q, r=r: P**2 / r - q, (game.horizon, 0.0), [s], t_eval=ts[::-1],
                        rtol=1e-12, atol=1e-12)
        close(game.riccati(ts, i), sol.y[0][::-1], rtol=1e-9)


def test_lq_value_satisfies_hji_and_terminal_condition():
    game = LinearQuadratic()
    rng = np.random.default_rng(4)
    x, t = game.sample("xp", 64, rng), rng.uniform(0.05, 0.95, 64)
    eps = 1e-5
    dv_dt = (game.value(t + eps, x) - game.value(t - eps, x)) / (2 * eps)
    p = game.costate(t, x)
    u = game.controls(p)
    residual = dv_dt + (p * game.dynamics(x, u)[:, None, :]).sum(-1) - game.running_loss(x, u)
    assert np.abs(residual).max() < 1e-7
    close(np.concatenate(u, -1), -np.stack([game.riccati(t, i) * x[:, i] / game.r[i] for i in (0, 1)], -1))
    close(np.concatenate(game.feedback_controls(t, x), -1), np.concatenate(u, -1))
    close(game.value(game.horizon, x), -game.terminal_loss(x), rtol=1e-14)
    close(game.value(game.horizon, x), game.terminal_value(x), rtol=1e-14)


def test_lq_costate_is_the_value_gradient():
    game = LinearQuadratic()
    rng = np.random.default_rng(5)
    xt = torch.tensor(game.sample("hj", 32, rng), requires_grad=True)
    t = torch.tensor(rng.uniform(0.0, 1.0, 32))
    v = game.value(t, xt)
    grads = [torch.autograd.grad(v[:, i].sum(), xt, retain_graph=True)[0] for i in (0, 1)]
    close(game.costate(t, xt).detach().numpy(), torch.stack(grads, -2).numpy(), rtol=1e-12)
    close(game.costate(t.numpy(), xt.detach().numpy()), torch.stack(grads, -2).numpy(), rtol=1e-12)


# ---------------------------------------------------------------- toy
def test_toy_soft_value_solves_the_soft_problem():
    toy = Toy1D()
    for a in (0.5, 0.1, 0.01):
        x = np.linspace(-0.99, 0.99, 201)
        h = 1e-4 * a
        close((toy.soft_value(x + h, a) - toy.soft_value(x - h, a)) / (2 * h), toy.source(x, a), rtol=1e-6)
        assert abs(toy.soft_value(toy.boundary_x, a)) < 1e-15
        close(toy.soft_value(torch.tensor(x), a).numpy(), toy.soft_value(x, a), rtol=1e-14)
        close(toy.source(torch.tensor(x), a).numpy(), toy.source(x, a), rtol=1e-14)


def test_toy_soft_value_tends_to_the_exact_value():
    toy = Toy1D()
    x = np.concatenate([np.linspace(-1, -0.05, 50), np.linspace(0.05, 1, 50)])
    errors = [np.abs(toy.soft_value(x, a) - toy.exact_value(x)).max() for a in (0.1, 0.01, 1e-3, 1e-7)]
    assert all(e2 < e1 for e1, e2 in zip(errors, errors[1:])) and errors[-1] < 1e-5
    assert toy.exact_value(np.array(0.0)) == -0.5 and toy.domain == (-1.0, 1.0)
    for xs, v in SUPERVISED_POINTS:
        assert toy.exact_value(np.array(xs)) == v
    assert toy.exact_value(torch.tensor([-0.3, 0.3])).tolist() == [-1.0, 0.0]


# ---------------------------------------------------------------- registry and validation
@every_game
def test_constants_rebuild_the_game(game):
    constants = dict(game.constants())
    assert make_game(constants.pop("game"), **constants) == game


def test_registry_errors_name_the_field():
    with pytest.raises(ValueError, match="game: 'nope'"):
        make_game("nope")
    for name in GAMES:
        with pytest.raises(ValueError, match=f"^bogus: is not a parameter of the {name} game; known: "):
            make_game(name, bogus=1)
        with pytest.raises(ValueError, match=f"^gamma: 'abc' is not a float \\(a parameter of the {name} game"):
            make_game(name, gamma="abc")
    with pytest.raises(ValueError, match="domain: 'nope'"):
        make_game("narrow_road").domain("nope")


def test_box_rejects_bad_ranges():
    with pytest.raises(ValueError, match="component 1"):
        Box((0.0, 2.0), (1.0, 1.0))
    with pytest.raises(ValueError, match="same length"):
        Box((0.0,), (1.0, 1.0))
    with pytest.raises(ValueError, match="component 0"):
        Box((-math.inf,), (1.0,))
    assert Box((0.0, 1.0), (0.0, 2.0)).contains(np.array([0.0, 1.5]))


@pytest.mark.parametrize("kwargs,field", [({"types": ("a", "x")}, "types"), ({"types": ("a",)}, "types"),
                                          ({"types": "aa"}, "types"), ({"types": ("a", "a", "a")}, "types"),
                                          ({"penalty": "paper"}, "penalty"), ({"collision_box": "x"}, "collision_box")])
def test_intersection_rejects_bad_parameters(kwargs, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        Intersection(**kwargs)


def test_intersection_accepts_types_as_a_list():
    game = make_game("intersection", types=["a", "na"])
    assert game.types == ("a", "na") and hash(game) == hash(Intersection(types=("a", "na")))


@pytest.mark.parametrize("kwargs,field", [({"q": (0.0, 1.0)}, "q"), ({"r": (1.0,)}, "r"), ({"s": (-1.0, 1.0)}, "s")])
def test_lq_rejects_bad_weights(kwargs, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        LinearQuadratic(**kwargs)


@pytest.mark.parametrize("name", sorted(GAMES))
@pytest.mark.parametrize("gamma", [-1.0, 0.0, math.nan, -math.inf, "nan"])
def test_every_game_refuses_a_gamma_that_is_not_a_penalty_shape(name, gamma):
    with pytest.raises(ValueError, match=r"^gamma: .* is not a penalty shape; give a positive number"):
        make_game(name, gamma=gamma)
    with pytest.raises(ValueError, match=r"^gamma: "):
        GAMES[name](gamma=float(gamma))  # built directly, not through the registry


@pytest.mark.parametrize("name", sorted(GAMES))
@pytest.mark.parametrize("horizon", [0.0, -3.0, math.nan, math.inf])
def test_every_game_refuses_a_horizon_that_is_not_positive_and_finite(name, horizon):
    with pytest.raises(ValueError, match=r"^horizon: .* must be a positive, finite number of seconds"):
        make_game(name, horizon=horizon)


@pytest.mark.parametrize("name", sorted(GAMES))
def test_good_gamma_and_horizon_are_kept(name):
    game = make_game(name, gamma=math.inf, horizon=2.0)
    assert game.gamma == math.inf and game.horizon == 2.0
    assert make_game(name, gamma=0.001).gamma == 0.001


@pytest.mark.parametrize("override,field", [("game.params.gamma=-1", "gamma"), ("game.params.gamma=.nan", "gamma"),
                                            ("game.params.horizon=0", "horizon")])
def test_training_configs_refuse_them_too(override, field):
    from configs import load_config

    with pytest.raises(ValueError, match=f"game \\(intersection\\): {field}: "):
        load_config("intersection/hl-reference", [override])


# ---------------------------------------------------------------- the PMP solver's numpy specialisations
@every_game
def test_numpy_specialisations_equal_the_general_maths(game):
    """state_cost_terms, drift_vjp, control_input and the numpy dynamics are the general formulas."""
    x = states(game)
    rng = np.random.default_rng(5)
    p = rng.normal(scale=30.0, size=x.shape[:-1] + (2, game.state_dim))
    for gamma in (None, 0.5):
        q, g, h = game.state_cost_terms(x, gamma, hessian=True)
        g_ref, h_ref = game.state_cost_derivatives(x, gamma)
        close(q, game.state_cost(x, gamma), rtol=1e-12)
        close(g, g_ref, rtol=1e-12)
        close(h, h_ref, rtol=1e-12)
        q1, g1 = game.state_cost_terms(x, gamma)
        close(q1, q, rtol=1e-12)
        close(g1, g, rtol=1e-12)
    close(game.drift_vjp(x, p), np.einsum("...kn,...ik->...in", game.drift_jacobian(x), p), rtol=1e-12)
    u = game.controls(p)
    Bu = sum(u[i] @ game.input_matrix(i).T @ np.eye(game.state_dim)[game.block(i)] for i in (0, 1))
    close(game.control_input(u), Bu, rtol=1e-12)
    close(game.dynamics(x, u), game.drift(x) + Bu, rtol=1e-12)
