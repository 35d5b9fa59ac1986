"""Case 1: the uncontrolled intersection (5-D value with time).

State ``x = (d1, v1, d2, v2)``: distance travelled on the own road [m] and speed [m/s] of each car;
the roads cross at ``d = R/2``. Dynamics ``d' = v``, ``v' = u`` with acceleration ``u in [-5, 10] m/s^2``.
Horizon ``T = 3 s``; time since the start. Value ``V_i = -(cost to go)``.

Running loss ``l_i = u_i^2 + b * pen_i(d1, d2)`` with the window
``sigma(d; theta) = sig(gamma (d - R/2 + theta W/2)) * sig(-gamma (d - R/2 - W/2 - L))``, about 1 on
``[R/2 - theta W/2, R/2 + W/2 + L]`` (``[34.25, 38.75]`` for type a, theta=1; ``[31.25, 38.75]`` for
na, theta=5). ``penalty="shared"`` (the reference code's, default: every published number and data
set used it): both pay ``b sigma(d1; theta1) sigma(d2; theta2)``. ``penalty="per_player"`` (the paper's
equation): player i pays ``b sigma(d_i; theta_i) sigma(d_-i; 1)``. ``gamma = inf`` is the hard
indicator of the same windows. Terminal loss ``c_i = -alpha d_i(T) + (v_i(T) - vbar)^2``.
Collision test: (d1, d2) inside ``[34.25, 38.75]^2`` (the type-a box, the reference's rule for every
type configuration; ``collision_box="types"`` uses each player's own window instead). Separation: the
L-infinity distance of ``(d1, d2)`` outside the box, minus the penetration depth inside; the segment test
is the exact slab test (positions move linearly within a semi-implicit Euler step). Figures project on
``(d1, d2)``: the box filled, a non-aggressive player's own window hollow.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from games import ops
from games.base import Box, DifferentialGame, segment_meets_box

THETA = {"a": 1.0, "na": 5.0}


@dataclass(frozen=True)
class Intersection(DifferentialGame):
    types: tuple[str, str] = ("a", "a")
    gamma: float = 5.0
    penalty: str = "shared"
    collision_box: str = "reference"
    R: float = 70.0
    L: float = 3.0
    W: float = 1.5
    b: float = 1e4
    alpha: float = 1e-6
    vbar: float = 18.0
    horizon: float = 3.0

    name = "intersection"
    state_names = ("d1", "v1", "d2", "v2")
    player_dims = (2, 2)
    control_names = (("u1",), ("u2",))
    control_lower = ((-5.0,), (-5.0,))
    control_upper = ((10.0,), (10.0,))
    effort_weights = ((1.0,), (1.0,))
    driven_states = ((1,), (1,))
    projection = (0, 2)
    distances = (0, 2)  # the state indices of d1, d2 (the collision test's coordinates)
    paper_tables = ("table1", "table2", "table3")
    figure_prefix = ""  # the paper's names: trajectories_a_a_gt.png
    physical_bounds = {"v1": (0.0, math.inf, DifferentialGame.NO_REVERSING),
                       "v2": (0.0, math.inf, DifferentialGame.NO_REVERSING)}
    domains = {
        "gt": Box((15, 18, 15, 18), (20, 25, 20, 25)),
        "xp": Box((15, 18, 15, 18), (30, 25, 30, 25)),
        "hj": Box((15, 15, 15, 15), (105, 32, 105, 32)),
    }

    def __post_init__(self):
        super().__post_init__()
        for field, value, choices in (("types", self.types, None), ("penalty", self.penalty, ("shared", "per_player")),
                                      ("collision_box", self.collision_box, ("reference", "types"))):
            if choices is None:
                if isinstance(value, str) or len(value) != 2 or any(t not in THETA for t in value):
                    raise ValueError(f"types: {value!r} is not a pair of player types; use two of {sorted(THETA)}")
                object.__setattr__(self, "types", tuple(value))  # a list (from YAML) would make the game unhashable
            elif value not in choices:
                raise ValueError(f"{field}: {value!r} is unknown; choose one of {choices}")

    def constants(self) -> dict:
        keys = ("types", "gamma", "penalty", "collision_box", "R", "L", "W", "b", "alpha", "vbar", "horizon")
        return {"game": self.name, **{k: getattr(self, k) for k in keys}}

    def window(self, theta: float) -> tuple[float, float]:
        return self.R / 2 - theta * self.W / 2, self.R / 2 + self.W / 2 + self.L

    def _sigma(self, d, theta, gamma, order=0):
        """The window sigma(d; theta) and, for order 2, its first and second d-derivatives."""
        lo, hi = self.window(theta)
        if math.isinf(gamma):
            return ops.indicator((d >= lo) & (d <= hi), d)
        s1, s2 = ops.sigmoid(gamma * (d - lo)), ops.sigmoid(-gamma * (d - hi))
        if order == 0:
            return s1 * s2
        g1, g2 = gamma * s1 * (1 - s1), -gamma * s2 * (1 - s2)
        h1, h2 = gamma**2 * s1 * (1 - s1) * (1 - 2 * s1), gamma**2 * s2 * (1 - s2) * (1 - 2 * s2)
        return s1 * s2, g1 * s2 + s1 * g2, h1 * s2 + 2 * g1 * g2 + s1 * h2

    def _factors(self):
        """Per player: ((state index, theta), (state index, theta)) of the two window factors."""
        t1, t2 = THETA[self.types[0]], THETA[self.types[1]]
        if self.penalty == "shared":
            return (((0, t1), (2, t2)), ((0, t1), (2, t2)))
        return (((0, t1), (2, 1.0)), ((2, t2), (0, 1.0)))

    def state_cost(self, x, gamma=None):
        g = self._gamma(gamma)
        return ops.stack([self.b * self._sigma(x[..., i], ti, g) * self._sigma(x[..., j], tj, g)
                          for (i, ti), (j, tj) in self._factors()], axis=-1)

    @functools.cached_property
    def _windows(self):
        """The distinct windows of :meth:`_factors` (state index, lower, upper edge: index arrays), per player
        which two of them it pays (player p's cost is ``b sigma[first[p]] sigma[second[p]]``), and the state
        indices and edges twice over (lower edges, then upper)."""
        keys = list(dict.fromkeys(k for pair in self._factors() for k in pair))
        index = np.array([k[0] for k in keys])
        lo, hi = (np.array([self.window(k[1])[e] for k in keys]) for e in (0, 1))
        first, second = (np.array([keys.index(pair[e]) for pair in self._factors()]) for e in (0, 1))
        return index, lo, hi, first, second, np.concatenate([index, index]), np.concatenate([lo, hi])

    def state_cost_terms(self, x, gamma=None, hessian=False):
        """:meth:`state_cost` and :meth:`state_cost_derivatives` at once, every window's sigmoids computed once
        for all players (numpy, soft penalty); :meth:`state_cost_derivatives` is this."""
        expit = ops.expit()
        g = self._gamma(gamma)
        index, lo, hi, first, second, index2, edges = self._windows
        w = len(index)
        # _sigma's two sigmoids sig(g (d - lo)) and sig(-g (d - hi)) of every window, in one call
        sg = np.repeat([g, -g], w)
        both = expit(sg * (x[..., index2] - edges))
        dboth = sg * both * (1 - both)
        s1, s2, g1, g2 = both[..., :w], both[..., w:], dboth[..., :w], dboth[..., w:]
        sig, dsig = s1 * s2, g1 * s2 + s1 * g2
        si, sj, gi, gj = sig[..., first], sig[..., second], dsig[..., first], dsig[..., second]
        players, i, j = np.arange(2), index[first], index[second]
        grad = np.zeros(x.shape[:-1] + (2, 4))
        grad[..., players, i], grad[..., players, j] = self.b * gi * sj, self.b * si * gj
        q = self.b * si * sj
        if not hessian:
            return q, grad
        h1, h2 = g**2 * s1 * (1 - s1) * (1 - 2 * s1), g**2 * s2 * (1 - s2) * (1 - 2 * s2)
        hsig = h1 * s2 + 2 * g1 * g2 + s1 * h2
        hess = np.zeros(x.shape[:-1] + (2, 4, 4))
        hess[..., players, i, i] = self.b * hsig[..., first] * sj
        hess[..., players, j, j] = self.b * si * hsig[..., second]
        hess[..., players, i, j] = hess[..., players, j, i] = self.b * gi * gj
        return q, grad, hess

    state_cost_derivatives = DifferentialGame.state_cost_derivatives_from_terms

    # ------------------------------------------------ the Pontryagin system written out (numpy, soft penalty)
    @functools.cached_property
    def _pmp_windows(self):
        """:attr:`_windows` as :meth:`_pmp_penalty` uses them: the state rows twice, the sigmoids' signs (``g`` times
        them is ``state_cost_terms``'s ``[g, -g]`` repeated, exactly) and edges as columns, each player's windows;
        and the rows of ``pmp_rates`` that hold ``s dq/dx`` (each player's costate of its windows' two ``d``)."""
        index, _, _, first, second, index2, edges = self._windows
        signs = np.repeat([1.0, -1.0], len(index))[:, None]
        costate = self.state_dim * (1 + np.arange(2))
        return index2, signs, edges[:, None], first, second, costate + index[first], costate + index[second]

    def _pmp_penalty(self, y, g):
        """Every window's two sigmoids and their d-derivatives (``[w, m]`` each) along ``y[14, m]``, and per
        player (``[2, m]``) its two windows and their derivatives, as :meth:`state_cost_terms` computes them."""
        expit = ops.expit()
        index2, signs, edges, first, second, *_ = self._pmp_windows
        w = len(signs) // 2
        sg = g * signs
        both = expit(sg * (y[index2] - edges))
        dboth = sg * both * (1 - both)
        s1, s2, g1, g2 = both[:w], both[w:], dboth[:w], dboth[w:]
        sig, dsig = s1 * s2, g1 * s2 + s1 * g2
        return (s1, s2, g1, g2), (sig[first], sig[second], dsig[first], dsig[second])

    @functools.cached_property
    def _pmp_rate_products(self):
        """For :meth:`pmp_rates`: rows of ``[sigma; dsigma]`` (``[2w, m]``, every window) whose products ``b A B`` are
        per player ``dsigma_i sigma_j``, ``sigma_i dsigma_j`` and ``sigma_i sigma_j`` (``[6]`` each, in that order),
        and the rows of ``pmp_rates`` that the first four go to (``s dq/dx`` at each player's windows' two ``d``)."""
        index2, _, _, first, second, rows_i, rows_j = self._pmp_windows
        w = len(index2) // 2
        return (np.concatenate([w + first, first, first]), np.concatenate([second, w + second, second]),
                np.concatenate([rows_i, rows_j]))

    def pmp_rates(self, y, gamma, scale):
        """:meth:`games.pmp.bvp.PMPSystem.general_fun`'s operations on the rows of ``y[14, m]`` (the same numbers,
        without the general path's stacking and reshaping; the products of all players' windows in one array
        each), ``[14, m]``; ``None`` for the hard penalty."""
        expit = ops.expit()
        g, s, b = self._gamma(gamma), scale, self.b
        if not math.isfinite(g):
            return None
        index2, signs, edges, *_ = self._pmp_windows
        A, B, rows = self._pmp_rate_products
        w, m = len(signs) // 2, y.shape[1]
        # _pmp_penalty's sigmoids sg (d - edge) and their slopes sg s (1 - s), written into fewer arrays
        sg = g * signs
        both = y[index2]
        both -= edges
        both *= sg
        expit(both, out=both)
        dboth = sg * both
        dboth *= 1 - both
        s1, s2, g1, g2 = both[:w], both[w:], dboth[:w], dboth[w:]
        sd = np.empty((2 * w, m))  # [sigma; dsigma] of every window: s1 s2, g1 s2 + s1 g2
        np.multiply(s1, s2, out=sd[:w])
        np.multiply(s1, g2, out=sd[w:])
        sd[w:] += g1 * s2
        sbp = sd[A]  # s (b A B): s dq_i/dd_i, s dq_i/dd_j, s q_i
        sbp *= b
        sbp *= sd[B]
        if s != 1.0:  # times 1.0 is exact
            sbp *= s
        rows_u, two_r, lo, hi, r = self._pmp_constants
        out = np.empty((14, m))
        out[0:4:2] = y[1:4:2]  # d' = v, v' = u (_pmp_controls's u, written into its rows)
        u = np.minimum(np.maximum(y[rows_u] / two_r, lo), hi, out=out[1:4:2])
        # -(da/dx)^T p (d' = v moves each p_d into the p_v row), then s dq/dx at each player's windows' d
        np.negative(y[4:12:2], out=out[5:12:2])
        out[rows] = sbp[:4]
        u2 = u * u
        u2 *= r
        u2 += sbp[4:]
        np.negative(u2, out=out[12:])
        return out

    @functools.cached_property
    def _pmp_jacobian_entries(self):
        """Flat indices into ``[14, 14]`` of the entries :meth:`pmp_rates_jacobian` fills (in its order, rows
        ``[2]`` per kind: one per player), and of the constant ones with their values."""
        index, _, _, first, second, *_ = self._windows
        n, rows = self.state_dim, self._pmp_constants[0]
        v, d = np.concatenate([p[0] for p in self._layout[0]]), np.array(self.distances)  # [player]
        i, j, p, J = index[first], index[second], n + n * np.arange(2), 3 * n + np.arange(2)
        # v' on p (the control's slope), s d^2q/dx^2 (ii, jj, ij, ji), -s dq/dx (i, j), the effort through u
        r = np.concatenate([v, p + i, p + j, p + i, p + j, J, J, J])
        c = np.concatenate([rows, i, j, j, i, i, j, rows])
        # d' = v, and -(da/dx)^T: p_v' = -p_d
        const = np.concatenate([d * (3 * n + 2) + v, ((p[:, None] + v) * (3 * n + 2) + p[:, None] + d).ravel()])
        return r * (3 * n + 2) + c, const, np.repeat([1.0, -1.0], [2, 4])

    def pmp_rates_jacobian(self, y, gamma, scale):
        """:meth:`games.pmp.bvp.PMPSystem.general_fun_jac`'s entries (its operations in their order),
        ``[m, 14, 14]``; ``None`` for the hard penalty."""
        g, s, b, m = self._gamma(gamma), scale, self.b, y.shape[1]
        if not math.isfinite(g):
            return None
        (s1, s2, g1, g2), (si, sj, gi, gj) = self._pmp_penalty(y, g)
        raw, u = self._pmp_controls(y)
        _, two_r, lo, hi, r = self._pmp_constants
        first, second = self._windows[3:5]
        slopes = ((raw > lo) & (raw < hi)) / two_r
        h1, h2 = g**2 * s1 * (1 - s1) * (1 - 2 * s1), g**2 * s2 * (1 - s2) * (1 - 2 * s2)
        hsig = h1 * s2 + 2 * g1 * g2 + s1 * h2
        hij = s * (b * gi * gj)
        V = np.concatenate([slopes, s * (b * hsig[first] * sj), s * (b * si * hsig[second]), hij, hij,
                            -s * (b * gi * sj), -s * (b * si * gj), -2 * r * u * slopes])
        entries, const, values = self._pmp_jacobian_entries
        D = np.zeros((m, 14 * 14))
        D[:, entries], D[:, const] = V.T, values
        return D.reshape(m, 14, 14)

    def drift(self, x):
        if isinstance(x, np.ndarray):  # the same formulas written into one array (the PMP guesses call this a lot)
            out = np.zeros(x.shape, dtype=np.result_type(x, float))
            out[..., 0::2] = x[..., 1::2]
            return out
        zero = x[..., 1] * 0
        return ops.stack([x[..., 1], zero, x[..., 3], zero], axis=-1)

    def drift_jacobian(self, x):
        jac = np.zeros(x.shape[:-1] + (4, 4))
        jac[..., 0, 1] = jac[..., 2, 3] = 1.0
        return jac

    def drift_vjp(self, x, p):
        out = np.zeros(np.broadcast_shapes(x.shape[:-1] + (1, 4), p.shape))
        out[..., 1], out[..., 3] = p[..., 0], p[..., 2]  # d(d_i)/dt = v_i
        return out

    def drift_curvature(self, x, p):
        return np.zeros(x.shape[:-1] + (4, 4))

    def terminal_loss(self, x):
        return ops.stack([-self.alpha * x[..., k] + (x[..., k + 1] - self.vbar) ** 2 for k in (0, 2)], axis=-1)

    def terminal_derivatives(self, x):
        grad, hess = np.zeros(x.shape[:-1] + (2, 4)), np.zeros(x.shape[:-1] + (2, 4, 4))
        for p, k in enumerate((0, 2)):
            grad[..., p, k], grad[..., p, k + 1] = -self.alpha, 2 * (x[..., k + 1] - self.vbar)
            hess[..., p, k + 1, k + 1] = 2.0
        return grad, hess

    def pmp_terminal(self, x):
        e1, e2 = x[1] - self.vbar, x[3] - self.vbar
        grad = np.zeros((2, 4))
        grad[0, 0] = grad[1, 2] = -self.alpha
        grad[0, 1], grad[1, 3] = 2 * e1, 2 * e2
        return np.array([-self.alpha * x[0] + e1 ** 2, -self.alpha * x[2] + e2 ** 2]), grad

    def box(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The collision box ``((lo1, hi1), (lo2, hi2))`` on ``(d1, d2)``."""
        thetas = (1.0, 1.0) if self.collision_box == "reference" else tuple(THETA[t] for t in self.types)
        return self.window(thetas[0]), self.window(thetas[1])

    def collides(self, x):
        (lo1, hi1), (lo2, hi2) = self.box()
        d1, d2 = x[..., self.distances[0]], x[..., self.distances[1]]
        return (d1 >= lo1) & (d1 <= hi1) & (d2 >= lo2) & (d2 <= hi2)

    def separation(self, x):
        (lo1, hi1), (lo2, hi2) = self.box()
        d = np.asarray(x, dtype=float)[..., list(self.distances)]
        return np.max(np.stack([lo1 - d[..., 0], d[..., 0] - hi1, lo2 - d[..., 1], d[..., 1] - hi2]), axis=0)

    def segment_collides(self, a, b, substeps=32):
        (lo1, hi1), (lo2, hi2) = self.box()
        d = list(self.distances)
        return segment_meets_box(np.asarray(a)[..., d], np.asarray(b)[..., d], (lo1, lo2), (hi1, hi2))

    def collision_boxes(self):
        (lo1, hi1), (lo2, hi2) = self.box()
        boxes = [((lo1, hi1), (lo2, hi2), "collision")]
        for i, t in enumerate(self.types):
            if THETA[t] != 1.0:  # a non-aggressive player's own window, against the other's box side
                w = self.window(THETA[t])
                boxes.append((w, (lo2, hi2), "player1") if i == 0 else ((lo1, hi1), w, "player2"))
        return boxes
