"""Proof of truth for the Pontryagin ground truth: the BVP, its Jacobians and the saved data."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import simpson

from games.pmp.bvp import PMPSystem
from games.pmp.solve import Solver, SolverSettings, resample
from games.registry import make_game

# (d1, v1, d2, v2) -> (V1, V2) at t=0 from the reference's data (none of them collides)
REFERENCE_VECTORS = [
    ((16.4721, 24.8473, 17.1302, 22.2621), (-65.150, -28.637)),
    ((18.7546, 21.0786, 19.2273, 20.3481), (-124.676, -57.136)),
    ((19.7366, 23.9812, 19.4668, 19.4082), (-17.511, -12.628)),
]


def _easy_start(game):
    """A start whose equilibrium the solver finds in well under a second: for the narrow road the cars
    start 4 m apart laterally, so the penalty (tested through the Jacobians above) stays small."""
    if game.name == "narrow_road":
        return np.array([17.0, 33.0, 0.0, 20.0, 18.0, 37.0, 0.0, 21.0])
    return game.sample("gt", 1, np.random.default_rng(4))[0]


def _games():
    return [make_game("intersection", types=("a", "a")), make_game("intersection", types=("na", "a")),
            make_game("intersection", types=("a", "na"), penalty="per_player"), make_game("narrow_road"),
            make_game("lq")]


def _random_augmented(game, system, rng, m=7):
    n = game.state_dim
    box = game.domain("hj")
    x = np.asarray(box.lower) + rng.random((m, n)) * (np.asarray(box.upper) - np.asarray(box.lower))
    if game.name == "intersection":
        k = min(3, m)
        x[:k, [0, 2]] = 35.0 + rng.normal(0, 1.0, (k, 2))  # inside the penalty windows: large curvature
    P = rng.normal(0, 3.0, (m, 2 * n))
    J = rng.normal(0, 10.0, (m, 2))
    return np.concatenate([x, P, J], axis=1).T


@pytest.mark.parametrize("game", _games(), ids=lambda g: f"{g.name}-{'-'.join(g.types)}")
def test_fun_jac_equals_finite_differences(game):
    rng = np.random.default_rng(0)
    x0 = game.sample("gt", 1, rng)[0]
    system = PMPSystem(game, x0, penalty_scale=0.7)
    y = _random_augmented(game, system, rng)
    t = np.linspace(0, game.horizon, y.shape[1])
    jac = system.fun_jac(t, y)
    fd = np.zeros_like(jac)
    for k in range(system.size):
        h = 1e-6 * (1 + np.abs(y[k]))
        yp, ym = y.copy(), y.copy()
        yp[k] += h
        ym[k] -= h
        fd[:, k] = (system.fun(t, yp) - system.fun(t, ym)) / (2 * h)
    scale = 1 + np.abs(fd)
    assert np.max(np.abs(jac - fd) / scale) < 1e-4


@pytest.mark.parametrize("game", _games(), ids=lambda g: f"{g.name}-{'-'.join(g.types)}")
def test_bc_jac_equals_finite_differences(game):
    rng = np.random.default_rng(1)
    system = PMPSystem(game, game.sample("gt", 1, rng)[0])
    y = _random_augmented(game, system, rng, m=2)
    ya, yb = y[:, 0], y[:, 1]
    dya, dyb = system.bc_jac(ya, yb)
    for point, analytic, other in ((0, dya, yb), (1, dyb, ya)):
        for k in range(system.size):
            base = ya if point == 0 else yb
            e = np.zeros_like(base)
            e[k] = 1e-6 * (1 + abs(base[k]))
            if point == 0:
                fd = (system.bc(base + e, other) - system.bc(base - e, other)) / (2 * e[k])
            else:
                fd = (system.bc(other, base + e) - system.bc(other, base - e)) / (2 * e[k])
            np.testing.assert_allclose(analytic[:, k], fd, rtol=1e-5, atol=1e-6)


def test_lq_bvp_equals_closed_form_value_and_gradient():
    game = make_game("lq")
    solver = Solver(game, SolverSettings(tol=1e-6, strategies=("consistent",)))
    t = np.linspace(0, game.horizon, 11)
    for x0 in game.sample("gt", 4, np.random.default_rng(2)):
        result = solver.solve(x0)
        assert result.converged
        out = resample(game, result.chosen.sol, t)
        np.testing.assert_allclose(out["value"], game.value(t, out["x"]), rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(out["costate"], game.costate(t, out["x"]), rtol=1e-4, atol=1e-6)
        # decoupled costs: the PMP value gradient over nearby starts is the closed-form gradient too
        assert len(result.equilibria) == 1


def test_lq_costate_matches_finite_difference_of_resolved_values():
    game = make_game("lq")
    solver = Solver(game, SolverSettings(tol=1e-7, strategies=("consistent",)))
    x0 = np.array([0.4, -0.3])
    p0 = resample(game, solver.solve(x0).chosen.sol, np.array([0.0]))["costate"][0]
    h = 1e-4
    fd = np.stack([(solver.solve(x0 + h * e).chosen.values - solver.solve(x0 - h * e).chosen.values) / (2 * h)
                   for e in np.eye(2)], axis=1)
    np.testing.assert_allclose(p0, fd, rtol=1e-4, atol=1e-5)


def _open_loop_costs(game, sol, x0, fine):
    """Costs of both players from ``x0`` with the equilibrium's open-loop controls held fixed (RK4 on
    state and accumulated running loss, controls linear between the points of ``fine``)."""
    n = game.state_dim
    P = sol.sol(fine)[n:3 * n].T.reshape(-1, 2, n)
    controls = game.controls(P)

    def f(z, u):
        x = z[:, :n]
        return np.concatenate([game.dynamics(x, u), game.running_loss(x, u)], axis=1)

    z = np.concatenate([np.asarray(x0, float), np.zeros(2)])[None]
    for k in range(len(fine) - 1):
        h = fine[k + 1] - fine[k]
        u0, u1 = [c[k:k + 1] for c in controls], [c[k + 1:k + 2] for c in controls]
        um = [(a + b) / 2 for a, b in zip(u0, u1)]
        k1 = f(z, u0)
        k2 = f(z + h / 2 * k1, um)
        k3 = f(z + h / 2 * k2, um)
        k4 = f(z + h * k3, u1)
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return z[0, n:] + game.terminal_loss(z[:, :n])[0]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["intersection", "narrow_road"])
def test_costate_is_open_loop_sensitivity_of_value(name):
    """p_i(0) = dV_i/dx0 with both players' open-loop controls held fixed (the adjoint identity).

    With coupled costs this is *not* the gradient of the re-solved equilibrium value over nearby
    starts (the other player's plan changes with x0): see the README, 'open-loop versus feedback'.
    """
    game = make_game(name)
    solver = Solver(game, SolverSettings(tol=1e-5, max_nodes=20000))
    x0 = np.array(REFERENCE_VECTORS[0][0]) if name == "intersection" else _easy_start(game)
    sol = solver.solve(x0).chosen.sol
    p0 = resample(game, sol, np.array([0.0]))["costate"][0]
    fine = np.linspace(0, game.horizon, 3001)
    fd = np.zeros_like(p0)
    for k in range(game.state_dim):
        e = np.zeros(game.state_dim)
        e[k] = 1e-4
        fd[:, k] = -(_open_loop_costs(game, sol, x0 + e, fine) - _open_loop_costs(game, sol, x0 - e, fine)) / 2e-4
    np.testing.assert_allclose(p0, fd, rtol=2e-3, atol=2e-3 * (1 + np.abs(p0).max()))


@pytest.mark.parametrize("x0,expected", REFERENCE_VECTORS)
def test_reference_vectors_reached(x0, expected):
    game = make_game("intersection", types=("a", "a"))
    result = Solver(game, SolverSettings()).solve(np.array(x0))
    assert result.converged
    v = result.chosen.values
    # the reference's equilibrium, or one with a higher welfare
    assert v.sum() >= sum(expected) - 0.05 * abs(sum(expected))
    if abs(v.sum() - sum(expected)) < 0.05 * abs(sum(expected)):
        np.testing.assert_allclose(v, expected, rtol=2e-3, atol=0.05)
    # the chosen trajectory stays out of the collision box
    fine = np.linspace(0, game.horizon, 601)
    assert not np.any(game.collides(result.chosen.sol.sol(fine)[:4].T))


@pytest.mark.parametrize("name", ["intersection", "narrow_road"])
def test_saved_value_is_integrated_running_loss_plus_terminal(name):
    game = make_game(name)
    solver = Solver(game, SolverSettings(tol=1e-4, max_nodes=20000))
    x0 = _easy_start(game)
    t = np.linspace(0, game.horizon, 1201)
    out = resample(game, solver.solve(x0).chosen.sol, t)
    l = game.running_loss(out["x"], out["controls"])
    for k in (0, 600):
        integral = simpson(l[k:], x=t[k:], axis=0) + game.terminal_loss(out["x"][-1])
        np.testing.assert_allclose(out["value"][k], -integral, rtol=2e-3, atol=2e-3)


@pytest.mark.parametrize("name", ["intersection", "narrow_road"])
def test_saved_controls_are_closed_form_of_saved_costates(name):
    game = make_game(name)
    solver = Solver(game, SolverSettings())
    t = np.linspace(0, game.horizon, 31)
    out = resample(game, solver.solve(_easy_start(game)).chosen.sol, t)
    for i in range(2):
        own = out["costate"][:, i, game.driven_indices(i)]
        expected = np.clip(own / (2 * np.array(game.effort_weights[i])), game.control_lower[i], game.control_upper[i])
        np.testing.assert_allclose(out["controls"][i], expected)
    # and they maximise the Hamiltonian over a grid of the control box
    h = game.hamiltonian(out["x"], out["costate"], out["controls"])
    rng = np.random.default_rng(6)
    for _ in range(50):
        trial = [c.copy() for c in out["controls"]]
        i = rng.integers(2)
        lo, hi = np.array(game.control_lower[i]), np.array(game.control_upper[i])
        trial[i] = lo + rng.random(trial[i].shape) * (hi - lo)
        assert np.all(game.hamiltonian(out["x"], out["costate"], trial)[:, i] <= h[:, i] + 1e-9)


# ---------------------------------------------------------------- the banded solver and the recorded equilibria
def _problem(name, seed, nodes=16, **params):
    """A game, one X_GT start's Pontryagin system, a uniform time grid and the game's plans from that start."""
    game = make_game(name, **params)
    x0 = game.sample("gt", 1, np.random.default_rng(seed))[0]
    system = PMPSystem(game, x0)
    t = np.linspace(0.0, game.horizon, nodes)
    return game, system, t, game.plans(t, x0)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["intersection", "narrow_road"])
def test_banded_solver_returns_scipys_solution(name):
    """games.pmp.collocation is scipy's solve_bvp with another linear solve: same mesh, iterations, status."""
    from scipy.integrate import solve_bvp

    from games.pmp.collocation import solve_bvp_separated
    from games.pmp.solve import _consistent_guesses, _reference_guess

    _, system, t, plans = _problem(name, 11)
    guesses = [_reference_guess(system, t, plans[0])] + list(_consistent_guesses(system, t, plans[:2], 1))
    statuses = []
    for y in guesses:
        kw = dict(fun_jac=system.fun_jac, bc_jac=system.bc_jac, tol=5e-3, max_nodes=1500)
        ours = solve_bvp_separated(system.fun, system.bc, t, y, n_left=system.n, **kw)
        ref = solve_bvp(system.fun, system.bc, t, y, **kw)
        assert (ours.status, ours.niter) == (ref.status, ref.niter)
        np.testing.assert_array_equal(ours.x, ref.x)
        if ref.status == 0:  # a failed solve's last iterate (1216 nodes, residuals 18 here) is noise
            np.testing.assert_allclose(ours.y, ref.y, rtol=1e-9, atol=1e-9 * np.abs(ref.y).max())
        statuses.append(ref.status)
    assert statuses.count(0) >= 2


def test_banded_solver_refuses_boundary_conditions_that_are_not_separated():
    from games.pmp.collocation import solve_bvp_separated

    game = make_game("intersection")
    system = PMPSystem(game, game.sample("gt", 1, np.random.default_rng(0))[0])
    t = np.linspace(0.0, game.horizon, 8)
    y = np.zeros((system.size, len(t)))
    with pytest.raises(ValueError, match="not separated"):  # the x(0) rows are not the last ones
        solve_bvp_separated(system.fun, system.bc, t, y, fun_jac=system.fun_jac, bc_jac=system.bc_jac, n_left=2)


def test_plans_swept_together_equal_plans_swept_one_by_one():
    from games.pmp.solve import _consistent_guesses

    _, system, t, plans = _problem("intersection", 3, types=("na", "a"))
    together = _consistent_guesses(system, t, plans, 1)
    for k, plan in enumerate(plans):
        np.testing.assert_allclose(together[k], _consistent_guesses(system, t, [plan], 1)[0], rtol=1e-12, atol=1e-12)


def _near_the_penalty(game, rng, m):
    """An augmented ``y[3n+2, m]`` around an X_GT start: states within and around the penalty's reach, the
    controls' costates on both sides of their bounds, everything else of the costates' size."""
    x0 = game.sample("gt", 1, rng)[0]
    y = rng.normal(size=(3 * game.state_dim + 2, m)) * 3
    y[:game.state_dim] += x0[:, None]
    if game.name == "narrow_road":
        y[[10, 22]] *= 100  # the steering costates
        y[[11, 23]] *= 4
        y[4] = game.R - y[0] - rng.normal(size=m) * 1.5  # the cars within and around the penalty's reach
    else:
        y[[0, 2]] = rng.uniform(28.0, 42.0, size=(2, m))  # every type's window (31.25 or 34.25 to 38.75) and beyond
        y[[0, 2], :2] = x0[[0, 2], None]  # two nodes at the start, far from the windows
        y[[5, 11]] = rng.normal(size=(2, m)) * 15 + 5  # u = p_v / 2 below -5, inside, above 10
    return y


GAMES_WRITTEN_OUT = [pytest.param("narrow_road", {}, id="narrow_road")] + [
    pytest.param("intersection", {"types": (t1, t2), "penalty": p}, id=f"intersection-{t1}-{t2}-{p}")
    for t1 in ("a", "na") for t2 in ("a", "na") for p in ("shared", "per_player")]


@pytest.mark.parametrize("name, params", GAMES_WRITTEN_OUT)
def test_written_out_pmp_system_equals_the_general_maths(name, params):
    """Case 1's and Case 2's pmp_rates and pmp_rates_jacobian (the solver's fast path) are PMPSystem's general
    formulas, at the full penalty and continuation's scaled ones; the hard penalty takes the general path."""
    game = make_game(name, **params)
    rng = np.random.default_rng(4)
    for scale in (1.0, 0.3, 0.01, 0.0):  # the game, continuation and homotopy stages
        system = PMPSystem(game, game.sample("gt", 1, rng)[0], penalty_scale=scale)
        for m in (5, 40):
            y = _near_the_penalty(game, rng, m)
            assert game.pmp_rates(y, None, scale) is not None
            np.testing.assert_allclose(system.fun(None, y), system.general_fun(None, y), rtol=1e-12, atol=0)
            np.testing.assert_allclose(system.fun_jac(None, y), system.general_fun_jac(None, y), rtol=1e-12, atol=0)
    if name == "intersection":
        assert game.pmp_rates(y, math.inf, 1.0) is None and game.pmp_rates_jacobian(y, math.inf, 1.0) is None
    # parametric Case 1 is not an Intersection (theta is in its state): the general formulas
    assert make_game("intersection_types").pmp_rates(np.zeros((20, 3)), None, 1.0) is None


@pytest.mark.parametrize("name, params", GAMES_WRITTEN_OUT)
def test_written_out_terminal_loss_equals_the_general_one(name, params):
    """pmp_terminal (the boundary conditions' fast path) gives terminal_loss's and terminal_derivatives'
    numbers bit for bit, at X_GT states and far from them."""
    game = make_game(name, **params)
    rng = np.random.default_rng(6)
    far = rng.normal(size=(50, game.state_dim)) * np.array([[0.0], [5.0]]).repeat(25, 0)  # half of them moved
    for x in game.sample("gt", 50, rng) + far:
        c, grad = game.pmp_terminal(x)
        np.testing.assert_array_equal(c, game.terminal_loss(x))
        np.testing.assert_array_equal(grad, game.terminal_derivatives(x)[0])
    assert make_game("intersection_types").pmp_terminal(np.zeros(6)) is None  # the general path


@pytest.mark.parametrize("name", ["intersection", "narrow_road"])
def test_reference_guesses_of_all_plans_equal_each_plan_propagated(name):
    from games.pmp.solve import _reference_guess, _reference_guesses

    game, system, t, plans = _problem(name, 8)
    together = _reference_guesses(system, t, plans)
    assert together.shape == (len(plans), system.size, len(t))
    for k, plan in enumerate(plans):
        np.testing.assert_allclose(together[k, :game.state_dim], system.propagate(t, list(plan))[0].T,
                                   rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(together[0], _reference_guess(system, t, plans[0]))


RECORDED = Path(__file__).parent / "data" / "pmp_equilibria.json"


@pytest.mark.parametrize("config", ["intersection-a-a", "intersection-a-na", "intersection-na-a",
                                    "intersection-na-na", "narrow_road"])
def test_same_equilibria_as_the_recorded_solver(config):
    """The first starts of a record of the solver of commit 9341e4c (bench/ground_truth_equal.py, which checks
    200 per configuration; 20 are kept here): its chosen strategy, values and equilibria, reproduced."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("gt_equal", Path(__file__).parents[2] / "bench" /
                                                  "ground_truth_equal.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    recorded = json.loads(RECORDED.read_text())[config]
    n = 6
    rows, _ = bench.solve_sample(config, n, sample=recorded["sample"])
    assert recorded["seed"] == bench.SEED
    assert bench.compare(recorded["rows"][:n], rows, rtol=1e-6) == []


# ---------------------------------------------------------------- starts solved side by side (run_batched)
def _outcome(r):
    """Everything a start's result says, for exact comparison."""
    return (r.converged, r.attempts, dict(r.failures),
            [(e.strategy, e.values.tolist(), e.sol.x.tolist(), e.sol.y.tolist(), e.sol.niter) for e in r.equilibria],
            r.chosen.strategy if r.chosen else None)


@pytest.mark.parametrize("name, params, settings, calls_ratio", [
    ("narrow_road", {}, SolverSettings(), 0.5),
    ("intersection", {"types": ("a", "na")}, SolverSettings(), 0.5),
    # continuation and homotopy stages: requests of several penalty scales (separate groups) pending at once
    ("narrow_road", {}, SolverSettings(strategies=("homotopy", "planned"), continuation_scales=(0.3, 1.0)), 0.75),
])
@pytest.mark.slow
def test_starts_side_by_side_give_exactly_the_solutions_one_by_one(name, params, settings, calls_ratio):
    game = make_game(name, **params)
    starts = game.sample("gt", 7, np.random.default_rng(5))
    alone = [Solver(game, settings).solve(x0) for x0 in starts]
    calls = {"fun": 0}
    fun = PMPSystem.fun

    def counted(self, t, y):
        calls["fun"] += 1
        return fun(self, t, y)

    try:
        PMPSystem.fun = counted
        together = Solver(game, settings).solve_many(starts, width=4)
        side_by_side = calls["fun"]
        calls["fun"] = 0
        [Solver(game, settings).solve(x0) for x0 in starts]
    finally:
        PMPSystem.fun = fun
    assert [_outcome(r) for r in together] == [_outcome(r) for r in alone]  # bit for bit, every equilibrium
    assert all(r.seconds > 0 for r in together)
    assert side_by_side < calls_ratio * calls["fun"]  # the rates of several starts evaluated in one call


def test_neighbour_strategy_solves_one_start_after_the_other():
    """``neighbour`` reads the previous start's solution: solve_many keeps the order (one at a time)."""
    game = make_game("intersection")
    settings = SolverSettings(strategies=("neighbour", "consistent"))
    starts = game.sample("gt", 4, np.random.default_rng(2))
    sequential = Solver(game, settings)
    alone = [sequential.solve(x0) for x0 in starts]
    together = Solver(game, settings).solve_many(starts, width=4)
    assert [_outcome(r) for r in together] == [_outcome(r) for r in alone]
    assert any(e.strategy == "neighbour" for r in together for e in r.equilibria)


def test_batched_requests_are_answered_in_groups_and_none_waits_forever():
    from games.pmp.collocation import run_batched

    calls, finished = [], []

    def doubled(t, y):
        calls.append(y.shape[1])
        return 2 * y

    def steps(name, key, n):
        y = np.full((1, 3), float(len(name)))
        for _ in range(n):
            y = yield (key, doubled, np.zeros(y.shape[1]), y)
        finished.append(name)
        return name, y[0, 0]

    gens = [steps(f"a{k}", "a", 30) for k in range(5)] + [steps("b", "b", 3)]
    out = run_batched(gens, width=6, max_wait=4)
    assert [r for r, _ in out] == [(f"a{k}", 2 * 2.0**30) for k in range(5)] + [("b", 2.0**3)]
    assert finished[0] == "b"  # served every max_wait rounds, not after the five others are done
    assert max(calls) == 15 and len(calls) <= 30 + 3  # the five "a" solves: one call of 5 x 3 columns a round
    # width 2: at most two pending at once, and the others start as those finish
    calls.clear()
    out = run_batched((steps(f"c{k}", "a", 2) for k in range(5)), width=2)
    assert [r for r, _ in out] == [(f"c{k}", 8.0) for k in range(5)] and max(calls) == 6
