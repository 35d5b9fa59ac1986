"""``scipy.integrate.solve_bvp`` for problems with separated boundary conditions, with a banded Newton solve.

This is scipy's solver (version pinned in pyproject.toml; its spline, mesh refinement, result and messages
are in :mod:`games.pmp.bvp_parts`, scipy keeping them private; ``collocation_fun``'s formulas are copied into
a generator, :func:`_collocation_fun`, so that its two evaluations can be answered side by side with other
solves'): the same 4th-order
collocation, the same damped Newton iteration with the same constants, the same residual estimate and mesh
refinement, the same termination statuses. Three things differ, none of which changes an iterate beyond
floating-point rounding:

* the Newton matrix. scipy assembles it as a sparse matrix (collocation rows first, then all boundary
  rows) and factors it with SuperLU. When the first ``n_left`` boundary conditions depend on ``y(a)``
  only and the others on ``y(b)`` only (the Pontryagin problem: ``x(0) = x0``, then the transversality
  conditions at ``T``), moving the left rows to the top makes the matrix banded, with ``n_left + K - 1``
  sub- and ``2K - 1 - n_left`` super-diagonals for ``K`` unknowns per node; it is written straight into
  LAPACK's band storage and factored by ``dgbtrf`` (partial pivoting), 2 to 5 times faster here;
* the collocation residuals at the end of a Newton solve are the ones its last step computed (scipy
  computes them a second time from the same ``y``);
* the residual estimate evaluates ``fun`` once at both Lobatto points of every interval (scipy: twice), and
  the Newton matrix ``fun_jac`` once at the nodes and the midpoints together (scipy: once each).

Only ``fun(x, y)``, ``bc(ya, yb)`` and their exact Jacobians are supported (no unknown parameters, no
singular term). ``tests/test_pmp.py`` checks that it returns scipy's solution (mesh, iterations, status).

Several solves side by side: :func:`bvp_steps` is the solver as a generator that yields every evaluation of
``fun`` and ``fun_jac`` it needs, and :func:`run_batched` answers the pending evaluations of several solves
(e.g. the starts of one shard) by one call on their columns side by side. The Pontryagin rates are computed
column by column, so every solve gets the numbers it would get alone (tested bit for bit); what is shared is
numpy's per-call cost, which dominates at these sizes (Case 2's rates: about 70 microseconds for 50 columns,
140 for 800). The banded factorisation and solves stay per solve, and they get slower with more solves in
flight (profiled with eight: ``dgbtrs`` 54 to 150 microseconds; each Case 2 matrix is about 1 MB, beyond
this machine's 512 KB L2): of 1, 2, 4, 6, 8 and 16 side by side, six was the fastest here (``Solver.solve_many``'s
default).
"""

from __future__ import annotations

import itertools
import time

import numpy as np
from scipy.linalg import lapack

from games.pmp.bvp_parts import TERMINATION_MESSAGES, BVPResult, hermite_spline, refine_mesh


class _BandedJacobian:
    """Band-storage positions of the Newton matrix's blocks for ``m`` nodes of ``K`` unknowns."""

    def __init__(self, K: int, m: int, n_left: int):
        self.K, self.m, self.na = K, m, n_left
        self.kl, self.ku = n_left + K - 1, 2 * K - 1 - n_left
        self.ld = 2 * self.kl + self.ku + 1  # LAPACK's dgbtrf keeps kl extra rows for the fill-in
        self.N = K * m
        # the collocation blocks' positions for m nodes are the first (m - 1) K^2 of those for any larger mesh
        col0, col1, left, right = _band_pattern(K, n_left, m)
        self._col0, self._col1 = col0[:(m - 1) * K * K], col1[:(m - 1) * K * K]
        self._left, self._right = left, right + (m - 1) * K * self.ld

    def order(self, col_res: np.ndarray, bc_res: np.ndarray) -> np.ndarray:
        """The residual vector in this matrix's row order: left conditions, collocation, right conditions."""
        return np.concatenate((bc_res[:self.na], col_res.ravel(order="F"), bc_res[self.na:]))

    def factor(self, dphi_0, dphi_1, dbc_dya, dbc_dyb):
        """LU factors (``None`` if singular) of the matrix with these blocks (see ``construct_global_jac``)."""
        na = self.na
        if dbc_dyb[:na].any() or dbc_dya[na:].any():
            raise ValueError(f"the boundary conditions are not separated: the first {na} must depend on y(a) only, "
                             "the others on y(b) only")
        abT = np.zeros((self.N, self.ld))
        flat = abT.reshape(-1)
        flat[self._col0] = dphi_0.ravel()
        flat[self._col1] = dphi_1.ravel()
        flat[self._left] = dbc_dya[:na].ravel()
        flat[self._right] = dbc_dyb[na:].ravel()
        lu, piv, info = lapack.dgbtrf(abT.T, self.kl, self.ku, overwrite_ab=1)
        if info > 0:
            return None
        if info < 0:
            raise RuntimeError(f"dgbtrf: argument {-info} is invalid")
        return lu, piv

    def solve(self, factors, rhs: np.ndarray) -> np.ndarray:
        lu, piv = factors
        z, info = lapack.dgbtrs(lu, self.kl, self.ku, rhs, piv)
        return z


