"""Two-player general-sum differential games in control-affine form.

Conventions used by every game, every learner and every evaluator of nashlab:

* State ``x = (x_1, x_2)``: player 1's block (``n_1`` components) then player 2's (``n_2``);
  arrays carry the state on their last axis, ``x[..., n]`` with ``n = n_1 + n_2``.
* Time ``t`` runs from 0 to the horizon ``T`` (time since the start). Networks may use the time
  to go ``T - t`` internally; nothing public does.
* Dynamics are separable and control-affine: ``dx_i/dt = a_i(x_i) + B_i u_i`` with a constant
  input matrix ``B_i`` (``n_i x m_i``) and a box of controls ``u_i in [lo_i, hi_i]``.
* Running loss ``l_i(x, u_i) = sum_k r_ik u_ik^2 + q_i(x; gamma)``: a diagonal quadratic effort plus a
  state cost ``q_i`` that holds the collision penalty; ``gamma`` is the sigmoid shape of the soft
  penalty, ``gamma = inf`` selects the hard (indicator) penalty. Terminal loss ``c_i(x(T))``.
* Value ``V_i = -(cost to go of player i)``, a reward (``V <= ~0``). Costate
  ``p_i = dV_i/dx`` over the *whole* state (blocks ``lambda_i1``, ``lambda_i2``), shape ``[..., 2, n]``.
* Hamiltonian ``h_i = p_i . f(x, u) - l_i``. Because the effort is diagonal and the box is
  separable, its exact maximiser over the box is ``u_i = clip(B_i^T lambda_ii / (2 r_i), lo_i, hi_i)``;
  :meth:`DifferentialGame.controls` is the one place that computes it.

A game subclass states its constants and the pieces above that differ between games (drift,
state cost, terminal loss, collision test, domains) together with the first and second
derivatives the Pontryagin solver needs. Every method accepts numpy arrays or torch tensors.

Evaluation and the report know no game by name; they read these members, each with a default:

* collision set: ``separation(x)``, the signed clearance (``<= 0`` exactly when colliding), and
  ``collides(x)``; a game defines at least one (``collides`` defaults to ``separation <= 0``;
  ``separation`` to -1 colliding / +1 not, the sign only). ``segment_collides(a, b)`` tests the
  straight segment between two states (default: 32 sub-steps; override with an exact test);
* figures: ``projection`` (two state indices; the trajectory figure draws ``collision_boxes()`` there)
  or, without one, ``clearance(x)`` over time (default: the separation, threshold 0);
* tables: ``paper_tables`` (the paper's tables this game fills); a game with none gets its own table
  ``table_<name>`` in Table I's layout, and its report figures carry ``figure_prefix`` (``<name>_``).
"""

from __future__ import annotations

import abc
import functools
import math
from dataclasses import dataclass

import numpy as np

from games import ops


@dataclass(frozen=True)
class Box:
    """An axis-aligned box of full states, ``lower[n]`` to ``upper[n]``."""

    lower: tuple[float, ...]
    upper: tuple[float, ...]

    def __post_init__(self):
        if len(self.lower) != len(self.upper):
            raise ValueError("Box: lower and upper must have the same length")
        for i, (lo, hi) in enumerate(zip(self.lower, self.upper)):
            if not (math.isfinite(lo) and math.isfinite(hi)) or hi < lo:
                raise ValueError(f"Box: component {i} has an empty or inverted range [{lo}, {hi}]")

    def contains(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x)
        return np.all((x >= np.asarray(self.lower)) & (x <= np.asarray(self.upper)), axis=-1)


def segment_meets_box(p0, p1, lo, hi) -> np.ndarray:
    """Whether the closed segments ``p0 -> p1`` (``[..., k]``, numpy) meet the closed box ``lo <= p <= hi``
    (``[k]``), ``[...]``: the slab test."""
    p0, p1, lo, hi = (np.asarray(a, dtype=float) for a in (p0, p1, lo, hi))
    delta = p1 - p0
    with np.errstate(divide="ignore", invalid="ignore"):
        a, b = (lo - p0) / delta, (hi - p0) / delta
    enter, leave = np.minimum(a, b), np.maximum(a, b)
    flat, inside = delta == 0, (p0 >= lo) & (p0 <= hi)  # parallel to a slab: inside it for all s, or for none
    enter = np.where(flat, np.where(inside, -np.inf, np.inf), enter)
    leave = np.where(flat, np.where(inside, np.inf, -np.inf), leave)
    return np.maximum(enter.max(axis=-1), 0.0) <= np.minimum(leave.min(axis=-1), 1.0)


