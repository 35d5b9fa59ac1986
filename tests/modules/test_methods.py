"""Every method trains on Case 1 and Case 2 (real tiny ground truth), and each uses the terms its file
says, when it says."""

from __future__ import annotations

import pytest
import pytorch_lightning as pl
import torch

from datamodules import build_datamodule
from modules.learners import build_learner
from training.fit import fit

CASES = {"intersection": "intersection_data", "narrow_road": "narrow_road_data"}


@pytest.mark.parametrize("method", ["sl", "ssl", "hl", "vh"])
@pytest.mark.parametrize("game", ["intersection", "narrow_road"])
def test_every_method_runs_a_few_steps_on_cpu(game, method, quick_config, workdir, request):
    data = request.getfixturevalue(CASES[game])
    extra = {"hl": ["method.supervised_steps=2", "data.time_window={start_step: 2, growth_steps: 2}"],
             "ssl": ["data.time_window={start_step: 1, growth_steps: 2}"],
             "vh": ["data.time_window={start_step: 1, growth_steps: 2}",
                    "method.hardening_gamma={kind: linear, start: 0.5, end: 5, n_values: 3, steps_per_value: 2}"]}
    config = quick_config(f"{game}/{method}-reference", data, extra=extra.get(method, []) + ["trainer.max_steps=6"])
    pl.seed_everything(config.trainer.seed, verbose=False)  # fit() seeds the same way: its starting weights
    before = {k: v.clone() for k, v in build_learner(config).state_dict().items()}
    result = fit(config, workdir=workdir, tracking=None, progress=False)
    assert result.steps == 6
    after = torch.load(result.checkpoint, weights_only=False)["state_dict"]
    assert any(not torch.equal(before[k], after[k]) for k in before)  # it learned something
    assert all(torch.isfinite(v).all() for v in after.values())
    assert set(result.metrics) >= {"val/value_mae", "val/costate_mae", "val/hji_residual_mean_abs"}
    assert all(torch.isfinite(torch.tensor(v)) for v in result.metrics.values())
    assert result.value_model is not None and result.value_model.exists()


def _terms(config, step):
    """Names of the terms a learner forms at ``step`` from the datamodule's batch of that step."""
    learner, datamodule = build_learner(config), build_datamodule(config)
    batch = datamodule.training_batch(learner.batch_keys(step), step, datamodule.generator("cpu"), torch.device("cpu"))
    return set(batch), set(learner.loss_terms(batch, step))


def test_methods_use_their_terms_when_their_files_say(quick_config, intersection_data):
    hl = quick_config("intersection/hl-reference", intersection_data)
    assert _terms(hl, 99_999) == ({"supervised"}, {"loss_value", "loss_costate"})
    assert _terms(hl, 100_000) == ({"supervised", "collocation"},
                                   {"loss_value", "loss_costate", "loss_boundary", "loss_hji"})
    ssl = quick_config("intersection/ssl-reference", intersection_data)
    assert _terms(ssl, 9_999) == ({"collocation"}, {"loss_boundary"})  # pre-training: boundary only
    assert _terms(ssl, 10_000) == ({"collocation"}, {"loss_boundary"})  # first curriculum step: window 0
    assert _terms(ssl, 10_001) == ({"collocation"}, {"loss_boundary", "loss_hji"})
    sl = quick_config("intersection/sl-reference", intersection_data)
    assert _terms(sl, 0) == ({"supervised"}, {"loss_value", "loss_costate"})
    vh = build_learner(quick_config("intersection/vh-reference", intersection_data))
    assert vh.hardening_gamma(0) == 0.001 and vh.hardening_gamma(269_999) == 5.0


def test_hybrid_loss_is_the_reference_sum_over_normalisers(quick_config, intersection_data):
    config = quick_config("intersection/hl-reference", intersection_data)
    learner, datamodule = build_learner(config), build_datamodule(config)
    step = 150_000
    batch = datamodule.training_batch(learner.batch_keys(step), step, datamodule.generator("cpu"), torch.device("cpu"))
    terms = learner.loss_terms(batch, step)
    expected = (terms["loss_value"] / 40 + terms["loss_costate"] / 120 + terms["loss_boundary"] / 15
                + terms["loss_hji"] / 200)
    total = learner.total_loss(terms, step)
    assert torch.allclose(total, expected)
    collocation = batch["collocation"]
    assert collocation["time_to_go"].max() <= 1.5 and (collocation["time_to_go"] == 0).sum() == 16  # window k/K