_PATTERNS: dict[tuple[int, int], tuple[int, tuple]] = {}


def _band_pattern(K: int, n_left: int, m: int):
    """Flat indices (into the C-ordered transpose ``[N, ld]`` of the band storage ``ab[kl + ku + row - col, col]``)
    of the collocation blocks of interval 0, 1, ... (d/d y_i, then d/d y_{i+1}; for at least ``m`` nodes), of the
    left conditions and of the right conditions on a 1-node mesh (add ``(m - 1) K ld`` for ``m`` nodes); built
    once for the largest mesh seen (meshes of every size share them; the arrays are only read)."""
    capacity, pattern = _PATTERNS.get((K, n_left), (0, None))
    if m > capacity:
        capacity = max(m, 2 * capacity, 64)
        kl, ku = n_left + K - 1, 2 * K - 1 - n_left
        ld = 2 * kl + ku + 1

        def flat(row, col):
            return (col * ld + kl + ku + row - col).ravel()

        r, c = np.arange(K)[:, None], np.arange(K)[None, :]
        i = np.arange(capacity - 1)[:, None, None]
        rows = n_left + i * K + r  # the collocation residuals of interval i, below the left conditions
        pattern = (flat(rows, i * K + c), flat(rows, (i + 1) * K + c), flat(np.arange(n_left)[:, None], c),
                   flat(n_left + np.arange(K - n_left)[:, None], c))
        _PATTERNS[(K, n_left)] = capacity, pattern
    return pattern


def _collocation_blocks(h, df_dy, df_dy_middle):
    """scipy's ``construct_global_jac`` blocks: d(residual of interval i)/d y_i and / d y_{i+1} (its formulas;
    the stacked products by ``matmul``, faster than its ``einsum`` at these sizes; the terms both blocks share
    computed once, each product's temporaries reused in place)."""
    K = df_dy.shape[0]
    df_dy = np.transpose(df_dy, (2, 0, 1))
    df_dy_middle = np.transpose(df_dy_middle, (2, 0, 1))
    h = h[:, None, None]
    h_6, h2_12 = h / 6, h**2 / 12
    middle_2 = 2 * df_dy_middle
    dphi_0 = np.empty((len(h), K, K))
    dphi_0[:] = -np.identity(K)
    term = df_dy[:-1] + middle_2
    term *= h_6
    dphi_0 -= term
    term = df_dy_middle @ df_dy[:-1]
    term *= h2_12
    dphi_0 -= term
    dphi_1 = np.empty((len(h), K, K))
    dphi_1[:] = np.identity(K)
    term = df_dy[1:] + middle_2
    term *= h_6
    dphi_1 -= term
    term = df_dy_middle @ df_dy[1:]
    term *= h2_12
    dphi_1 += term
    return dphi_0, dphi_1


def _collocation_fun(y, x, h, fun):
    """scipy's ``collocation_fun`` (its formulas) as evaluation requests: yields ``fun``'s two requests."""
    f = yield fun + (x, y)
    y_middle = (0.5 * (y[:, 1:] + y[:, :-1]) - 0.125 * h * (f[:, 1:] - f[:, :-1]))
    f_middle = yield fun + (x[:-1] + 0.5 * h, y_middle)
    col_res = y[:, 1:] - y[:, :-1] - h / 6 * (f[:, :-1] + f[:, 1:] + 4 * f_middle)
    return col_res, y_middle, f, f_middle


