"""Safety and accuracy metrics of a value model: collisions, avoidable collisions, value and control errors.

Shapes: ``N`` trajectories, ``T`` samples per trajectory, ``n`` state components; arrays are numpy.

* **Collision (sampled)**: a trajectory collides when any of its samples satisfies ``game.collides``
  (Case 1: ``(d1, d2)`` in the closed box ``[34.25, 38.75]^2`` by default, the reference's rule for every
  type configuration; Case 2: centre distance ``<= eta = 1.5 m``).
* **Collision (continuous)**: also counts a collision that happens *between* two samples, on the straight
  segment joining them: ``game.segment_collides`` (exact for Case 1, whose positions move linearly within a
  semi-implicit Euler step, and for Case 2, the segment of the relative position against the disc of radius
  ``eta``; by default ``substeps`` interpolated states). Reported separately.
* **Avoidable collision**: a closed-loop collision from a start whose ground-truth trajectory does not
  collide. Rates are over the *full* number of starts (the paper's denominators 600 / 500).
* **Separation**: ``game.separation``, the signed clearance to the collision set, ``<= 0`` exactly when
  ``game.collides``: Case 1 ``max(lo1 - d1, d1 - hi1, lo2 - d2, d2 - hi2)`` (the L-infinity distance outside
  the box, minus the penetration depth inside), Case 2 ``delta - eta``.
* **Value errors** ``|V_GT - V_hat|`` over both players and every sample of every ground-truth
  trajectory (mean = the paper's MAE; median alongside, the errors are heavy-tailed).
* **Control errors** ``|u_GT - u_hat|`` at the same states, ``u_hat`` = the Hamiltonian maximiser at the
  model's gradient; mean and *variance* (the paper's "mean +- x" printed the variance, ``ddof = 0``).
* Rates carry Wilson score 95% intervals.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass

import numpy as np
import torch


# --------------------------------------------------------------------------- rates
@functools.lru_cache(maxsize=4096)  # binomtest computes a p-value too (1-3 ms); tables ask for the same counts often
def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n`` (scipy's ``binomtest(k, n).proportion_ci``;
    ``(nan, nan)`` for ``n = 0``)."""
    if n <= 0:
        return math.nan, math.nan
    from scipy.stats import binomtest

    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


@dataclass(frozen=True)
class Rate:
    """``count`` events among ``n``; ``rate = count / n`` with its Wilson 95% interval ``[lo, hi]``."""

    count: int
    n: int
    rate: float
    lo: float
    hi: float

    @classmethod
    def of(cls, flags) -> Rate:
        flags = np.asarray(flags, dtype=bool)
        return cls.from_counts(int(flags.sum()), int(flags.size))

    @classmethod
    def from_counts(cls, count: int, n: int) -> Rate:
        lo, hi = wilson_interval(count, n)
        return cls(count, n, count / n if n else math.nan, lo, hi)

    def as_dict(self) -> dict:
        return asdict(self)

    def percent(self, digits: int = 2) -> str:
        """``"1.67% [0.91, 3.03]"``."""
        if not self.n:
            return "n/a"
        return f"{100 * self.rate:.{digits}f}% [{100 * self.lo:.{digits}f}, {100 * self.hi:.{digits}f}]"


# --------------------------------------------------------------------------- collision geometry
def separation(game, x) -> np.ndarray:
    """Signed clearance ``[...]`` of states ``x[..., n]``, ``<= 0`` iff colliding: ``game.separation``."""
    return np.asarray(game.separation(np.asarray(x, dtype=float)), dtype=float)


def collided_sampled(game, x) -> np.ndarray:
    """``[N]``: any sample of ``x[N, T, n]`` collides."""
    return np.asarray(game.collides(np.asarray(x, dtype=float))).any(axis=-1)


def collided_continuous(game, x, substeps: int = 32) -> np.ndarray:
    """``[N]``: some point of the piecewise-linear path through the samples of ``x[N, T, n]`` collides (the
    game's segment test, ``game.segment_collides``, between consecutive samples)."""
    x = np.asarray(x, dtype=float)
    hit = collided_sampled(game, x)
    if x.shape[1] < 2:
        return hit
    seg = np.asarray(game.segment_collides(x[:, :-1], x[:, 1:], substeps=substeps), dtype=bool)
    return hit | seg.any(axis=-1)


