"""The Pontryagin two-point boundary-value problem of a game, with exact Jacobians.

Augmented state ``y`` (``3n + 2`` components, in this order): the state ``x`` (``n``), player 1's
costate ``p_1 = dV_1/dx`` (``n``: blocks lambda_11, lambda_12), player 2's ``p_2`` (``lambda_21,
lambda_22``), and the costs to go ``J_1, J_2`` (``V_i = -J_i``). With the Hamiltonian-maximising
controls ``u_i(p_i)`` (:meth:`games.base.DifferentialGame.controls`) the necessary conditions are

    x'   = a(x) + sum_j B_j u_j                       x(0) = x0
    p_i' = -(da/dx)^T p_i + s dq_i/dx                 p_i(T) = -dc_i/dx (x(T))
    J_i' = -(r_i u_i^2 + s q_i)                       J_i(T) = c_i(x(T))

where ``s`` (``penalty_scale``, 1 for the game itself) scales the state cost for continuation. These are
the *open-loop* Nash conditions (the other player's control is a function of time); they coincide with
the feedback (HJI) equilibrium whenever a player's value does not depend on the other's feedback, and the
study treats them as the HJI characteristics. ``fun_jac`` and ``bc_jac`` are the exact derivatives
(the clip of the controls contributes its a.e. derivative: 1 inside the box, 0 on its faces).
"""

from __future__ import annotations

import functools

import numpy as np

from games.base import DifferentialGame