def segment_min_norm(r0, r1) -> np.ndarray:
    """The smallest Euclidean norm on the segments ``r0 -> r1`` (``[..., k]``, numpy), ``[...]``."""
    r0, r1 = np.asarray(r0, dtype=float), np.asarray(r1, dtype=float)
    d = r1 - r0
    dd = (d * d).sum(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.clip(np.where(dd > 0, -(r0 * d).sum(-1) / dd, 0.0), 0.0, 1.0)
    return np.linalg.norm(r0 + s[..., None] * d, axis=-1)


def _number(value) -> float:
    """``value`` as a float, NaN for anything that is not a number (a bool included)."""
    if isinstance(value, bool):
        return math.nan
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


class DifferentialGame(abc.ABC):
    """Base class; subclasses set the class attributes and the game-specific methods."""

    name: str
    state_names: tuple[str, ...]
    player_dims: tuple[int, int]
    control_names: tuple[tuple[str, ...], tuple[str, ...]]
    control_lower: tuple[tuple[float, ...], tuple[float, ...]]
    control_upper: tuple[tuple[float, ...], tuple[float, ...]]
    effort_weights: tuple[tuple[float, ...], tuple[float, ...]]
    #: per player, the state index (within the player's block) each control drives:
    #: B_i is the 0/1 selection matrix ``B_i[driven[k], k] = 1``.
    driven_states: tuple[tuple[int, ...], tuple[int, ...]]
    horizon: float
    gamma: float = 5.0
    domains: dict[str, Box]
    #: the physical domain of the state: ``{state name: (lower, upper, why)}`` for the states that have one (a
    #: speed is never negative); starts outside it are refused (:meth:`check_starts`), not solved as if valid
    physical_bounds: dict[str, tuple[float, float, str]] = {}
    #: default guess strategies of the Pontryagin solver for this game (see games.pmp.solve)
    pmp_strategies: tuple[str, ...] = ("consistent",)
    pmp_fallback: tuple[str, ...] = ("homotopy", "reference")

    def __post_init__(self):
        """Checks shared by every game (subclasses that add their own ``__post_init__`` call this first), so
        that generation and training configurations alike refuse a bad ``gamma`` or ``horizon``."""
        gamma, horizon = _number(self.gamma), _number(self.horizon)
        if not gamma > 0:  # NaN fails this too
            raise ValueError(f"gamma: {self.gamma!r} is not a penalty shape; give a positive number (the soft "
                             "penalty's sigmoid sharpness) or inf (the hard penalty)")
        if not 0 < horizon < math.inf:
            raise ValueError(f"horizon: {self.horizon!r} must be a positive, finite number of seconds")

    # ------------------------------------------------------------------ layout
    @property
    def state_dim(self) -> int:
        return sum(self.player_dims)

    def block(self, i: int) -> slice:
        """Slice of player ``i`` (0 or 1) in the full state."""
        n1 = self.player_dims[0]
        return slice(0, n1) if i == 0 else slice(n1, self.state_dim)

    def swap(self, x):
        """Exchange the player blocks: ``(x_1, x_2) -> (x_2, x_1)`` on the last axis."""
        return ops.cat([x[..., self.block(1)], x[..., self.block(0)]], axis=-1)

    @abc.abstractmethod
    def constants(self) -> dict:
        """Every constant that defines this game instance (recorded in manifests and runs)."""

    @property
    def types(self) -> tuple[str, ...]:
        """Player types of this instance (empty for games without types)."""
        return ()

    # ------------------------------------------------------ game-specific maths
    @abc.abstractmethod
    def drift(self, x):
        """``a(x)``, the control-free part of the dynamics, ``[..., n]``."""

    @abc.abstractmethod
    def drift_jacobian(self, x):
        """``da/dx``, ``[..., n, n]`` (numpy)."""

    def drift_vjp(self, x, p):
        """``p da/dx`` for costates ``p[..., k, n]`` (rows times the drift Jacobian), ``[..., k, n]`` (numpy). By
        default through :meth:`drift_jacobian`; a game may write the product out (its tests check it is equal)."""
        return p @ self.drift_jacobian(x)

    @abc.abstractmethod
    def drift_curvature(self, x, p):
        """``sum_k p_k d^2 a_k / dx^2`` for one costate ``p[..., n]``, ``[..., n, n]`` (numpy)."""

    @abc.abstractmethod
    def state_cost(self, x, gamma=None):
        """``q_i(x; gamma)`` for both players, ``[..., 2]``; ``gamma=inf`` is the hard penalty."""

    @abc.abstractmethod
    def state_cost_derivatives(self, x, gamma=None):
        """Gradient ``[..., 2, n]`` and Hessian ``[..., 2, n, n]`` of the soft state cost (numpy)."""

    def state_cost_terms(self, x, gamma=None, hessian: bool = False):
        """``(q, grad)`` or, with ``hessian``, ``(q, grad, hess)``: :meth:`state_cost` and
        :meth:`state_cost_derivatives` of the soft penalty at once (numpy), for the PMP solver. This default
        calls the two; a game may compute them together (then its tests check it equals them)."""
        q = self.state_cost(x, gamma)
        grad, hess = self.state_cost_derivatives(x, gamma)
        return (q, grad, hess) if hessian else (q, grad)

    def state_cost_derivatives_from_terms(self, x, gamma=None):
        """:meth:`state_cost_derivatives` of a game that computes them in :meth:`state_cost_terms` (it sets
        ``state_cost_derivatives = DifferentialGame.state_cost_derivatives_from_terms``)."""
        if math.isinf(self._gamma(gamma)):
            raise ValueError("state_cost_derivatives: the hard penalty (gamma=inf) has no derivatives")
        return self.state_cost_terms(np.asarray(x, dtype=float), gamma, hessian=True)[1:]

    def pmp_terminal(self, x):
        """The terminal loss ``c [2]`` and its gradient ``[2, n]`` at one state ``x [n]`` (numpy), as
        :meth:`terminal_loss` and :meth:`terminal_derivatives` compute them, written out for this game, or
        ``None`` (the Pontryagin boundary conditions then call those two; they run at every Newton trial)."""
        return None

    def pmp_rates(self, y, gamma, scale):
        """The Pontryagin right-hand side ``[3n+2, m]`` of :class:`games.pmp.bvp.PMPSystem` at its augmented
        ``y[3n+2, m]`` (penalty sharpness ``gamma``, penalty scale ``scale``) written out for this game (numpy),
        or ``None``: the system then evaluates its general formulas. A game that writes it out has a test
        that it equals them (the solver calls this some 200 times per start, mostly on small meshes)."""
        return None

    def pmp_rates_jacobian(self, y, gamma, scale):
        """``d pmp_rates / dy``, ``[m, 3n+2, 3n+2]``, written out for this game, or ``None`` (see
        :meth:`pmp_rates`)."""
        return None

    @functools.cached_property
    def _pmp_constants(self):
        """For a written-out :meth:`pmp_rates`: the rows of ``y`` holding each player's costate of its driven
        states, ``2 r``, the controls' bounds and the effort weights, one row per control (player 1's, then
        player 2's; columns ``[k, 1]``, from :meth:`controls`'s constants, so the two cannot drift apart)."""
        per, n = self._layout[0], self.state_dim
        rows = np.concatenate([n + i * n + idx for i, (idx, *_) in enumerate(per)])
        r, lo, hi = (np.concatenate([p[k] for p in per])[:, None] for k in (1, 2, 3))
        return rows, 2.0 * r, lo, hi, r

    def _pmp_controls(self, y):
        """Both players' controls (``[k, m]``, rows as :attr:`_pmp_constants`) from the costates in
        ``y[3n+2, m]`` as :meth:`controls` computes them, and the raw (unclipped) values."""
        rows, two_r, lo, hi, _ = self._pmp_constants
        raw = y[rows] / two_r
        return raw, np.minimum(np.maximum(raw, lo), hi)

    @abc.abstractmethod
    def terminal_loss(self, x):
        """``c_i(x)`` for both players, ``[..., 2]``."""

    @abc.abstractmethod
    def terminal_derivatives(self, x):
        """Gradient ``[..., 2, n]`` and Hessian ``[..., 2, n, n]`` of the terminal loss (numpy)."""

    # ------------------------------------------------ collision set, figures, tables (evaluation reads these)
    #: two state indices: the trajectory figure projects onto them and draws :meth:`collision_boxes` there;
    #: ``None``: the figure plots :meth:`clearance` over time instead
    projection: tuple[int, int] | None = None
    #: the paper's tables this game's evaluations fill (``"table1"`` ... ``"table4"``, see evaluation.tables);
    #: none: the report gives the game its own table ``table_<name>`` in Table I's layout
    paper_tables: tuple[str, ...] = ()
    #: what the report's figure names of this game start with after the kind (``distance_<prefix>gt.png``);
    #: ``None``: ``"<name>_"``
    figure_prefix: str | None = None

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if cls.collides is DifferentialGame.collides and cls.separation is DifferentialGame.separation:
            raise TypeError(f"{cls.__name__}: define collides(x) or separation(x) (the collision set; each "
                            "defaults to the other)")

    def collides(self, x):
        """Boolean collision test on states ``[..., n]`` -> ``[...]``; by default ``separation(x) <= 0``."""
        return self.separation(x) <= 0

    def separation(self, x):
        """Signed clearance ``[...]`` of states ``x[..., n]`` (numpy) to the collision set, ``<= 0`` exactly when
        :meth:`collides`. By default only the sign is known: -1 colliding, +1 not."""
        return np.where(np.asarray(self.collides(np.asarray(x, dtype=float)), dtype=bool), -1.0, 1.0)

    def segment_collides(self, a, b, substeps: int = 32):
        """Whether the straight segment from state ``a`` to state ``b`` (``[..., n]`` each, numpy) meets the
        collision set, ``[...]``. By default ``substeps + 1`` evenly spaced points, both ends included, are
        tested; a game whose collision set allows it overrides this with the exact test."""
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        s = np.linspace(0.0, 1.0, substeps + 1)[:, None]
        return np.asarray(self.collides(a[..., None, :] + s * (b - a)[..., None, :])).any(axis=-1)

    def collision_boxes(self) -> list[tuple[tuple[float, float], tuple[float, float], str]]:
        """Rectangles of the trajectory figure in the :attr:`projection`: ``((lo, hi) on the first axis,
        (lo, hi) on the second, role)``, role ``"collision"`` (the collision set, filled) or ``"player1"`` /
        ``"player2"`` (a player's own penalty region, hollow). None by default."""
        return []

    def clearance(self, x):
        """What the clearance figure plots over time: ``(values[...], threshold, axis label)``, colliding at or
        below the threshold; by default the separation and 0."""
        return self.separation(x), 0.0, "separation"

    # ------------------------------------------------------------ generic maths
    def _gamma(self, gamma):
        return self.gamma if gamma is None else gamma

    def input_matrix(self, i: int) -> np.ndarray:
        """``B_i``, shape ``[n_i, m_i]``."""
        B = np.zeros((self.player_dims[i], len(self.control_names[i])))
        for k, row in enumerate(self.driven_states[i]):
            B[row, k] = 1.0
        return B

    def driven_indices(self, i: int) -> list[int]:
        """Full-state indices driven by player ``i``'s controls, one per control."""
        return [self.block(i).start + row for row in self.driven_states[i]]

    @functools.cached_property
    def _layout(self):
        """numpy constants of :meth:`controls`, :meth:`dynamics` and :meth:`effort`, per player: (full-state
        indices driven, effort weights, lower and upper bounds); and whether no state is driven twice."""
        per = tuple((np.array(self.driven_indices(i)), np.array(self.effort_weights[i], dtype=float),
                     np.array(self.control_lower[i], dtype=float), np.array(self.control_upper[i], dtype=float))
                    for i in (0, 1))
        driven = np.concatenate([p[0] for p in per])
        return per, len(set(driven.tolist())) == len(driven)

    def controls(self, costates):
        """Hamiltonian-maximising controls from costates.

        ``costates[..., 2, n]`` (``p_i = dV_i/dx``; only the player's own block matters) ->
        list of two arrays ``u_i[..., m_i]``: ``clip(lambda_ii[driven] / (2 r_i), lo_i, hi_i)``.
        """
        if not ops._is_torch(costates):  # the same formula on cached constants (the PMP solver calls this a lot)
            return [np.minimum(np.maximum(costates[..., i, idx] / (2.0 * r), lo), hi)
                    for i, (idx, r, lo, hi) in enumerate(self._layout[0])]
        out = []
        for i in range(2):
            own = costates[..., i, self.driven_indices(i)]
            r = ops.as_like(self.effort_weights[i], own)
            u = own / (2.0 * r)
            lo = ops.as_like(self.control_lower[i], own)
            hi = ops.as_like(self.control_upper[i], own)
            out.append(ops.namespace(own).minimum(ops.namespace(own).maximum(u, lo), hi))
        return out

    def control_input(self, controls):
        """``sum_i B_i u_i``, ``[..., n]`` (numpy): each control added to the state it drives."""
        per, distinct = self._layout
        lead = np.shape(controls[0])[:-1]
        if np.shape(controls[1])[:-1] != lead:
            lead = np.broadcast_shapes(lead, np.shape(controls[1])[:-1])
        out = np.zeros(lead + (self.state_dim,), dtype=np.result_type(*controls))
        for (idx, *_), c in zip(per, controls):
            if distinct:
                out[..., idx] = c
            else:
                np.add.at(out, (Ellipsis, idx), c)
        return out

    def dynamics(self, x, controls):
        """``f(x, u) = a(x) + B u``, ``[..., n]``; ``controls`` as returned by :meth:`controls`."""
        if not ops._is_torch(x):
            return self.drift(x) + self.control_input(controls)
        f = self.drift(x)
        pieces = []
        for i in range(2):
            B = ops.as_like(self.input_matrix(i), x)
            pieces.append(controls[i] @ B.T)
        return f + ops.cat(pieces, axis=-1)

    def effort(self, controls):
        """``sum_k r_ik u_ik^2`` per player, ``[..., 2]``."""
        terms = []
        for i in range(2):
            r = self._layout[0][i][1] if not ops._is_torch(controls[i]) else \
                ops.as_like(self.effort_weights[i], controls[i])
            terms.append((r * controls[i] ** 2).sum(-1))
        return ops.stack(terms, axis=-1)

    def running_loss(self, x, controls, gamma=None):
        """``l_i(x, u_i)`` for both players, ``[..., 2]``."""
        return self.effort(controls) + self.state_cost(x, gamma)

    def hamiltonian(self, x, costates, controls, gamma=None):
        """``h_i = p_i . f(x, u) - l_i`` for both players, ``[..., 2]``."""
        f = self.dynamics(x, controls)
        return (costates * f[..., None, :]).sum(-1) - self.running_loss(x, controls, gamma)

    def terminal_value(self, x):
        """``V_i(T, x) = -c_i(x)``, ``[..., 2]``."""
        return -self.terminal_loss(x)

    def costate_rate(self, x, costates, gamma=None, penalty_scale: float = 1.0, cost_gradient=None,
                     drift_jacobian=None):
        """Pontryagin's costate equation ``dp_i/dt = -dh_i/dx = -(da/dx)^T p_i + s dq_i/dx`` at fixed controls
        (``B`` is constant, so the controls drop out), ``[..., 2, n]`` for ``x[..., n]``, ``costates[..., 2, n]``.

        The one statement of it: the PMP solver integrates it (numpy, from the game's analytic
        ``drift_jacobian`` and ``state_cost_derivatives``), the Pontryagin-rollout learner integrates it
        backward along its own trajectories (torch, on any device, from :meth:`costate_rate_terms`; the
        costates are held constant). A test checks that the two routes agree. ``cost_gradient`` (and, torch
        only, ``drift_jacobian``): the costate-free factors at ``x`` if the caller has them (the PMP solver
        from ``state_cost_terms``, the rollout learner for a whole trajectory at once)."""
        gamma = self._gamma(gamma)
        if not ops._is_torch(x):
            gq = self.state_cost_terms(x, gamma)[1] if cost_gradient is None else cost_gradient
            return -self.drift_vjp(x, costates) + penalty_scale * gq
        if drift_jacobian is None:
            drift_jacobian, own_gradient = self.costate_rate_terms(x, gamma)
            cost_gradient = own_gradient if cost_gradient is None else cost_gradient
        elif cost_gradient is None:
            raise ValueError("costate_rate: drift_jacobian without cost_gradient; pass both or neither")
        # (da/dx)^T p_i for both players at once: row vector p_i times the Jacobian
        return -(costates.detach() @ drift_jacobian) + penalty_scale * cost_gradient

    def costate_rate_terms(self, x, gamma=None):
        """torch: the factors of :meth:`costate_rate` that do not depend on the costates, by autograd through
        ``drift`` and ``state_cost``: ``da/dx[..., n, n]`` and ``dq_i/dx[..., 2, n]``, no gradients. ``n + 2``
        backward passes for any number of points (each point's drift and cost depend on that point only), so
        a trajectory's worth of points costs what one point does."""
        import torch

        gamma = self._gamma(gamma)
        with torch.enable_grad():
            y = x.detach().requires_grad_(True)
            drift, cost = self.drift(y), self.state_cost(y, gamma)
            n = y.shape[-1]
            rows = [torch.autograd.grad(drift[..., j].sum(), y, retain_graph=True)[0] for j in range(n)]
            grads = [torch.autograd.grad(cost[..., i].sum(), y, retain_graph=i == 0, allow_unused=True)[0]
                     for i in range(2)]
        grads = [torch.zeros_like(y) if g is None else g for g in grads]
        return torch.stack(rows, dim=-2).detach(), torch.stack(grads, dim=-2).detach()

    def plans(self, t: np.ndarray, x0: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Candidate open-loop plans ``(u_1[len(t), m_1], u_2[len(t), m_2])`` that seed the Pontryagin
        solver's guesses: by default the reference's four extreme action pairs (per player the last
        control at its upper or lower bound, other controls at the value nearest 0), one per ordering of
        the players. Games whose equilibria need other manoeuvres (swerving) override this."""
        out = []
        for hi1, hi2 in ((True, False), (False, True), (False, False), (True, True)):
            pair = []
            for i, hi in ((0, hi1), (1, hi2)):
                lo_b, up_b = np.array(self.control_lower[i]), np.array(self.control_upper[i])
                a = np.clip(np.zeros(len(lo_b)), lo_b, up_b)
                a[-1] = up_b[-1] if hi else lo_b[-1]
                pair.append(np.tile(a, (len(t), 1)))
            out.append((pair[0], pair[1]))
        return out

    def sample(self, domain: str | Box, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` starts from a Latin hypercube over a domain box (or its name), ``[n, state_dim]``."""
        box = domain if isinstance(domain, Box) else self.domain(domain)
        lo, hi = np.asarray(box.lower), np.asarray(box.upper)
        strata = (rng.permuted(np.tile(np.arange(n), (len(lo), 1)), axis=1).T + rng.random((n, len(lo)))) / n
        return lo + strata * (hi - lo)

    @staticmethod
    def _bound_text(name: str, lo: float, hi: float) -> str:
        if math.isinf(hi):
            return f"{name} >= {lo:g}"
        if math.isinf(lo):
            return f"{name} <= {hi:g}"
        return f"{lo:g} <= {name} <= {hi:g}"

    #: why a speed has a lower bound, for :attr:`physical_bounds`
    NO_REVERSING = "a speed is never negative: the cars do not reverse"

    def check_starts(self, starts, field: str = "initial_states") -> None:
        """Refuse starts (``[N, state_dim]``) outside :attr:`physical_bounds`, naming the first one, the state and
        its bound (a ``ValueError`` starting with ``field``)."""
        x = np.asarray(starts, dtype=float)
        for name, (lo, hi, why) in self.physical_bounds.items():
            j = self.state_names.index(name)
            bad = np.flatnonzero((x[:, j] < lo) | (x[:, j] > hi))
            if bad.size:
                i = int(bad[0])
                raise ValueError(f"{field}: start {i + 1} has {name} = {x[i, j]:g}, outside {self.name}'s physical "
                                 f"domain {self._bound_text(name, lo, hi)} ({why}); {bad.size} of {len(x)} starts "
                                 f"lie outside it: fix or drop them")

    def check_box(self, lower, upper, field: str = "box") -> None:
        """Refuse a start box that reaches outside :attr:`physical_bounds`, naming the state and its bound."""
        for name, (lo, hi, why) in self.physical_bounds.items():
            j = self.state_names.index(name)
            if lower[j] < lo or upper[j] > hi:
                raise ValueError(f"{field}: the range {lower[j]:g}:{upper[j]:g} of {name} reaches outside "
                                 f"{self.name}'s physical domain {self._bound_text(name, lo, hi)} ({why}); give a "
                                 f"range within it")

    def domain(self, name: str) -> Box:
        if name not in self.domains:
            raise ValueError(f"domain: {name!r} is not a domain of {self.name}; choose one of {sorted(self.domains)}")
        return self.domains[name]