def _solve_newton(m, h, x, fun, bc, fun_jac, bc_jac, y, band, bvp_tol, bc_tol):
    """scipy's ``solve_newton`` (its constants and logic), with the banded factorisation; also returns the
    collocation quantities at the returned ``y``. ``fun`` and ``fun_jac`` are requests ``(key, function)``:
    every evaluation is yielded (see :func:`bvp_steps`)."""
    K = y.shape[0]
    tol_r = 2 / 3 * h * 5e-2 * bvp_tol
    max_njev, max_iter, sigma, tau, n_trial = 4, 8, 0.2, 0.5, 4
    x_middle = x[:-1] + 0.5 * h

    col_res, y_middle, f, f_middle = yield from _collocation_fun(y, x, h, fun)
    bc_res = bc(y[:, 0], y[:, -1])
    res = band.order(col_res, bc_res)
    njev, singular, recompute_jac = 0, False, True
    for _ in range(max_iter):
        if recompute_jac:
            # the nodes and the midpoints in one call (every column is computed on its own: the same numbers)
            df_dy = yield fun_jac + (np.concatenate((x, x_middle)), np.concatenate((y, y_middle), axis=1))
            dphi_0, dphi_1 = _collocation_blocks(h, df_dy[..., :m], df_dy[..., m:])
            dbc_dya, dbc_dyb = bc_jac(y[:, 0], y[:, -1])
            njev += 1
            LU = band.factor(dphi_0, dphi_1, dbc_dya, dbc_dyb)
            if LU is None:
                singular = True
                break
            step = band.solve(LU, res)
            cost = np.dot(step, step)
        y_step = step.reshape((K, m), order="F")
        alpha = 1
        for trial in range(n_trial + 1):
            y_new = y - alpha * y_step
            col_res, y_middle, f, f_middle = yield from _collocation_fun(y_new, x, h, fun)
            bc_res = bc(y_new[:, 0], y_new[:, -1])
            res = band.order(col_res, bc_res)
            step_new = band.solve(LU, res)
            cost_new = np.dot(step_new, step_new)
            if cost_new < (1 - 2 * alpha * sigma) * cost:
                break
            if trial < n_trial:
                alpha *= tau
        y = y_new
        if njev == max_njev:
            break
        if (np.abs(col_res) < tol_r * (1 + np.abs(f_middle))).all() and (np.abs(bc_res) < bc_tol).all():
            break
        if alpha == 1:
            step, cost, recompute_jac = step_new, cost_new, False
        else:
            recompute_jac = True
    return y, singular, (col_res, f, f_middle, bc_res)


def _rms_residuals(fun, sol, x, h, r_middle, f_middle):
    """scipy's ``estimate_rms_residuals`` (5-point Lobatto quadrature of the relative residuals), its two
    Lobatto points of every interval evaluated together (one request of ``fun`` and one call of the spline
    each for values and slopes instead of two: the same numbers, every column is computed on its own)."""
    x_middle = x[:-1] + 0.5 * h
    s = 0.5 * h * (3 / 7) ** 0.5
    k = len(x_middle)
    xs = np.concatenate((x_middle + s, x_middle - s))
    f = yield fun + (xs, sol(xs))
    r = sol(xs, 1) - f
    r /= 1 + np.abs(f)
    r = np.sum(r * r, axis=0)
    r_middle = r_middle / (1 + np.abs(f_middle))
    r_middle = np.sum(r_middle * r_middle, axis=0)
    return (0.5 * (32 / 45 * r_middle + 49 / 90 * (r[:k] + r[k:]))) ** 0.5


def run_batched(steps, width: int = 1, max_wait: int = 4) -> list:
    """Run :func:`bvp_steps` generators (any iterable of them), up to ``width`` at a time, answering their
    requests together: the pending requests of equal key (the same function, e.g. one game's Pontryagin
    rates for many starts) are evaluated by one call on their columns side by side, then split. The
    functions act column by column, so each solve sees the numbers it would alone; numpy's per-call cost
    (several microseconds an operation, on arrays of a few hundred columns) is paid once per group instead
    of once per solve. Each round answers the largest group and any group that has waited ``max_wait`` rounds.
    Returns the generators' results in order, each with its seconds: its own steps' time plus its share (by
    columns) of the grouped calls.
    """
    steps = iter(steps)
    results, seconds, pending, active = [], [], {}, {}

    def advance(i, value):
        t0 = time.perf_counter()
        try:
            pending[i] = active[i].send(value)
        except StopIteration as stop:
            results[i] = stop.value
            del active[i]
            pending.pop(i, None)
        seconds[i] += time.perf_counter() - t0

    def refill():
        while len(active) < width:
            gen = next(steps, None)
            if gen is None:
                return
            i = len(results)
            results.append(None)
            seconds.append(0.0)
            active[i] = gen
            advance(i, None)

    refill()
    waited: dict[int, int] = {}
    while pending:
        groups: dict = {}
        for i, request in pending.items():
            groups.setdefault(request[0], []).append(i)
        # the largest group, and any that waited max_wait rounds: the others wait, so that the solves' requests
        # line up (a waiting group grows as the solves answered meanwhile reach the same kind of request)
        largest = max(groups.values(), key=len)
        serve = [idx for idx in groups.values() if idx is largest or max(waited.get(i, 0) for i in idx) >= max_wait]
        served = {i for idx in serve for i in idx}
        for i in pending:
            waited[i] = 0 if i in served else waited.get(i, 0) + 1
        for idx in serve:
            requests = [pending[i] for i in idx]
            function = requests[0][1]
            t0 = time.perf_counter()
            if len(requests) == 1:
                values = [function(requests[0][2], requests[0][3])]
                columns = [1.0]
            else:
                ends = list(itertools.accumulate(len(r[2]) for r in requests))
                value = function(np.concatenate([r[2] for r in requests]),
                                 np.concatenate([r[3] for r in requests], axis=1))
                values = [value[..., a:b] for a, b in zip([0, *ends], ends)]
                columns = [(b - a) / ends[-1] for a, b in zip([0, *ends], ends)]
            spent = time.perf_counter() - t0
            for i, v, share in zip(idx, values, columns):
                seconds[i] += spent * share
                advance(i, v)
        refill()
    return list(zip(results, seconds))


