"""The small pieces of ``scipy.integrate.solve_bvp`` that :mod:`games.pmp.collocation` needs besides its own
Newton solve: the solution spline, the mesh refinement, the result object and the termination messages.

SciPy keeps these in a private module (``scipy.integrate._bvp``), which may change or move in any release, so
they live here instead. They follow SciPy's ``solve_bvp`` (BSD-3-Clause licence, Copyright (c) the SciPy
Developers), written afresh, but with the same floating-point operations in the same order: the banded solver
must keep reproducing scipy's mesh, iterations and statuses, and the recorded ground truth bit for bit
(``tests/games/test_pmp.py``).
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import PPoly
from scipy.optimize import OptimizeResult

#: what ``solve_bvp`` says for each status, word for word: games/pmp/solve.py runs scipy's ``solve_bvp`` for some
#: strategies and the banded solver for others, and a dataset records their messages as its failures' reasons
TERMINATION_MESSAGES = {
    0: "The algorithm converged to the desired accuracy.",
    1: "The maximum number of mesh nodes is exceeded.",
    2: "A singular Jacobian encountered when solving the collocation system.",
    3: "The solver was unable to satisfy boundary conditions tolerance on iteration 10.",
}


class BVPResult(OptimizeResult):
    """A boundary-value solve's result, with the fields of ``solve_bvp``'s: ``sol``, ``p``, ``x``, ``y``,
    ``yp``, ``rms_residuals``, ``niter``, ``status``, ``message``, ``success``."""


def hermite_spline(y: np.ndarray, yp: np.ndarray, x: np.ndarray, h: np.ndarray) -> PPoly:
    """The piecewise cubic through the values ``y[K, m]`` with the slopes ``yp[K, m]`` at the nodes ``x[m]``
    (``h``: the interval widths), as a ``PPoly`` that extrapolates; each component is one row.

    On the interval from ``x_i``, with ``s = x - x_i``: ``y_i + yp_i s + a s^2 + b s^3``, where the secant is
    ``(y_{i+1} - y_i) / h`` and ``e = (yp_i + yp_{i+1} - 2 secant) / h`` measures how far the end slopes stray
    from it: ``b = e / h`` and ``a = (secant - yp_i) / h - e``. (scipy's ``CubicHermiteSpline`` computes the
    same, but refuses non-finite values, which a diverging Newton iterate may hold.)"""
    start, end = y[:, :-1], y[:, 1:]
    slope_start, slope_end = yp[:, :-1], yp[:, 1:]
    secant = (end - start) / h
    stray = (slope_start + slope_end - 2 * secant) / h
    coefficients = np.stack((stray / h, (secant - slope_start) / h - stray, slope_start, start), axis=1)
    return PPoly(coefficients, x, extrapolate=True, axis=1)  # [K, 4 powers (highest first), m - 1 intervals]


def refine_mesh(x: np.ndarray, halve: np.ndarray, third: np.ndarray) -> np.ndarray:
    """The nodes ``x`` with one more at the middle of each interval numbered in ``halve`` and two more, at its
    thirds, in each interval numbered in ``third`` (no interval in both); sorted."""
    left, right = x[halve], x[halve + 1]
    left3, right3 = x[third], x[third + 1]
    return np.sort(np.concatenate((x, 0.5 * (left + right), (2 * left3 + right3) / 3, (left3 + 2 * right3) / 3)))