class PMPSystem:
    """Right-hand side, boundary conditions and their Jacobians for ``scipy.integrate.solve_bvp``."""

    def __init__(self, game: DifferentialGame, x0: np.ndarray, penalty_scale: float = 1.0, gamma: float | None = None):
        self.game = game
        self.x0 = np.asarray(x0, dtype=float)
        self.scale = float(penalty_scale)
        self.gamma = game.gamma if gamma is None else gamma
        self.n = game.state_dim
        self.size = 3 * self.n + 2
        #: the boundary conditions are separated: the first ``n_left`` (``x(0) = x0``) hold at t = 0, the rest at T
        self.n_left = self.n
        # per player: (full-state indices driven, effort weights, lower, upper)
        self._drive = [(np.array(game.driven_indices(i)), np.array(game.effort_weights[i], float),
                        np.array(game.control_lower[i], float), np.array(game.control_upper[i], float)) for i in (0, 1)]

    # -------------------------------------------------------------- unpacking
    def split(self, Y: np.ndarray):
        """``Y[m, 3n+2]`` -> x ``[m, n]``, costates ``[m, 2, n]``, J ``[m, 2]``."""
        n = self.n
        return Y[:, :n], Y[:, n:3 * n].reshape(-1, 2, n), Y[:, 3 * n:]

    def controls(self, P: np.ndarray):
        return self.game.controls(P)

    def _control_slopes(self, P: np.ndarray):
        """Per player, ``du_ik / dp_i[driven_k]``, ``[m, m_i]``: 1/(2 r) inside the box, 0 when clipped."""
        slopes = []
        for i, (idx, r, lo, hi) in enumerate(self._drive):
            raw = P[:, i, idx] / (2 * r)
            slopes.append(((raw > lo) & (raw < hi)) / (2 * r))
        return slopes

    # -------------------------------------------------------------- the ODE
    def fun(self, t: np.ndarray, y: np.ndarray) -> np.ndarray:
        out = self.game.pmp_rates(y, self.gamma, self.scale)
        return self.general_fun(t, y) if out is None else out

    def fun_jac(self, t: np.ndarray, y: np.ndarray) -> np.ndarray:
        D = self.game.pmp_rates_jacobian(y, self.gamma, self.scale)
        return self.general_fun_jac(t, y) if D is None else np.moveaxis(D, 0, -1)

    def general_fun(self, t: np.ndarray, y: np.ndarray) -> np.ndarray:
        """:meth:`fun` from the game's general maths (what a game's ``pmp_rates`` must equal)."""
        Y = y.T
        x, P, _ = self.split(Y)
        game, s = self.game, self.scale
        u = game.controls(P)
        q, gq = game.state_cost_terms(x, self.gamma)
        out = np.empty((len(Y), self.size))
        n = self.n
        out[:, :n] = game.dynamics(x, u)
        out[:, n:3 * n] = game.costate_rate(x, P, self.gamma, s, cost_gradient=gq).reshape(len(Y), -1)
        out[:, 3 * n:] = -(game.effort(u) + s * q)
        return out.T

    def general_fun_jac(self, t: np.ndarray, y: np.ndarray) -> np.ndarray:
        """:meth:`fun_jac` from the game's general maths."""
        Y = y.T
        m, n = len(Y), self.n
        x, P, _ = self.split(Y)
        game, s = self.game, self.scale
        u = game.controls(P)
        _, gq, Hq = game.state_cost_terms(x, self.gamma, hessian=True)
        ax = game.drift_jacobian(x)
        slopes = self._control_slopes(P)
        D = np.zeros((m, self.size, self.size))
        xs = slice(0, n)
        D[:, xs, xs] = ax
        axT = -np.swapaxes(ax, 1, 2)
        for i in (0, 1):
            ps = slice(n + i * n, n + (i + 1) * n)
            idx, r = self._drive[i][0], self._drive[i][1]
            # x' depends on p_i through u_i(p_i[driven])
            D[:, idx, n + i * n + idx] = slopes[i]
            # p_i' = -(da/dx)^T p_i + s dq_i/dx
            D[:, ps, xs] = -game.drift_curvature(x, P[:, i]) + s * Hq[:, i]
            D[:, ps, ps] = axT
            # J_i' = -(r u_i^2 + s q_i)
            D[:, 3 * n + i, xs] = -s * gq[:, i]
            D[:, 3 * n + i, n + i * n + idx] = -2 * r * u[i] * slopes[i]
        return np.moveaxis(D, 0, -1)

    # ------------------------------------------------- boundary conditions
    def bc(self, ya: np.ndarray, yb: np.ndarray) -> np.ndarray:
        n = self.n
        xT = yb[:n]
        written_out = self.game.pmp_terminal(xT)
        c, gc = written_out if written_out is not None else (self.game.terminal_loss(xT),
                                                              self.game.terminal_derivatives(xT)[0])
        out = np.empty(self.size)  # x(0) - x0, p_i(T) + dc_i/dx, J_i(T) - c_i (written in place, no concatenation)
        np.subtract(ya[:n], self.x0, out=out[:n])
        np.add(yb[n:3 * n], gc.reshape(2 * n), out=out[n:3 * n])
        np.subtract(yb[3 * n:], c, out=out[3 * n:])
        return out

    @functools.cached_property
    def _bc_jac_constants(self):
        """``bc_jac``'s entries that do not depend on ``y``: d/d y(a), and d/d y(b)'s identity blocks."""
        n, k = self.n, self.size
        dya, dyb = np.zeros((k, k)), np.zeros((k, k))
        dya[:n, :n] = np.eye(n)
        dyb[n:3 * n, n:3 * n] = np.eye(2 * n)
        dyb[3 * n:, 3 * n:] = np.eye(2)
        return dya, dyb

    def bc_jac(self, ya: np.ndarray, yb: np.ndarray):
        n = self.n
        gc, Hc = self.game.terminal_derivatives(yb[:n])
        dya, dyb = (a.copy() for a in self._bc_jac_constants)
        dyb[n:3 * n, :n] = Hc.reshape(2 * n, n)  # p_i(T) + dc_i/dx
        dyb[3 * n:, :n] = -gc  # J_i(T) - c_i
        return dya, dyb

    # ------------------------------------------------------- integration
    def propagate(self, t: np.ndarray, controls: list[np.ndarray], substeps: int = 2):
        """States from ``x0`` under the controls ``u_i[..., len(t), m_i]`` (piecewise constant on the mesh ``t``,
        RK4 with ``substeps`` steps per interval; a leading axis holds several plans, integrated together):
        ``x[..., len(t), n]`` and the states at every sub-step's start and midpoint,
        ``[..., len(t) - 1, substeps, 2, n]``."""
        game, n, S = self.game, self.n, substeps
        bu = game.control_input([np.asarray(c, dtype=float) for c in controls])  # B u on every interval
        lead = bu.shape[:-2]
        xs = np.empty(lead + (len(t), n))
        xs[..., 0, :] = self.x0
        mids = np.empty(lead + (len(t) - 1, S, 2, n))
        drift = game.drift
        z = xs[..., 0, :]
        for k in range(len(t) - 1):
            h, b = (t[k + 1] - t[k]) / S, bu[..., k, :]
            for j in range(S):  # dynamics(z, u_k) = drift(z) + B u_k
                k1 = drift(z) + b
                k2 = drift(z + h / 2 * k1) + b
                k3 = drift(z + h / 2 * k2) + b
                k4 = drift(z + h * k3) + b
                mids[..., k, j, 0, :], mids[..., k, j, 1, :] = z, z + h / 2 * k2
                z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            xs[..., k + 1, :] = z
        return xs, mids

    def sweep(self, t: np.ndarray, controls: list[np.ndarray], substeps: int = 2) -> np.ndarray:
        """One forward-backward pass: states forward under the given controls (:meth:`propagate`), then
        costates and costs backward along that path.

        Returns the augmented ``y[..., 3n+2, len(t)]`` (a leading axis of ``controls``: one per plan): a guess
        whose costates and costs are consistent with its states (only the controls implied by the costates
        may disagree with ``controls``).
        """
        game, n, s, S = self.game, self.n, self.scale, substeps
        xs, mids = self.propagate(t, controls, substeps)
        lead = xs.shape[:-2]
        # the costate/cost ODE is linear along a fixed path: evaluate its coefficients in one batch
        pts = np.concatenate([mids.reshape(lead + (-1, n)), xs[..., -1:, :]], axis=-2)
        q, gq = game.state_cost_terms(pts, self.gamma)
        ax = game.drift_jacobian(pts)
        effort = game.effort(controls)
        gc, _ = game.terminal_derivatives(xs[..., -1, :])
        P, J = -gc, game.terminal_loss(xs[..., -1, :]).astype(float)
        out = np.empty(lead + (len(t), 2 * n + 2))
        out[..., -1, :2 * n], out[..., -1, 2 * n:] = P.reshape(lead + (2 * n,)), J

        def rhs(P, point, k):  # d/dt of (P, J) at sub-grid point ``point``
            return -(P @ ax[..., point, :, :]) + s * gq[..., point, :, :], -(effort[..., k, :] + s * q[..., point, :])

        last = pts.shape[-2] - 1
        for k in range(len(t) - 2, -1, -1):
            h = (t[k + 1] - t[k]) / S
            for j in range(S - 1, -1, -1):
                start, mid = (k * S + j + 1) * 2, (k * S + j) * 2 + 1  # flat indices into pts
                start = start if (k * S + j + 1) < (len(t) - 1) * S else last
                end = (k * S + j) * 2
                a1, b1 = rhs(P, start, k)
                a2, b2 = rhs(P - h / 2 * a1, mid, k)
                a3, b3 = rhs(P - h / 2 * a2, mid, k)
                a4, b4 = rhs(P - h * a3, end, k)
                P = P - h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
                J = J - h / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
            out[..., k, :2 * n], out[..., k, 2 * n:] = P.reshape(lead + (2 * n,)), J
        return np.swapaxes(np.concatenate([xs, out], axis=-1), -1, -2)
