"""Incomplete information (docs/reference-protocol.md#incomplete-information): both players hold a common
belief over both players' types and rationality levels, update it by Bayes' rule from the actions they
observe, and act on the value network of the type pair they currently find most likely.

Shapes: ``N`` starts, ``H`` hypotheses per player (``types x rationalities``, 4 by default, so the joint
table is ``[N, H, H]`` = 16 hypotheses per start), ``A`` discrete actions, ``M`` type pairs (4).

* **Hypotheses** per player ``beta = (theta, lambda_r)`` in the order ``[(na, 0.1), (na, 0.5), (a, 0.1),
  (a, 0.5)]`` (the reference's ``[(5, 0.1), (5, 0.5), (1, 0.1), (1, 0.5)]``).
* **Prior** (common, docs/reference-protocol.md#belief-prior): per player, ``P(theta) = w`` for the believed type
  and ``1 - w`` shared by the others, the same for ``lambda_r``; the joint is the product over both players (``w =
  0.8``; believed ``na`` is the paper's ``p_i = Pr(theta_i = a) = 0.2``, believed ``a`` its ``0.8``).
* **Likelihood** (docs/reference-protocol.md#belief-likelihood): the Boltzmann model over the action grid ``{-5,
  ..., 10}`` of the instantaneous Hamiltonian ``h_i`` of the hypothesised type pair's value network (its gradient,
  the pair's running loss, the other player's control fixed to its observed action): ``P(u_i | x, beta_1, beta_2)
  = exp(lambda_r,i h_i(u_i)) / sum_a exp(lambda_r,i h_i(a))``. (For these separable control-affine games the other
  player's control and the collision term shift ``h_i`` by a constant and cancel.)
* **Update** at every frame ``k >= 1`` from the previous state ``x_{k-1}`` and the actions just taken:
  ``post ∝ P(u_1 | .) P(u_2 | .) b_{k-1}``, then ``b_k = (1 - m) post + m * target`` with ``m = 0.05``.
  ``mix_target="initial"`` (default) mixes toward the initial belief, as the paper and the reference's
  comment intend; ``mix_target="previous"`` reproduces the reference code, which mixes with ``b_{k-1}``.
* **Decisions** (docs/reference-protocol.md#belief-decisions): *empathetic*: the arg-max pair ``(beta_1, beta_2)``
  of the table; player 1 acts with the network of ``(theta_1 true, theta_2 hat)``, player 2 with ``(theta_1 hat,
  theta_2 true)``. *Non-empathetic*: player ``i`` conditions the table on its own true ``beta_i`` (row or column)
  and takes the other's arg-max. The action is the arg-max of ``h_i`` over the action grid with the other's last
  action fixed (0 at the first frame); the rationality does not enter the decision.
* **Simulation** (docs/reference-protocol.md#belief-simulation): ``dt = 0.05 s``, 35 steps (36 states, ``t in [0,
  1.75] s``), speeds clipped to ``[0, 40]`` after ``v += u dt``, positions by the trapezoid ``d += (v_k + v_{k+1})
  dt / 2``; the safety test is the game's collision test on the 36 samples.

Every setting is a field of :class:`BeliefSettings`; :func:`table3` produces the paper's Table III for any
methods.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import torch

from evaluation.closed_loop import CostateOracle, step
from evaluation.metrics import Rate, collided_sampled

DECISIONS = ("empathetic", "non_empathetic")
MIX_TARGETS = ("initial", "previous")


@dataclass(frozen=True)
class BeliefSettings:
    """One incomplete-information experiment (defaults: the reference's,
    docs/reference-protocol.md#incomplete-information)."""

    true_types: tuple[str, str] = ("na", "na")
    true_rationality: tuple[float, float] = (0.5, 0.5)
    believed_types: tuple[str, str] = ("na", "na")
    believed_rationality: tuple[float, float] = (0.5, 0.5)
    prior_weight: float = 0.8
    types: tuple[str, ...] = ("na", "a")
    rationalities: tuple[float, ...] = (0.1, 0.5)
    decisions: tuple[str, str] = ("empathetic", "empathetic")
    mix: float = 0.05
    mix_target: str = "initial"
    actions: tuple[float, ...] = tuple(float(a) for a in range(-5, 11))
    dt: float = 0.05
    steps: int = 35
    driven_bounds: tuple[float, float] | None = (0.0, 40.0)
    integrator: str = "trapezoid"
    gamma: float | None = None  # penalty shape of the Hamiltonian (the game's, 5, by default)

    def __post_init__(self):
        for name in ("true_types", "believed_types"):
            bad = [t for t in getattr(self, name) if t not in self.types]
            if bad or len(getattr(self, name)) != 2:
                raise ValueError(f"{name}: {getattr(self, name)!r} must be two of {self.types}")
        for name in ("true_rationality", "believed_rationality"):
            bad = [r for r in getattr(self, name) if r not in self.rationalities]
            if bad or len(getattr(self, name)) != 2:
                raise ValueError(f"{name}: {getattr(self, name)!r} must be two of {self.rationalities}")
        if any(d not in DECISIONS for d in self.decisions) or len(self.decisions) != 2:
            raise ValueError(f"decisions: {self.decisions!r} must be two of {DECISIONS}")
        if self.mix_target not in MIX_TARGETS:
            raise ValueError(f"mix_target: {self.mix_target!r} is unknown; choose one of {MIX_TARGETS}")
        if not 0.0 <= self.mix <= 1.0:
            raise ValueError(f"mix: {self.mix} must be in [0, 1]")
        if not 0.0 < self.prior_weight <= 1.0:
            raise ValueError(f"prior_weight: {self.prior_weight} must be in (0, 1]")

    @property
    def hypotheses(self) -> list[tuple[str, float]]:
        """``[(type, rationality)]`` in table order (types outer, rationalities inner)."""
        return list(itertools.product(self.types, self.rationalities))

    def beta_index(self, player: int) -> int:
        return self.hypotheses.index((self.true_types[player], self.true_rationality[player]))


def with_prior_p(settings: BeliefSettings, p: float, aggressive: str = "a", other: str = "na") -> BeliefSettings:
    """The paper's belief setting ``(p, p)``, ``p = Pr(theta_i = a)``.

    Believed ``a`` when ``p > 1/2`` (else ``na``), with weight ``max(p, 1 - p)``.
    """
    believed = aggressive if p > 0.5 else other
    return dataclasses.replace(settings, believed_types=(believed, believed), prior_weight=max(p, 1.0 - p))


def _marginal(values, believed, weight) -> np.ndarray:
    """``weight`` on the believed value, ``1 - weight`` shared by the others (1 when there is no other)."""
    if len(values) == 1:
        return np.ones(1)
    return np.array([weight if v == believed else (1.0 - weight) / (len(values) - 1) for v in values])


def prior_table(settings: BeliefSettings) -> np.ndarray:
    """The common prior ``[H, H]`` over ``(beta_1, beta_2)`` (docs/reference-protocol.md#belief-prior)."""
    per_player = []
    for i in range(2):
        pt = _marginal(settings.types, settings.believed_types[i], settings.prior_weight)
        pr = _marginal(settings.rationalities, settings.believed_rationality[i], settings.prior_weight)
        per_player.append(np.outer(pt, pr).reshape(-1))
    return np.outer(per_player[0], per_player[1])


@dataclass
class BeliefResult:
    """``x[N, K+1, n]``, ``actions[N, K, 2]``, ``belief[N, K+1, H, H]``, ``collided[N]``, ``rate``."""

    x: np.ndarray
    actions: np.ndarray
    belief: np.ndarray
    collided: np.ndarray
    rate: Rate
    settings: BeliefSettings = field(repr=False)


def bayes_update(belief: torch.Tensor, loglik: torch.Tensor, initial: torch.Tensor, mix: float = 0.05,
                 mix_target: str = "initial") -> torch.Tensor:
    """``b_new = (1 - mix) * normalise(exp(loglik) * belief) + mix * target``, all ``[N, H, H]``.

    ``target`` is ``initial`` (the paper's intent) or ``belief`` itself (``mix_target="previous"``, the
    reference code). Computed in log space, so vanishing likelihoods do not underflow to 0/0.
    """
    if mix_target not in MIX_TARGETS:
        raise ValueError(f"mix_target: {mix_target!r} is unknown; choose one of {MIX_TARGETS}")
    n = belief.shape[0]
    post = torch.softmax((torch.log(belief) + loglik).reshape(n, -1), dim=-1).reshape(belief.shape)
    return (1.0 - mix) * post + mix * (initial if mix_target == "initial" else belief)


def estimate_types(belief: torch.Tensor, settings: BeliefSettings) -> tuple[torch.Tensor, torch.Tensor]:
    """Type indices ``(theta_1_hat, theta_2_hat)``, each ``[N]``, that players 2 and 1 act on
    (docs/reference-protocol.md#belief-decisions).

    Player 1 estimates player 2's type, player 2 player 1's: from the joint arg-max of ``belief[N, H, H]``
    (empathetic) or from the arg-max of the row / column of its own true ``beta`` (non-empathetic).
    """
    n, h = belief.shape[0], belief.shape[1]
    L = len(settings.rationalities)
    joint = belief.reshape(n, -1).argmax(-1)
    if settings.decisions[0] == "empathetic":
        theta2_hat = (joint % h) // L
    else:
        theta2_hat = belief[:, settings.beta_index(0), :].argmax(-1) // L
    if settings.decisions[1] == "empathetic":
        theta1_hat = (joint // h) // L
    else:
        theta1_hat = belief[:, :, settings.beta_index(1)].argmax(-1) // L
    return theta1_hat, theta2_hat


def hamiltonian_of_actions(game, x, p, own, other, player: int, gamma=None) -> torch.Tensor:
    """``h_player`` ``[N, A]`` at ``x[N, n]``, ``p[N, 2, n]`` for own actions ``own[A]`` (or per start
    ``own[N, A]``), the other player's scalar control ``other[N]`` fixed."""
    N, A = x.shape[0], own.shape[-1]
    own = own.expand(N, A) if own.ndim == 1 else own
    other = other[:, None].expand(N, A)
    u = [own[..., None], other[..., None]] if player == 0 else [other[..., None], own[..., None]]
    h = game.hamiltonian(x[:, None, :].expand(N, A, -1), p[:, None].expand(N, A, 2, -1), u, gamma)
    return h[..., player]


class BeliefSimulator:
    """Runs :class:`BeliefSettings` experiments for one set of type-pair value models.

    ``base_game`` is a typed game with one control per player (the intersection); ``oracles`` maps every
    type pair ``(t1, t2)`` of ``settings.types`` to a costate oracle (see :mod:`evaluation.closed_loop`).
    """

    def __init__(self, base_game, oracles: dict[tuple[str, str], CostateOracle]):
        if any(len(names) != 1 for names in base_game.control_names):
            raise ValueError(f"game: {base_game.name} has vector controls; the belief simulation needs one "
                             "control per player")
        self.base_game = base_game
        self.oracles = {tuple(k): v for k, v in oracles.items()}

    def _pairs(self, s: BeliefSettings) -> list[tuple[str, str]]:
        pairs = list(itertools.product(s.types, s.types))
        missing = [p for p in pairs if p not in self.oracles]
        if missing:
            raise ValueError(f"models: no value model for type pair(s) {', '.join(','.join(p) for p in missing)}; "
                             "the belief simulation needs one per pair")
        return pairs

    def log_likelihood(self, games, x, p_all, u, s: BeliefSettings) -> torch.Tensor:
        """``log P(u_1 | .) + log P(u_2 | .)`` per hypothesis, ``[N, H, H]``
        (docs/reference-protocol.md#belief-likelihood).

        ``games[M]`` are the base game with each type pair's types, ``p_all[M, N, 2, n]`` the pairs'
        costates at ``x[N, n]``, ``u[N, 2]`` the observed actions.
        """
        K, L, H = len(s.types), len(s.rationalities), len(s.hypotheses)
        grid = torch.as_tensor(s.actions, dtype=x.dtype)
        lam = torch.as_tensor(s.rationalities, dtype=x.dtype)
        theta_of, lam_of = torch.arange(H) // L, torch.arange(H) % L
        pair_idx = theta_of[:, None] * K + theta_of[None, :]  # hypothesis (b1, b2) -> type pair, [H, H]
        logp = []
        for player in range(2):
            per_pair = []
            for m, game in enumerate(games):
                other = u[:, 1 - player]
                h_grid = hamiltonian_of_actions(game, x, p_all[m], grid, other, player, s.gamma)  # [N, A]
                h_obs = hamiltonian_of_actions(game, x, p_all[m], u[:, player:player + 1], other, player,
                                               s.gamma)[:, 0]
                lse = torch.logsumexp(lam[:, None, None] * h_grid[None], dim=-1)  # [L, N]
                per_pair.append(lam[:, None] * h_obs[None] - lse)
            logp.append(torch.stack(per_pair))  # [M, L, N]
        ll = logp[0][pair_idx, lam_of[:, None].expand(H, H)] + logp[1][pair_idx, lam_of[None, :].expand(H, H)]
        return ll.permute(2, 0, 1)

    def decide(self, games, x, p_all, last, belief, s: BeliefSettings) -> torch.Tensor:
        """Both players' actions ``[N, 2]``: arg-max of ``h_i`` over the action grid with the network of the
        type pair each player acts on (docs/reference-protocol.md#belief-decisions) and the other's last action
        ``last[N, 2]`` fixed."""
        N, K = x.shape[0], len(s.types)
        grid = torch.as_tensor(s.actions, dtype=x.dtype)
        theta1_hat, theta2_hat = estimate_types(belief, s)
        true1, true2 = (s.types.index(t) for t in s.true_types)
        pair_for = [true1 * K + theta2_hat, theta1_hat * K + true2]  # network per player and start, [N]
        actions = []
        for player in range(2):
            h = torch.stack([hamiltonian_of_actions(game, x, p_all[m], grid, last[:, 1 - player], player, s.gamma)
                             for m, game in enumerate(games)])  # [M, N, A]
            actions.append(grid[h[pair_for[player], torch.arange(N)].argmax(-1)])
        return torch.stack(actions, -1)

    def run(self, starts, settings: BeliefSettings = BeliefSettings(), dtype=torch.float64) -> BeliefResult:
        """Simulate every start of ``starts[N, n]`` under ``settings`` (see the module docstring)."""
        s, game0 = settings, self.base_game
        pairs = self._pairs(s)
        games = [dataclasses.replace(game0, types=p) for p in pairs]
        x = torch.as_tensor(np.asarray(starts, dtype=float), dtype=dtype)
        N, n = x.shape
        if n != game0.state_dim:
            raise ValueError(f"initial states: {n} columns, {game0.name} needs {game0.state_dim}")
        H = len(s.hypotheses)
        b0 = torch.as_tensor(prior_table(s), dtype=dtype).expand(N, H, H).clone()
        bounds = None
        if s.driven_bounds is not None:
            lo, hi = torch.full((n,), -math.inf, dtype=dtype), torch.full((n,), math.inf, dtype=dtype)
            idx = [*game0.driven_indices(0), *game0.driven_indices(1)]
            lo[idx], hi[idx] = s.driven_bounds
            bounds = (lo, hi)
        belief, last, prev_p = b0, torch.zeros(N, 2, dtype=dtype), None
        xs, beliefs, acts = [x], [b0], []
        for k in range(s.steps + 1):
            t = torch.full((N,), k * s.dt, dtype=dtype)
            p_all = torch.stack([self.oracles[pair](t, x)[1] for pair in pairs])  # [M, N, 2, n]
            if k >= 1:  # update from the previous frame's state and the actions just taken
                loglik = self.log_likelihood(games, xs[-2], prev_p, acts[-1], s)
                belief = bayes_update(belief, loglik, b0, s.mix, s.mix_target)
                beliefs.append(belief)
            if k == s.steps:
                break
            u = self.decide(games, x, p_all, last, belief, s)
            acts.append(u)
            x = step(game0, x, [u[:, :1], u[:, 1:]], s.dt, s.integrator, bounds)
            xs.append(x)
            last, prev_p = u, p_all
        traj = torch.stack(xs, 1).numpy()
        collided = collided_sampled(game0, traj)
        return BeliefResult(x=traj, actions=torch.stack(acts, 1).numpy(), belief=torch.stack(beliefs, 1).numpy(),
                            collided=collided, rate=Rate.of(collided), settings=s)


# --------------------------------------------------------------------------- Table III
TABLE3_ROWS = ((("a", "a"), 0.8), (("a", "a"), 0.2), (("na", "na"), 0.8), (("na", "na"), 0.2))


def table3(base_game, oracles_by_method: dict[str, dict], starts, settings: BeliefSettings = BeliefSettings(),
           rows=TABLE3_ROWS, decisions=DECISIONS) -> pd.DataFrame:
    """The paper's Table III in long form: one row per (true types, prior p, method, decision).

    Columns ``true_types, p, method, decision, collisions, n, rate, lo, hi``. ``oracles_by_method`` maps a
    method label to its type-pair oracles; ``settings`` supplies every other field.
    """
    out = []
    for method, oracles in oracles_by_method.items():
        sim = BeliefSimulator(base_game, oracles)
        for (true_types, p), decision in itertools.product(rows, decisions):
            s = dataclasses.replace(with_prior_p(settings, p), true_types=tuple(true_types),
                                    decisions=(decision, decision))
            r = sim.run(starts, s).rate
            out.append({"true_types": ",".join(true_types), "p": p, "method": method, "decision": decision,
                        "collisions": r.count, "n": r.n, "rate": r.rate, "lo": r.lo, "hi": r.hi})
    return pd.DataFrame(out)
