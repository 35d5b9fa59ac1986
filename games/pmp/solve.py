"""Ground truth for one initial state: a portfolio of starting guesses, every equilibrium kept.

The PMP boundary-value problem of a game with a collision penalty has several solutions (Nash
equilibria) for many starts: "player 1 passes first", "player 2 passes first", and often one where both
drive through the collision region. Newton from the reference's guesses converges to the last one for
about a third of Case 1 starts. So each start is solved from a portfolio of strategies (each a guess
builder; all use ``scipy.integrate.solve_bvp`` with the exact Jacobians of :mod:`games.pmp.bvp`):

``reference``   the reference code's guesses: states along the game's candidate plans
                (:meth:`~games.base.DifferentialGame.plans`; by default the four extreme constant action
                pairs), costates ~ alpha, costs 0, on the 4-node mesh ``{0, T/3, 2T/3, T}``;
``consistent``  the same plans, but costates and costs integrated backward along the planned path (then
                ``sweeps`` forward-backward passes with the controls the costates imply): guesses that
                already satisfy the costate equations, one per plan (e.g. per ordering of the players);
``planned``     per plan, states along the plan with resting costates (~ alpha) on the ``guess_nodes``
                mesh (fine enough to hold a manoeuvre); solved directly by default, or with the penalty
                scaled through ``continuation_scales`` (e.g. ``(0.3, 1.0)``), each stage warm-started
                from the previous (following a branch of equilibria in the penalty weight);
``homotopy``    the penalty switched off (a unique, decoupled solution from a resting guess), then scaled
                up through ``homotopy_scales``;
``neighbour``   the best solution of the previously solved start of the same shard, shifted to this start.

``SolverSettings.strategies`` run on every start; ``fallback`` strategies only when none of those converged.
Among the converged solutions (solver status 0: collocation residuals below ``tol`` and boundary
residuals below ``bc_tol``) the one with the largest ``V_1(0) + V_2(0)`` is chosen (the reference's rule);
every distinct equilibrium found is reported with the strategy that found it.

``Solver.solve_many`` solves several starts side by side (``generate`` hands it a shard): each start's
portfolio runs as a generator of evaluation requests and their Pontryagin rates and Jacobians are evaluated
together (:func:`games.pmp.collocation.run_batched`); the solutions are bit for bit those of one start at a
time, only cheaper.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_bvp

from games.base import DifferentialGame
from games.pmp.bvp import PMPSystem
from games.pmp.choices import STRATEGIES
from games.pmp.collocation import bvp_steps, run_batched


@dataclass(frozen=True)
class SolverSettings:
    tol: float = 5e-3
    bc_tol: float | None = None  # None: same as tol
    max_nodes: int = 1500
    #: tried in order on every start; None: the game's ``pmp_strategies`` (Case 1: ``consistent``, which
    #: alone found the best known equilibrium on 60/60 starts, see bench/ground_truth_portfolio.py)
    strategies: tuple[str, ...] | None = None
    #: tried in order only when no strategy above converged; None: the game's ``pmp_fallback``
    fallback: tuple[str, ...] | None = None
    sweeps: int = 1
    guess_nodes: int = 16
    continuation_scales: tuple[float, ...] = (1.0,)
    homotopy_scales: tuple[float, ...] = (0.0, 0.01, 0.1, 0.3, 1.0)
    #: two equilibria are distinct when their (V1, V2) at t=0 differ by more than this (relative to 1+|V|)
    distinct_tol: float = 1e-2
    #: exact Jacobians (fun_jac, bc_jac); False: scipy's finite differences (the reference's way)
    analytic_jacobians: bool = True
    #: stop trying further strategies once this many distinct equilibria were found (0: try all)
    early_stop: int = 0

    def __post_init__(self):
        unknown = [s for s in (*(self.strategies or ()), *(self.fallback or ())) if s not in STRATEGIES]
        if unknown:
            raise ValueError(f"strategies: {unknown[0]!r} is unknown; choose from {STRATEGIES}")
        if self.strategies is not None and not self.strategies:
            raise ValueError("strategies: give at least one strategy")
        if not self.tol > 0 or not (self.bc_tol is None or self.bc_tol > 0):
            raise ValueError(f"tol: {self.tol} (bc_tol {self.bc_tol}) must be a positive number")
        if self.max_nodes < 4 or self.guess_nodes < 2 or self.sweeps < 0:
            raise ValueError("max_nodes must be >= 4, guess_nodes >= 2 and sweeps >= 0")
        if not self.continuation_scales or not self.homotopy_scales or \
                self.continuation_scales[-1] != 1.0 or self.homotopy_scales[-1] != 1.0:
            raise ValueError("continuation_scales and homotopy_scales must end at the full penalty, 1.0")


@dataclass
class Equilibrium:
    sol: object
    strategy: str
    values: np.ndarray  # (V1(0), V2(0))

    @property
    def welfare(self) -> float:
        return float(self.values.sum())


@dataclass
class StartResult:
    x0: np.ndarray
    chosen: Equilibrium | None
    equilibria: list[Equilibrium] = field(default_factory=list)
    attempts: int = 0
    failures: dict[str, str] = field(default_factory=dict)
    #: CPU seconds of this start (solved beside others: its own steps and its share of the shared calls)
    seconds: float = 0.0

    @property
    def converged(self) -> bool:
        return self.chosen is not None


def _resting_actions(game: DifferentialGame):
    """Per player the control closest to zero inside the box."""
    return tuple(np.clip(np.zeros(len(game.control_lower[i])), game.control_lower[i], game.control_upper[i])
                 for i in (0, 1))


def _reference_guesses(system: PMPSystem, t: np.ndarray, plans) -> np.ndarray:
    """The reference code's guesses of all plans, ``[len(plans), 3n+2, len(t)]`` (the plans propagated together):
    states along the plan, costates ~ alpha, costs 0."""
    game, n = system.game, system.n
    y = np.zeros((len(plans), system.size, len(t)))
    # states only: the costates are set to ~alpha below
    y[:, :n] = np.swapaxes(system.propagate(t, [np.stack([plan[i] for plan in plans]) for i in (0, 1)])[0], 1, 2)
    alpha = 1e-6
    for i in (0, 1):
        own = range(game.block(i).start, game.block(i).stop)
        driven = set(game.driven_indices(i))
        for j in own:
            y[:, n + i * n + j] = alpha * (game.horizon - t) if j in driven else alpha
    return y


def _reference_guess(system: PMPSystem, t: np.ndarray, plan) -> np.ndarray:
    return _reference_guesses(system, t, [plan])[0]


def _consistent_guesses(system: PMPSystem, t: np.ndarray, plans, sweeps: int) -> np.ndarray:
    """The ``consistent`` guesses of all plans, ``[len(plans), 3n+2, len(t)]``: the plans are swept together."""
    n = system.n
    y = system.sweep(t, [np.stack([plan[i] for plan in plans]) for i in (0, 1)])
    for _ in range(sweeps):
        P = np.swapaxes(y[:, n:3 * n], 1, 2).reshape(len(plans), len(t), 2, n)
        y = system.sweep(t, system.controls(P))
    return y


class Solver:
    """Solves starts of one game with one configuration; keeps the last solution for ``neighbour``."""

    def __init__(self, game: DifferentialGame, settings: SolverSettings):
        self.game, self.settings = game, settings
        self._previous = None  # (x0, sol) of the last converged start

    def _bvp(self, system: PMPSystem, t, y):
        """One solve, a generator of evaluation requests (games.pmp.collocation.bvp_steps); returns the result.
        Solves of one game at one penalty scale share ``batch_key``: their evaluations can be answered together."""
        s = self.settings
        bc_tol = s.bc_tol if s.bc_tol is not None else s.tol
        if s.analytic_jacobians:  # scipy's solver with a banded Newton matrix (games.pmp.collocation)
            return (yield from bvp_steps(system.fun, system.bc, t, y, fun_jac=system.fun_jac, bc_jac=system.bc_jac,
                                         n_left=system.n_left, tol=s.tol, bc_tol=bc_tol, max_nodes=s.max_nodes,
                                         batch_key=(id(self.game), system.gamma, system.scale)))
        return solve_bvp(system.fun, system.bc, t, y, tol=s.tol, bc_tol=bc_tol, max_nodes=s.max_nodes, verbose=0)

    def _accept(self, sol, result: StartResult, strategy: str) -> bool:
        result.attempts += 1
        if sol.status != 0 or not np.all(np.isfinite(sol.y)):
            result.failures[strategy] = sol.message if sol.status != 0 else "non-finite solution"
            return False
        n = self.game.state_dim
        values = -sol.y[3 * n:, 0]
        eq = Equilibrium(sol=sol, strategy=strategy, values=values)
        tol = self.settings.distinct_tol
        for other in result.equilibria:
            if np.all(np.abs(other.values - values) <= tol * (1 + np.abs(values))):
                # same equilibrium; keep the better solution and its finder (two plans that reached one
                # solution differ by rounding: which of them is named can change with it)
                if eq.welfare > other.welfare:
                    other.sol, other.values, other.strategy = sol, values, strategy
                return True
        result.equilibria.append(eq)
        return True

    def _done(self, result: StartResult) -> bool:
        k = self.settings.early_stop
        return k > 0 and len(result.equilibria) >= k

    def _continue(self, result: StartResult, name: str, x0, scales, first_guess):
        """Solve along increasing penalty scales, each stage warm-started from the previous one."""
        t = y = sol = None
        for scale in scales:
            stage = PMPSystem(self.game, x0, penalty_scale=scale)
            if y is None:
                t, y = first_guess(stage)
            sol = yield from self._bvp(stage, t, y)
            if sol.status != 0:
                result.attempts += 1
                result.failures[name] = f"at penalty scale {scale}: {sol.message}"
                return
            t, y = sol.x, sol.y
        self._accept(sol, result, name)

    def solve(self, x0: np.ndarray) -> StartResult:
        return self.solve_many([x0])[0]

    def solve_many(self, starts, width: int = 6) -> list[StartResult]:
        """Solve the starts (any iterable), up to ``width`` side by side: their solves' evaluations of the
        Pontryagin rates and Jacobians are answered together (``run_batched``: the same numbers as one by one,
        numpy's per-call cost shared). With the ``neighbour`` strategy (which reads the previous start's
        solution) they are solved one after the other."""
        strategies, fallback = self._strategies()
        if "neighbour" in (*strategies, *fallback):
            width = 1
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            done = run_batched((self._solve(x0) for x0 in starts), width=max(1, width))
        for result, seconds in done:
            result.seconds = seconds
        return [result for result, _ in done]

    def _strategies(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """The strategies run on every start and the fallback ones: the settings', else the game's."""
        s = self.settings
        return (s.strategies if s.strategies is not None else self.game.pmp_strategies,
                s.fallback if s.fallback is not None else self.game.pmp_fallback)

    def _solve(self, x0: np.ndarray):
        """The portfolio on one start, a generator of its solves' evaluation requests; returns the StartResult."""
        game, s = self.game, self.settings
        x0 = np.asarray(x0, dtype=float)
        result = StartResult(x0=x0, chosen=None)
        system = PMPSystem(game, x0)
        t_coarse = np.linspace(0.0, game.horizon, 4)
        t_guess = np.linspace(0.0, game.horizon, s.guess_nodes)
        strategies, fallback = self._strategies()
        for strategy in (*strategies, *(f for f in fallback if f not in strategies)):
            if self._done(result) or (strategy not in strategies and result.equilibria):
                break
            if strategy == "neighbour":
                if self._previous is None:
                    continue
                px0, psol = self._previous
                y = psol.y.copy()
                y[:game.state_dim] += (x0 - px0)[:, None]
                self._accept((yield from self._bvp(system, psol.x, y)), result, "neighbour")
            elif strategy in ("reference", "consistent"):
                t = t_coarse if strategy == "reference" else t_guess
                plans = game.plans(t, x0)
                if strategy == "consistent":
                    guesses = _consistent_guesses(system, t_guess, plans, s.sweeps)
                for k, plan in enumerate(plans):
                    if self._done(result):
                        break
                    if strategy == "reference":
                        y = _reference_guess(system, t_coarse, plan)
                        sol = yield from self._bvp(system, t_coarse, y)
                    else:
                        sol = yield from self._bvp(system, t_guess, guesses[k])
                    self._accept(sol, result, f"{strategy}:{k}")
            elif strategy == "planned":  # the guesses' states do not depend on the penalty: all plans at once
                guesses = _reference_guesses(system, t_guess, game.plans(t_guess, x0))
                for k, guess in enumerate(guesses):
                    if self._done(result):
                        break
                    yield from self._continue(result, f"planned:{k}", x0, s.continuation_scales,
                                              lambda stage, guess=guess: (t_guess, guess))
            elif strategy == "homotopy":
                rest = [np.tile(a, (len(t_guess), 1)) for a in _resting_actions(game)]
                yield from self._continue(result, "homotopy", x0, s.homotopy_scales,
                                          lambda stage, rest=rest: (t_guess, _reference_guess(stage, t_guess, rest)))
        if result.equilibria:
            result.chosen = max(result.equilibria, key=lambda e: e.welfare)
            self._previous = (x0, result.chosen.sol)
        return result


def resample(game: DifferentialGame, sol, t: np.ndarray) -> dict[str, np.ndarray]:
    """Evaluate a solution's collocation spline on the grid ``t``: states ``[T, n]``, costates
    ``[T, 2, n]``, controls (closed form of the costates; list of ``[T, m_i]``) and values ``[T, 2]``."""
    n = game.state_dim
    Y = sol.sol(t).T
    P = Y[:, n:3 * n].reshape(-1, 2, n)
    return {"x": Y[:, :n], "costate": P, "controls": game.controls(P), "value": -Y[:, 3 * n:]}
