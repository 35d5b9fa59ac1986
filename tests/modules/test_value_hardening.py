"""Value hardening's one difference from SSL, checked at fixed weights: the HJI term's penalty shape."""

from __future__ import annotations

import numpy as np
import torch

from modules.learners import build_learner


def test_the_value_hardening_hji_term_changes_with_gamma_at_fixed_weights():
    """A regression that dropped gamma from VH's HJI term would make VH silently equal SSL: at one set of weights
    and one batch, the term differs across the hardening levels, and at the last level equals SSL's (gamma 5)."""
    from configs import load_config

    config = load_config("intersection/vh-reference", [
        "trainer.max_steps=20", "data.collocation_points=512", "data.terminal_points=8",
        "data.time_window={start_step: 0, growth_steps: 1}",
        "method.hardening_gamma={kind: linear, start: 0.5, end: 5, n_values: 4, steps_per_value: 5}"])
    learner = build_learner(config)
    game = learner.problem.game
    rng = np.random.default_rng(4)
    box = game.domain("hj")
    x = rng.uniform(box.lower, box.upper, size=(512, 4))
    x[:, 0], x[:, 2] = rng.uniform(30, 42, 512), rng.uniform(30, 42, 512)  # where the penalty is felt
    points = {"time_to_go": torch.tensor(rng.uniform(0.1, 3.0, 512), dtype=torch.float32),
              "x": torch.tensor(x, dtype=torch.float32)}
    hji = {step: float(learner.loss_terms({"collocation": points}, step)["loss_hji"].detach())
           for step in (1, 5, 10, 15)}
    gammas = [learner.hardening_gamma(step) for step in (1, 5, 10, 15)]
    assert gammas == [0.5, 2.0, 3.5, 5.0]
    assert len({round(v, 3) for v in hji.values()}) == 4, hji  # every level its own residual
    ssl = build_learner(load_config("intersection/ssl-reference", [
        "trainer.max_steps=20", "data.collocation_points=512", "data.terminal_points=8",
        "data.time_window={start_step: 0, growth_steps: 1}"]))
    ssl.load_state_dict(learner.state_dict())
    ssl_hji = float(ssl.loss_terms({"collocation": points}, 15)["loss_hji"].detach())
    assert abs(ssl_hji - hji[15]) < 1e-4 * abs(ssl_hji)