# --------------------------------------------------------------------------- safety summary
def safety(collided, gt_collided=None) -> dict:
    """Collision and avoidable-collision rates (full denominators) of closed-loop flags ``collided[N]``.

    ``gt_collided[N]`` marks starts whose ground-truth trajectory collides; without it the avoidable
    rate is undefined (``None``). Returns ``{"collision": Rate, "avoidable": Rate | None,
    "gt_collision": Rate | None, "avoidable_flags": bool[N] | None}``.
    """
    collided = np.asarray(collided, dtype=bool)
    out = {"collision": Rate.of(collided), "avoidable": None, "gt_collision": None, "avoidable_flags": None}
    if gt_collided is not None:
        gt = np.asarray(gt_collided, dtype=bool)
        if gt.shape != collided.shape:
            raise ValueError(f"gt_collided: shape {gt.shape} does not match the closed-loop flags {collided.shape}")
        avoidable = collided & ~gt
        out.update(avoidable=Rate.of(avoidable), gt_collision=Rate.of(gt), avoidable_flags=avoidable)
    return out


# --------------------------------------------------------------------------- ground-truth errors
def model_on_states(game, oracle, t, x, chunk: int = 4096) -> tuple[np.ndarray, list[np.ndarray]]:
    """The model's values ``[N, T, 2]`` and controls (two ``[N, T, m_i]``) at states ``x[N, T, n]``, times ``t[T]``."""
    x = np.array(x, dtype=float)  # a writable copy (pandas may hand out read-only views)
    N, T, n = x.shape
    flat = torch.as_tensor(x.reshape(N * T, n), dtype=torch.float64)
    tt = torch.as_tensor(np.tile(np.asarray(t, dtype=float), N), dtype=torch.float64)
    values, controls = [], [[], []]
    for i in range(0, N * T, chunk):
        v, p = oracle(tt[i:i + chunk], flat[i:i + chunk])
        values.append(v.detach().cpu().numpy())
        for k, u in enumerate(game.controls(p)):
            controls[k].append(u.detach().cpu().numpy())
    value = np.concatenate(values).reshape(N, T, 2)
    return value, [np.concatenate(c).reshape(N, T, -1) for c in controls]


def ground_truth_errors(game, oracle, gt: dict) -> dict:
    """Value and control errors of a model on ground-truth trajectories.

    ``gt`` is :func:`games.pmp.dataset.trajectories` output (``t[T]``, ``x[N, T, n]``, ``value[N, T, 2]``,
    ``controls``). Returns overall statistics and per-trajectory ``[N]`` arrays::

        value_mae, value_median_ae, value_max_ae, control_mae, control_abs_error_variance,
        control_median_ae, control_mae_by_name {name: mae},
        per_trajectory: {value_mae[N], value_t0_abs_error[N], control_mae[N]}
    """
    value, controls = model_on_states(game, oracle, gt["t"], gt["x"])
    v_err = np.abs(np.asarray(gt["value"]) - value)  # [N, T, 2]
    u_err = np.concatenate([np.abs(np.asarray(g) - u) for g, u in zip(gt["controls"], controls)], axis=-1)
    names = [c for names in game.control_names for c in names]
    return {
        "value_mae": float(v_err.mean()),
        "value_median_ae": float(np.median(v_err)),
        "value_max_ae": float(v_err.max()),
        "control_mae": float(u_err.mean()),
        "control_abs_error_variance": float(u_err.var()),
        "control_median_ae": float(np.median(u_err)),
        "control_mae_by_name": {name: float(u_err[..., k].mean()) for k, name in enumerate(names)},
        "per_trajectory": {
            "value_mae": v_err.mean(axis=(1, 2)),
            "value_t0_abs_error": v_err[:, 0].mean(axis=-1),
            "control_mae": u_err.mean(axis=(1, 2)),
        },
    }


def count_key(prefix: str) -> str:
    """Metric name of a rate's count: ``collision`` -> ``collisions``, ``collision_continuous`` ->
    ``collisions_continuous``, ``avoidable_collision`` -> ``avoidable_collisions``."""
    return prefix.replace("collision", "collisions", 1)
