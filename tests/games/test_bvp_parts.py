"""The pieces of scipy's solve_bvp kept in games/pmp/bvp_parts.py, against scipy's public equivalents."""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from games.pmp.bvp_parts import hermite_spline, refine_mesh


def test_the_spline_is_scipys_cubic_hermite_spline_and_takes_what_a_diverging_iterate_holds():
    rng = np.random.default_rng(0)
    x = np.sort(rng.uniform(0.0, 4.0, 40))
    y, yp = rng.normal(size=(3, 40)), rng.normal(size=(3, 40))
    ours, scipys = hermite_spline(y, yp, x, np.diff(x)), CubicHermiteSpline(x, y, yp, axis=1)
    np.testing.assert_array_equal(ours.c, scipys.c)
    grid = np.linspace(-0.5, 4.5, 301)  # extrapolating at both ends
    for nu in (0, 1):
        np.testing.assert_array_equal(ours(grid, nu), scipys(grid, nu))
    np.testing.assert_allclose(ours(x), y, rtol=1e-14, atol=1e-14)  # the last node: its interval's far end
    y[1, 5] = np.nan  # scipy's CubicHermiteSpline refuses this; solve_bvp's spline (and ours) carries it
    inside = 0.5 * (x[4:6] + x[5:7])  # the two intervals that end and start at that node
    assert np.isnan(hermite_spline(y, yp, x, np.diff(x))(inside)[1]).all()


def test_the_mesh_gains_a_midpoint_or_two_thirds_per_marked_interval():
    x = np.array([0.0, 1.0, 4.0, 5.0])
    np.testing.assert_array_equal(refine_mesh(x, np.array([0]), np.array([1])), [0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0])
    np.testing.assert_array_equal(refine_mesh(x, np.array([], dtype=int), np.array([], dtype=int)), x)