def solve_bvp_separated(fun, bc, x, y, *, fun_jac, bc_jac, n_left: int, tol: float = 1e-3,
                        bc_tol: float | None = None, max_nodes: int = 1000) -> BVPResult:
    """``scipy.integrate.solve_bvp(fun, bc, x, y, fun_jac=..., bc_jac=..., tol=..., bc_tol=..., max_nodes=...)``
    for boundary conditions whose first ``n_left`` components depend on ``y(a)`` only and the rest on
    ``y(b)`` only (checked at every Jacobian); returns the same result object."""
    return run_batched([bvp_steps(fun, bc, x, y, fun_jac=fun_jac, bc_jac=bc_jac, n_left=n_left, tol=tol,
                                  bc_tol=bc_tol, max_nodes=max_nodes)])[0][0]


def bvp_steps(fun, bc, x, y, *, fun_jac, bc_jac, n_left: int, tol: float = 1e-3, bc_tol: float | None = None,
              max_nodes: int = 1000, batch_key=None):
    """:func:`solve_bvp_separated` as a generator, for :func:`run_batched`: every evaluation of ``fun`` and
    ``fun_jac`` is yielded as a request ``(key, function, t, y)`` and answered with its value (``bc`` and
    ``bc_jac`` are called directly); returns the ``BVPResult``. Requests of equal ``key`` may be answered
    together: ``batch_key`` names what ``fun`` computes (solves of equal ``batch_key`` must have the same
    ``fun`` and ``fun_jac``; None: this solve's own)."""
    key = id(fun) if batch_key is None else batch_key
    fun, fun_jac = ((key, "fun"), fun), ((key, "jac"), fun_jac)
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    K = y.shape[0]
    if not 0 <= n_left <= K:
        raise ValueError(f"n_left: {n_left} must be between 0 and {K}")
    if y.shape != (K, len(x)) or np.any(np.diff(x) <= 0):
        raise ValueError("x must be strictly increasing and y of shape (K, len(x))")
    bc_tol = tol if bc_tol is None else bc_tol
    h = np.diff(x)
    max_iteration, iteration, status = 10, 0, 0
    while True:
        m = x.shape[0]
        band = _BandedJacobian(K, m, n_left)  # views of _band_pattern's cached index arrays
        y, singular, (col_res, f, f_middle, bc_res) = yield from _solve_newton(m, h, x, fun, bc, fun_jac, bc_jac,
                                                                               y, band, tol, bc_tol)
        iteration += 1
        max_bc_res = np.max(abs(bc_res))
        r_middle = 1.5 * col_res / h
        sol = hermite_spline(y, f, x, h)
        rms_res = yield from _rms_residuals(fun, sol, x, h, r_middle, f_middle)
        if singular:
            status = 2
            break
        insert_1, = np.nonzero((rms_res > tol) & (rms_res < 100 * tol))
        insert_2, = np.nonzero(rms_res >= 100 * tol)
        nodes_added = insert_1.shape[0] + 2 * insert_2.shape[0]
        if m + nodes_added > max_nodes:
            status = 1
            break
        if nodes_added > 0:
            x = refine_mesh(x, insert_1, insert_2)
            h = np.diff(x)
            y = sol(x)
        elif max_bc_res <= bc_tol:
            status = 0
            break
        elif iteration >= max_iteration:
            status = 3
            break
    return BVPResult(sol=sol, p=None, x=x, y=y, yp=f, rms_residuals=rms_res, niter=iteration, status=status,
                     message=TERMINATION_MESSAGES[status], success=status == 0)
