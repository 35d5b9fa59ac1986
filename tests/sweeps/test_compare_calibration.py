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


def test_contention_is_decided_on_one_thread_only():
    from sweeps.compare import CONTENDED_UTILISATION, contended

    assert contended(CONTENDED_UTILISATION - 0.01, threads=1)
    assert not contended(CONTENDED_UTILISATION, threads=1) and not contended(0.98, threads=1)
    assert not contended(0.3, threads=2)  # several threads rarely keep every core busy: no verdict
    assert not contended(None, threads=1)  # nothing was timed


def test_the_step_timer_sees_steps_that_wait_instead_of_computing():
    """A step that sleeps (as a process waiting for its core does) spends wall-clock without CPU; one that
    computes spends both."""
    import time
    from types import SimpleNamespace

    from sweeps.pruning import StepTimer

    def timed(step_work):
        timer = StepTimer(warmup=1)
        for step in range(1, 5):
            if step > 1:
                step_work()
            timer.on_train_batch_end(SimpleNamespace(global_step=step), None, None, None, 0)
        return timer

    waiting = timed(lambda: time.sleep(0.05))
    assert waiting.seconds_per_step == pytest.approx(0.05, rel=0.5) and waiting.utilisation < 0.2

    def compute():
        end = time.process_time() + 0.03
        while time.process_time() < end:
            pass

    computing = timed(compute)
    assert computing.cpu_seconds_per_step == pytest.approx(0.03, rel=0.2)
    assert computing.cpu_seconds_per_step <= computing.seconds_per_step * computing.threads * 1.05


def test_a_calibration_that_shares_its_core_is_measured_again_and_flagged(tmp_path):
    """A real process burning the same core as the calibration (both pinned to it): the measurement sees about
    half a core, is taken CALIBRATION_TRIES times, and the result says it stayed contended."""
    import os
    import subprocess
    import sys

    from sweeps.compare import CALIBRATION_TRIES, CONTENDED_UTILISATION, measure_step_rate

    config = load_config("toy/ssl", ["trainer.cpu_threads=1", "trainer.max_steps=400"])
    core = min(os.sched_getaffinity(0))
    mine = os.sched_getaffinity(0)
    burner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        os.sched_setaffinity(burner.pid, {core})
        os.sched_setaffinity(0, {core})
        rate = measure_step_rate(config, tmp_path)
    finally:
        os.sched_setaffinity(0, mine)
        burner.kill()
        burner.wait()
    assert rate.utilisation < CONTENDED_UTILISATION and rate.contended
    assert rate.tries == CALIBRATION_TRIES  # one phase, every try contended
    assert rate.seconds_per_step > 0 and rate.measuring_seconds > 0 and rate.load_average >= 0
