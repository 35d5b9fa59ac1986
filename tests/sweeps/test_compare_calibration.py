"""A comparison's step rate is timed phase by phase (``sweeps.compare.phase_variants``): a method whose phases cost
differently is timed in each, weighted by the phase's share, so that a seconds budget buys the steps it pays
for. PR's terminal pre-training draws no rollouts and is many times cheaper than its rollout steps: timed on
its first steps alone, a 450 s cell was planned at 294 546 steps and cut by its wall-clock cap at 31 328."""

from __future__ import annotations

import pytest

from configs import load_config
from datamodules import build_datamodule
from modules.learners import build_learner
from sweeps.compare import phase_variants


def test_pr_with_pre_training_is_timed_in_each_phase_at_its_share():
    config = load_config("intersection/pr-pno-fast")
    (pretraining, share), (rollouts, rest) = phase_variants(config)
    assert share == pytest.approx(1000 / 12000) and rest == pytest.approx(11000 / 12000)
    last = pretraining.trainer.max_steps - 1
    learner = build_learner(pretraining)
    assert all(learner.batch_keys(step) == ("collocation",) for step in (0, 40, last - 1))  # no rollouts
    assert pretraining.data.time_window.value_at(last) == 0  # every collocation point at t = T, as in the phase
    learner = build_learner(rollouts)
    assert learner.batch_keys(0) == ("starts", "collocation")
    assert rollouts.data.time_window.value_at(1) == 1  # the HJI residual from the first timed step
    build_datamodule(rollouts)  # a probe that builds


def test_hl_is_timed_in_its_two_phases_and_a_method_without_phases_once():
    config = load_config("intersection/hl-fast")
    (supervised, share), (hybrid, rest) = phase_variants(config)
    assert (share, rest) == (0.75, 0.25)
    assert build_learner(supervised).batch_keys(40) == ("supervised",)
    assert build_learner(hybrid).batch_keys(0) == ("supervised", "collocation")
    [(probe, weight)] = phase_variants(load_config("intersection/pr-fast"))
    assert weight == 1.0 and build_learner(probe).batch_keys(0) == ("starts",)
