"""Case 2: collision avoidance on a narrow road (9-D value with time).

State ``(px1, py1, psi1, v1, px2, py2, psi2, v2)``: per player longitudinal and lateral position [m], heading
[rad], speed [m/s]. Unicycle ``px' = v cos psi``, ``py' = v sin psi``, ``psi' = omega``, ``v' = u`` with
``omega in [-1, 1] rad/s``, ``u in [-5, 10] m/s^2``, effort ``k omega^2 + u^2``. Horizon ``T = 3 s``; time since
the start. Value ``V_i = -(cost to go)``. Coordinates are the reference code's: lateral positions carry
a +32 m offset, ``py_paper = py - 32`` (lane ``pybar = 35`` is the paper's 3 m; X_GT's ``py in [34.25, 35.75]``
its ``[2.25, 3.75]``, X_HJ's ``[32, 38]`` its ``[0, 6]``). px runs along each player's own direction and
player 1 sees player 2 at ``R - px2`` on the same lateral axis, so ``delta = sqrt((R - px2 - px1)^2 +
(py2 - py1)^2)`` and the game are swap-symmetric. Both pay ``b sig(-gamma (delta - eta))`` (``gamma = inf``:
``b [delta <= eta]``); terminal loss ``c_i = -alpha px_i + (v_i - vbar)^2 + (py_i - pybar)^2``; collision:
``delta <= eta``, separation ``delta - eta``, the segment test exact (the nearest point of the segment of
``(R - px2 - px1, py2 - py1)`` to 0); figures plot ``delta`` over time against ``eta``. The paper defines no
expanded domain X_XP for this case, so there is none.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields

import numpy as np

from games import ops
from games.base import Box, DifferentialGame, segment_min_norm

#: d z / d x for z = (R - px2 - px1, py2 - py1), delta = |z|
_DZ_DX = np.array([[-1.0, 0, 0, 0, -1, 0, 0, 0], [0, -1, 0, 0, 0, 1, 0, 0]])


@dataclass(frozen=True)
class NarrowRoad(DifferentialGame):
    gamma: float = 5.0
    R: float = 70.0
    b: float = 1e4
    k: float = 100.0
    eta: float = 1.5
    alpha: float = 1e-6
    vbar: float = 18.0
    pybar: float = 35.0
    horizon: float = 3.0

    name = "narrow_road"
    state_names = ("px1", "py1", "psi1", "v1", "px2", "py2", "psi2", "v2")
    player_dims = (4, 4)
    control_names = (("omega1", "u1"), ("omega2", "u2"))
    control_lower = ((-1.0, -5.0), (-1.0, -5.0))
    control_upper = ((1.0, 10.0), (1.0, 10.0))
    driven_states = ((2, 3), (2, 3))
    paper_tables = ("table4",)
    figure_prefix = ""  # the paper's names: distance_gt.png
    pmp_strategies = ("planned",)
    pmp_fallback = ("homotopy", "reference")
    physical_bounds = {"v1": (0.0, math.inf, DifferentialGame.NO_REVERSING),
                       "v2": (0.0, math.inf, DifferentialGame.NO_REVERSING)}
    domains = {"gt": Box((15, 34.25, -math.pi / 180, 18) * 2, (20, 35.75, math.pi / 180, 25) * 2),
               "hj": Box((15, 32, -0.15, 18) * 2, (90, 38, 0.18, 25) * 2)}

    @property
    def effort_weights(self):
        return ((self.k, 1.0), (self.k, 1.0))

    def constants(self) -> dict:
        return {"game": self.name, **{f.name: getattr(self, f.name) for f in fields(self)}}

    def distance(self, x):
        return ((self.R - x[..., 4] - x[..., 0]) ** 2 + (x[..., 5] - x[..., 1]) ** 2) ** 0.5

    def state_cost(self, x, gamma=None):
        g, delta = self._gamma(gamma), self.distance(x)
        q = ops.indicator(delta <= self.eta, delta) if math.isinf(g) else ops.sigmoid(-g * (delta - self.eta))
        return ops.stack([self.b * q, self.b * q], axis=-1)

    def state_cost_terms(self, x, gamma=None, hessian=False):
        """:meth:`state_cost` and :meth:`state_cost_derivatives` at once (numpy, soft penalty; both players pay
        the same); :meth:`state_cost_derivatives` is this."""
        g = self._gamma(gamma)
        z0, z1 = self.R - x[..., 4] - x[..., 0], x[..., 5] - x[..., 1]
        delta = np.maximum((z0 * z0 + z1 * z1) ** 0.5, 1e-12)  # the cone tip delta = 0 is singular
        s = ops.sigmoid(-g * (delta - self.eta))
        ds = -g * s * (1 - s)  # d/d delta
        u0, u1 = z0 / delta, z1 / delta  # d delta / dz
        grad = np.zeros(x.shape[:-1] + (2, 8))
        bds = self.b * ds
        grad[..., 0, [0, 4, 1, 5]] = np.stack([-bds * u0, -bds * u0, -bds * u1, bds * u1], axis=-1)
        grad[..., 1, :] = grad[..., 0, :]
        q = np.stack([self.b * s, self.b * s], axis=-1)
        if not hessian:
            return q, grad
        dds = g**2 * s * (1 - s) * (1 - 2 * s)  # d^2/d delta^2
        u = np.stack([u0, u1], axis=-1)
        proj = (np.eye(2) - u[..., :, None] * u[..., None, :]) / delta[..., None, None]  # d^2 delta / dz^2
        hz = self.b * (dds[..., None, None] * u[..., :, None] * u[..., None, :] + ds[..., None, None] * proj)
        hess = np.zeros(x.shape[:-1] + (2, 8, 8))
        hess[..., 0, :, :] = _DZ_DX.T @ hz @ _DZ_DX
        hess[..., 1, :, :] = hess[..., 0, :, :]
        return q, grad, hess

    state_cost_derivatives = DifferentialGame.state_cost_derivatives_from_terms

    # ------------------------------------------------ the Pontryagin system written out (numpy, soft penalty)
    def _pmp_penalty(self, y, g):
        """The penalty's pieces along ``y[26, m]``, as :meth:`state_cost_terms` computes them: ``z``, ``delta``,
        the sigmoid, its derivative in delta and ``b`` times that, ``d delta / dz``."""
        z0, z1 = self.R - y[4] - y[0], y[5] - y[1]
        delta = np.maximum((z0 * z0 + z1 * z1) ** 0.5, 1e-12)
        sig = ops.sigmoid(-g * (delta - self.eta))
        ds = -g * sig * (1 - sig)
        return delta, sig, ds, self.b * ds, z0 / delta, z1 / delta

    def pmp_rates(self, y, gamma, scale):
        """:meth:`games.pmp.bvp.PMPSystem.general_fun`'s operations on the rows of ``y`` (the same numbers,
        without the general path's stacking and reshaping)."""
        g, s, m = self._gamma(gamma), scale, y.shape[1]
        _, sig, _, bds, u0, u1 = self._pmp_penalty(y, g)
        _, u = self._pmp_controls(y)
        out = np.empty((26, m))
        # views [car, component] of the states and [player, car, component] of the costates
        X, P = y[:8].reshape(2, 4, m), y[8:24].reshape(2, 2, 4, m)
        dX, dP = out[:8].reshape(2, 4, m), out[8:24].reshape(2, 2, 4, m)
        psi, v = X[:, 2], X[:, 3]
        c, sn = np.cos(psi), np.sin(psi)
        dX[:, 0], dX[:, 1], dX[:, 2:] = v * c, v * sn, u.reshape(2, 2, m)
        # both players' costates: -p da/dx + s dq/dx (both pay q; dq/dx is nonzero at states 0, 1, 4, 5)
        p0, p1 = P[:, :, 0], P[:, :, 1]
        np.negative(v * (p1 * c - p0 * sn), out=dP[:, :, 2])
        np.negative(p0 * c + p1 * sn, out=dP[:, :, 3])
        nb = -bds
        scaled = (lambda a: a) if s == 1.0 else (lambda a: s * a)  # times 1.0 is exact: skipped
        dP[:, 0, 0] = dP[:, 1, 0] = scaled(nb * u0)  # the same product twice: computed once
        dP[:, 0, 1], dP[:, 1, 1] = scaled(nb * u1), scaled(bds * u1)
        effort = self._pmp_constants[4] * u**2
        np.negative(effort[0::2] + effort[1::2] + scaled(self.b * sig), out=out[24:])
        return out

    @functools.cached_property
    def _pmp_jacobian_entries(self):
        """Flat indices into ``[26, 26]`` of the entries :meth:`pmp_rates_jacobian` fills, in its order."""
        drift = ((0, 2), (0, 3), (1, 2), (1, 3))  # d(px, py)/d(psi, v) of each car, [entry, car]
        rc = [(o + a, o + b) for a, b in drift for o in (0, 4)]
        rc += [(2, 10), (3, 11), (6, 22), (7, 23)]  # the controls' slopes
        pen = (0, 1, 4, 5)
        rc += [(base + a, b) for base in (8, 16) for a in pen for b in pen]  # s d^2q/dx^2, both players
        # minus the drift's curvature, [player, car]: (psi, psi), then (psi, v) and (v, psi)
        rc += [(base + o + 2, o + 2) for base in (8, 16) for o in (0, 4)]
        rc += [(base + o + 2, o + 3) for base in (8, 16) for o in (0, 4)]
        rc += [(base + o + 3, o + 2) for base in (8, 16) for o in (0, 4)]
        rc += [(base + o + b, base + o + a) for base in (8, 16) for a, b in drift for o in (0, 4)]  # -(da/dx)^T
        rc += [(24 + i, b) for i in (0, 1) for b in pen]  # -s dq/dx
        rc += [(24, 10), (24, 11), (25, 22), (25, 23)]  # the efforts' derivatives through the controls
        return np.array([r * 26 + c for r, c in rc])

    def pmp_rates_jacobian(self, y, gamma, scale):
        """:meth:`games.pmp.bvp.PMPSystem.general_fun_jac`'s entries (its operations in their order)."""
        g, s, m = self._gamma(gamma), scale, y.shape[1]
        delta, sig, ds, bds, u0, u1 = self._pmp_penalty(y, g)
        raw, u = self._pmp_controls(y)
        _, two_r, lo, hi, r = self._pmp_constants
        slopes = ((raw > lo) & (raw < hi)) / two_r
        dds = g**2 * sig * (1 - sig) * (1 - 2 * sig)
        # the Hessian of q in z, then in the states 0, 1, 4, 5 (d z / dx: -1 -1 / -1 +1 on z0 / z1)
        h00 = self.b * (dds * u0 * u0 + ds * ((1.0 - u0 * u0) / delta))
        h01 = self.b * (dds * u0 * u1 + ds * ((0.0 - u0 * u1) / delta))
        h10 = self.b * (dds * u1 * u0 + ds * ((0.0 - u1 * u0) / delta))  # h01 to rounding: as the general path
        h11 = self.b * (dds * u1 * u1 + ds * ((1.0 - u1 * u1) / delta))
        sh00, sh01, sh10, sh11 = s * h00, s * h01, s * h10, s * h11
        nsh01, nsh10, nsh11 = -sh01, -sh10, -sh11
        hq = np.array([sh00, sh01, sh00, nsh01, sh10, sh11, sh10, nsh11, sh00, sh01, sh00, nsh01,
                       nsh10, nsh11, nsh10, sh11])
        nb = -bds
        jq = np.array([-s * (nb * u0), -s * (nb * u1), -s * (nb * u0), -s * (bds * u1)])
        X, P = y[:8].reshape(2, 4, m), y[8:24].reshape(2, 2, 4, m)
        psi, v = X[:, 2], X[:, 3]
        c, sn = np.cos(psi), np.sin(psi)
        ax = np.array([-v * sn, c, v * c, sn]).reshape(8, m)
        p0, p1 = P[:, :, 0], P[:, :, 1]
        cross = (-(-p0 * sn + p1 * c)).reshape(4, m)
        V = np.concatenate([ax, slopes, hq, hq, (-(-v * (p0 * c + p1 * sn))).reshape(4, m), cross, cross, -ax, -ax,
                            jq, jq, -2 * r * u * slopes])
        D = np.zeros((m, 26 * 26))
        D[:, self._pmp_jacobian_entries] = V.T
        return D.reshape(m, 26, 26)

    def drift(self, x):
        if isinstance(x, np.ndarray):  # the same formulas written into one array (the PMP guesses call this a lot)
            out = np.zeros(x.shape, dtype=np.result_type(x, float))
            for o in (0, 4):
                v, psi = x[..., o + 3], x[..., o + 2]
                out[..., o], out[..., o + 1] = v * np.cos(psi), v * np.sin(psi)
            return out
        xp, zero = ops.namespace(x), x[..., 3] * 0
        return ops.stack([f for o in (0, 4) for f in (x[..., o + 3] * xp.cos(x[..., o + 2]),
                                                        x[..., o + 3] * xp.sin(x[..., o + 2]), zero, zero)], axis=-1)

    def drift_jacobian(self, x):
        jac = np.zeros(x.shape[:-1] + (8, 8))
        for o in (0, 4):
            c, s, v = np.cos(x[..., o + 2]), np.sin(x[..., o + 2]), x[..., o + 3]
            jac[..., o, o + 2], jac[..., o, o + 3], jac[..., o + 1, o + 2], jac[..., o + 1, o + 3] = -v * s, c, v * c, s
        return jac

    def drift_vjp(self, x, p):
        out = np.zeros(np.broadcast_shapes(x.shape[:-1] + (1, 8), p.shape))
        for o in (0, 4):
            c, s, v = np.cos(x[..., None, o + 2]), np.sin(x[..., None, o + 2]), x[..., None, o + 3]
            out[..., o + 2] = v * (p[..., o + 1] * c - p[..., o] * s)
            out[..., o + 3] = p[..., o] * c + p[..., o + 1] * s
        return out

    def drift_curvature(self, x, p):
        curv = np.zeros(x.shape[:-1] + (8, 8))
        for o in (0, 4):
            c, s, v = np.cos(x[..., o + 2]), np.sin(x[..., o + 2]), x[..., o + 3]
            curv[..., o + 2, o + 2] = -v * (p[..., o] * c + p[..., o + 1] * s)
            curv[..., o + 2, o + 3] = curv[..., o + 3, o + 2] = -p[..., o] * s + p[..., o + 1] * c
        return curv

    def terminal_loss(self, x):
        return ops.stack([-self.alpha * x[..., o] + (x[..., o + 3] - self.vbar) ** 2 + (x[..., o + 1] - self.pybar) ** 2
                          for o in (0, 4)], axis=-1)

    def terminal_derivatives(self, x):
        grad, hess = np.zeros(x.shape[:-1] + (2, 8)), np.zeros(x.shape[:-1] + (2, 8, 8))
        for p, o in enumerate((0, 4)):
            grad[..., p, o], grad[..., p, o + 1] = -self.alpha, 2 * (x[..., o + 1] - self.pybar)
            grad[..., p, o + 3] = 2 * (x[..., o + 3] - self.vbar)
            hess[..., p, o + 1, o + 1] = hess[..., p, o + 3, o + 3] = 2.0
        return grad, hess

    def pmp_terminal(self, x):
        grad, c = np.zeros((2, 8)), np.empty(2)
        for p, o in enumerate((0, 4)):
            ev, ey = x[o + 3] - self.vbar, x[o + 1] - self.pybar
            grad[p, o], grad[p, o + 1], grad[p, o + 3] = -self.alpha, 2 * ey, 2 * ev
            c[p] = -self.alpha * x[o] + ev ** 2 + ey ** 2
        return c, grad

    def plans(self, t, x0):
        """Seeds for the Pontryagin solver: both orders of swerving apart before the cars meet (steer by
        +-w for tau, back by -+w for tau: about 1 m of lateral offset each, heading restored). Straight
        plans converge to the costly drive-through equilibria (V ~ -600)."""
        v = max(x0[3] + x0[7], 1.0)
        tau = float(np.clip((self.R - x0[0] - x0[4]) / v / 2, 0.1, 1.0))
        w = float(np.clip(1.0 / (0.5 * v * tau**2), 0.0, 1.0))
        steer = np.where(t < tau, w, np.where(t < 2 * tau, -w, 0.0))
        zero = np.zeros_like(t)
        return [(np.stack([s1 * steer, zero], -1), np.stack([-s1 * steer, zero], -1)) for s1 in (1.0, -1.0)]

    def collides(self, x):
        return self.distance(x) <= self.eta

    def separation(self, x):
        return np.asarray(self.distance(np.asarray(x, dtype=float))) - self.eta

    def segment_collides(self, a, b, substeps=32):
        def rel(y):  # delta's vector, linear in the state: its segment is the image of the state segment
            return np.stack([self.R - y[..., 4] - y[..., 0], y[..., 5] - y[..., 1]], axis=-1)

        return segment_min_norm(rel(np.asarray(a, dtype=float)), rel(np.asarray(b, dtype=float))) <= self.eta

    def clearance(self, x):
        return self.distance(x), self.eta, "distance [m]"
