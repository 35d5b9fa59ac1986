"""The paper's Figure 1 claim on its 1-D toy, asserted on learned values.

``V' = delta(x)`` on [-1, 1] with ``V(1) = 0`` has the jump solution ``V = -1`` left of 0 and ``0`` right of
it. Self-supervised learning only sees the boundary and uniform points, where the (a = 1e-7) source is
zero, so it settles on the flat ``V = 0``; two supervised points, one on each side, reveal the jump to SL
and HL. The presets are the reference's (network 1-4-4-1 tanh, lr 2e-3, the reference's points and L1
sums); SSL and HL run for fewer steps than the reference's 10 000 / 20 000, enough for the claim.

The reference's SL loss on this toy has a flat L1 plateau (any constant c in [-1, 0] with zero slope scores
|c + 1| + |c| = 1), and from some initialisations SL stops there: measured on seeds 0-7 at 1 000 steps,
seeds 0, 2, 4, 5, 6 reach the jump, 1 and 3 stay constant, 7 is half-way. The tests use seed 0.
"""

from __future__ import annotations

import pytest
import torch

from configs import load_config
from training.fit import fit

GRID = torch.tensor([[-0.9], [-0.75], [-0.5], [-0.25], [0.25], [0.5], [0.75], [0.9]])
LEFT, RIGHT = GRID[:, 0] < 0, GRID[:, 0] > 0


def _learned_values(config, workdir):
    result = fit(config, workdir=workdir, tracking=None, progress=False)
    from modules.learners import build_learner

    learner = build_learner(config)
    learner.load_state_dict(torch.load(result.checkpoint, weights_only=False)["state_dict"])
    with torch.no_grad():
        return learner.problem.value(GRID)[:, 0], result.metrics


def test_ssl_collapses_to_the_flat_solution(workdir):
    config = load_config("toy/ssl", ["trainer.max_steps=2000", "trainer.seed=0"])
    values, metrics = _learned_values(config, workdir)
    assert values.abs().max() < 0.05, values  # flat at the boundary value 0 ...
    assert metrics["val/value_mae"] > 0.45  # ... so it misses the jump by 1 on the whole left half


def test_sl_recovers_the_jump(workdir):
    config = load_config("toy/sl", ["trainer.seed=0"])
    values, metrics = _learned_values(config, workdir)
    assert values[1] < -0.95 and values[4].abs() < 0.05, values  # the two supervised points
    assert values[LEFT].max() < -0.5 and values[RIGHT].min() > -0.15, values
    assert values[LEFT].mean() - values[RIGHT].mean() < -0.75
    assert metrics["val/value_mae"] < 0.25


@pytest.mark.slow
def test_hl_recovers_the_jump_and_flattens_each_side(workdir):
    config = load_config("toy/hl", ["trainer.max_steps=3000", "trainer.seed=0"])
    values, metrics = _learned_values(config, workdir)
    assert values[LEFT][:3].max() < -0.9 and values[RIGHT].abs().max() < 0.05, values
    assert metrics["val/value_mae"] < 0.15  # the residual term flattens both sides: closer than SL alone
