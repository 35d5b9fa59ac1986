"""The tuned presets (``intersection/*-450s``) are exactly their time-to-quality study's best trial, and each such
study tries its base preset first (no training: the configs are compared)."""

from __future__ import annotations

import pytest

from configs.loader import load_config
from configs.sweep_spec import load_spec
from sweeps.space import trial_config

#: hl-time-to-quality's best trial (2026-12-24, docs/results/hl-time-to-quality): hl-450s before hl-450s-neighbours
HL_TIME_TO_QUALITY_BEST = {
    "preset": "intersection/hl-fast", "hybrid.supervised_share": 0.5, "data.time_window.growth_steps": 15000,
    "data.supervised_batch": 256, "data.collocation_points": 256, "optimiser.learning_rate.start": 3.0e-4,
    "network.width": 64, "network.depth": 5, "network.activation": "gelu"}


#: hl-450s-neighbours' best trial (trial 1, 2026-12-25, docs/results/hl-450s-neighbours): hl-450s before
#: hl-450s-rate-and-batches
HL_450S_NEIGHBOURS_BEST = {
    "optimiser.learning_rate.start": 6.0e-4, "hybrid.supervised_share": 0.5, "data.supervised_batch": 256,
    "data.collocation_points": 256, "data.time_window.growth_steps": 15000}


#: hl-450s-rate-and-batches' best trial (trial 3, 2026-12-25, docs/results/hl-450s-rate-and-batches): what
#: hl-450s holds now
HL_450S_RATE_AND_BATCHES_BEST = {
    "optimiser.learning_rate.start": 1.2e-3, "data.supervised_batch": 128, "data.collocation_points": 128}


def test_the_tuned_hl_preset_is_its_third_studys_best_configuration_exactly():
    spec = load_spec("hl-450s-rate-and-batches")
    best, preset = trial_config(spec, HL_450S_RATE_AND_BATCHES_BEST, None), load_config("intersection/hl-450s")
    assert preset.model_copy(update={"name": best.name, "description": best.description}) == best
    assert spec.first_trials[3] == HL_450S_RATE_AND_BATCHES_BEST
    assert best != trial_config(spec, spec.first_trials[0], None)  # it moved from the study's starting point


def test_the_second_hl_study_starts_from_the_first_studys_best():
    """hl-450s-neighbours' trial 0 is hl-time-to-quality's best trial exactly (hl-450s before the second study),
    so the second study measured its neighbours against the configuration they move from."""
    first = trial_config(load_spec("hl-time-to-quality"), HL_TIME_TO_QUALITY_BEST, None)
    spec = load_spec("hl-450s-neighbours")
    start = trial_config(spec, spec.first_trials[0], None)
    assert start.model_copy(update={"name": first.name, "description": first.description}) == first
    assert start != load_config(spec.base, types=spec.types)  # the base moved on: trial 0 is not hl-450s now


def test_the_third_hl_study_starts_from_the_second_studys_best():
    """hl-450s-rate-and-batches' trial 0 is hl-450s-neighbours' best trial exactly, so its grid is measured
    against the configuration it moves from, in the same run."""
    second = load_spec("hl-450s-neighbours")
    before = trial_config(second, HL_450S_NEIGHBOURS_BEST, None)
    spec = load_spec("hl-450s-rate-and-batches")
    start = trial_config(spec, spec.first_trials[0], None)
    assert start.model_copy(update={"name": before.name, "description": before.description}) == before
    grid = {(t["optimiser.learning_rate.start"], t["data.supervised_batch"], t["data.collocation_points"])
            for t in spec.first_trials}
    assert grid == {(lr, b, b) for lr in (6.0e-4, 1.2e-3) for b in (256, 128)} and spec.trials == 4


VH_TIME_TO_QUALITY_BEST = {  # trial 3 of vh-time-to-quality (docs/results/vh-time-to-quality)
    "hardening.levels": 27, "hardening.gamma_start": 0.291237795482143, "hardening.gamma_end": 4.2814412006676505,
    "hardening.spacing": "linear", "data.collocation_points": 512, "data.time_window.growth_steps": 760,
    "optimiser.learning_rate.start": 3.0e-3, "network.width": 128, "network.activation": "gelu"}


def test_the_tuned_vh_preset_is_its_studys_best_configuration_exactly():
    spec = load_spec("vh-time-to-quality")
    best, preset = trial_config(spec, VH_TIME_TO_QUALITY_BEST, None), load_config("intersection/vh-450s")
    assert preset.model_copy(update={"name": best.name, "description": best.description}) == best
    assert preset.method.hardening_gamma.end_step == preset.trainer.max_steps  # the last level ends with the run


SL_TIME_TO_QUALITY_BEST = {  # trial 3 of sl-time-to-quality (docs/results/sl-time-to-quality)
    "data.supervised_batch": 512, "optimiser.learning_rate.start": 1.0e-3, "network.width": 128, "network.depth": 4,
    "network.activation": "gelu"}


def test_the_tuned_sl_preset_is_its_studys_best_configuration_exactly():
    spec = load_spec("sl-time-to-quality")
    best, preset = trial_config(spec, SL_TIME_TO_QUALITY_BEST, None), load_config("intersection/sl-450s")
    assert preset.model_copy(update={"name": best.name, "description": best.description}) == best


PR_TIME_TO_QUALITY_BEST = {  # trial 3 of pr-time-to-quality (docs/results/pr-time-to-quality)
    "data.collocation_points": 256, "method.rollout_starts": 32}


def test_the_tuned_pr_preset_is_its_studys_best_configuration_exactly():
    spec = load_spec("pr-time-to-quality")
    best, preset = trial_config(spec, PR_TIME_TO_QUALITY_BEST, None), load_config("intersection/pr-450s")
    assert preset.model_copy(update={"name": best.name, "description": best.description}) == best
    assert best != load_config(spec.base, types=spec.types)  # it is not the base preset under another name


@pytest.mark.parametrize("name", ["hl-time-to-quality", "vh-time-to-quality", "sl-time-to-quality",
                                  "pr-time-to-quality"])
def test_a_time_to_quality_study_tries_its_base_preset_first(name):
    """Its first trial is the preset it tunes, exactly: what the study's best must beat."""
    spec = load_spec(name)
    assert trial_config(spec, spec.first_trials[0], None) == load_config(spec.base, types=spec.types)
