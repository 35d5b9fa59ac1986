"""Residual-adaptive collocation (``data.adaptive``): where the pool's points land, the window, share 0,
refused configs, the refresh rule and exact resume with the pool in the checkpoint."""

from __future__ import annotations

import math

import pytest
import pytorch_lightning as pl
import torch

from configs import load_config
from datamodules import build_datamodule
from modules.learners import build_learner
from training.fit import fit

CPU = torch.device("cpu")
ADAPTIVE = "data.adaptive={share: 0.5, pool_points: 20000, refresh_steps: 100, power: 1.0}"


def _built(config):
    pl.seed_everything(config.trainer.seed, verbose=False)
    return build_learner(config), build_datamodule(config)


def _collocation(learner, datamodule, step):
    generator = datamodule.generator(CPU)
    batch = datamodule.training_batch(learner.batch_keys(step), step, generator, CPU,
                                      scorer=learner.collocation_scores)
    return batch["collocation"]


def test_the_pool_share_lands_where_the_toy_residual_is_large():
    """A toy network with a zero output layer has V' = 0, so its residual is exactly -delta_a(x): drawn in
    proportion to |r|, the pool's points fall in |x| < c with probability atan(c/a) / atan(1/a) (0.77 for
    a = 0.02, c = 0.05), the uniform ones with probability c (0.05)."""
    a, c = 0.02, 0.05
    config = load_config("toy/ssl", [f"game.params.a={a}", "data.collocation_points=8001", "data.terminal_points=1",
                                     "data.adaptive={share: 0.5, pool_points: 20000}"])
    learner, datamodule = _built(config)
    with torch.no_grad():
        last = learner.problem.network.layers[-1]
        last.weight.zero_()
    x = _collocation(learner, datamodule, 5)["x"][:, 0]
    uniform, pooled, terminal = x[:4000], x[4000:8000], x[8000:]
    assert (terminal == 1.0).all() and (pooled.abs() <= 1).all()
    near = lambda points: (points.abs() < c).float().mean().item()  # noqa: E731
    expected = math.atan(c / a) / math.atan(1 / a)
    assert near(pooled) == pytest.approx(expected, abs=0.04)
    assert near(uniform) == pytest.approx(c, abs=0.015)

    squared = config.model_copy(update={"data": config.data.model_copy(update={
        "adaptive": config.data.adaptive.model_copy(update={"power": 2.0})})})
    learner2, datamodule2 = _built(squared)
    learner2.load_state_dict(learner.state_dict())
    # with r^2 the share in |x| < c is the Cauchy kernel squared's: sharper than with r
    assert near(_collocation(learner2, datamodule2, 5)["x"][4000:8000, 0]) > expected + 0.1


def test_the_pool_share_lands_in_the_collision_zone_of_an_untrained_case1_network(quick_config):
    """An untrained Case-1 network's residual is dominated by the collision penalty b sigma sigma (1e4): the
    pool's points fall inside the collision box far more often than the uniform ones (0.25% of X_HJ)."""
    config = quick_config("intersection/ssl-reference", collocation=4096, terminal=96, extra=[ADAPTIVE])
    learner, datamodule = _built(config)
    points = _collocation(learner, datamodule, 200_000)
    n_pool = math.floor(0.5 * (4096 - 96))
    x, n_uniform = points["x"], 4096 - 96 - n_pool

    def in_box(rows):
        d1, d2 = rows[:, 0], rows[:, 2]
        return ((d1 >= 34.25) & (d1 <= 38.75) & (d2 >= 34.25) & (d2 <= 38.75)).float().mean().item()

    assert in_box(x[:n_uniform]) < 0.01
    assert in_box(x[n_uniform:n_uniform + n_pool]) > 0.3
    scores = learner.collocation_scores(points, 200_000)
    assert scores[n_uniform:n_uniform + n_pool].mean() > 20 * scores[:n_uniform].mean()
    assert (points["time_to_go"][-96:] == 0).all() and (points["time_to_go"][:-96] > 0).all()


def test_no_point_lies_beyond_the_time_window_and_the_terminal_rows_stay(quick_config):
    config = quick_config("intersection/ssl-reference", extra=[
        "data.time_window={start_step: 10, growth_steps: 400}", "trainer.max_steps=1000",
        "data.adaptive={share: 0.75, pool_points: 4000, refresh_steps: 50}"])
    learner, datamodule = _built(config)
    pool_rows, first_drawn = math.floor(0.75 * (256 - 16)), {}
    for step in (10, 11, 12, 49, 50, 51, 99, 250, 409, 410, 999):
        window = config.data.time_window.value_at(step)
        points = _collocation(learner, datamodule, step)
        tau = points["time_to_go"]
        assert tau.shape == (256,) and (tau[-16:] == 0).all()
        assert (tau <= window * 3.0).all(), step
        if window > 0:
            pooled = tau[256 - 16 - pool_rows:256 - 16]
            assert (pooled > 0).all()
            # built at the first step of the block that drew from it, in that step's (smaller or equal) window
            assert datamodule.pool.built_at == first_drawn.setdefault(step // 50, step)
            assert pooled.max() <= config.data.time_window.value_at(datamodule.pool.built_at) * 3.0
        lower, upper = datamodule.lower, datamodule.upper
        assert (points["x"] >= lower).all() and (points["x"] <= upper).all()
    assert datamodule.pool.built_at == 999 and first_drawn == {0: 11, 1: 50, 5: 250, 8: 409, 19: 999}


@pytest.mark.parametrize("preset, extra", [
    ("intersection/ssl-reference", ["data.time_window={start_step: 2, growth_steps: 5}", "trainer.max_steps=30"]),
    ("intersection/hl-reference", ["method.supervised_steps=4", "data.time_window={start_step: 4, growth_steps: 5}",
                                   "trainer.max_steps=30", "data.supervised_batch=64"]),
])
def test_share_zero_draws_exactly_the_uniform_batches(preset, extra, quick_config, intersection_data):
    uniform = quick_config(preset, intersection_data, extra=extra)
    zero = quick_config(preset, intersection_data, extra=[*extra, "data.adaptive={share: 0.0, refresh_steps: 3}"])
    (learner, plain), (_, adaptive) = _built(uniform), _built(zero)
    for step in range(30):
        keys = learner.batch_keys(step)
        a = plain.training_batch(keys, step, plain.generator(CPU), CPU)
        b = adaptive.training_batch(keys, step, adaptive.generator(CPU), CPU, scorer=learner.collocation_scores)
        assert set(a) == set(b)
        for key in a:
            for name, value in a[key].items():
                assert torch.equal(value, b[key][name]), (step, key, name)
    assert adaptive.pool.built_at is None
    assert torch.equal(plain.generator(CPU).get_state(), adaptive.generator(CPU).get_state())


@pytest.mark.parametrize("override, field", [
    ("data.adaptive={share: 1.5}", "data.adaptive.share"),
    ("data.adaptive={share: -0.1}", "data.adaptive.share"),
    ("data.adaptive={pool_points: 100}", "data.adaptive.share: missing"),
    ("data.adaptive={share: 0.5, pool_points: 0}", "data.adaptive.pool_points"),
    ("data.adaptive={share: 0.5, pool_points: 16777217}", "data.adaptive.pool_points"),
    ("data.adaptive={share: 0.5, refresh_steps: 0}", "data.adaptive.refresh_steps"),
    ("data.adaptive={share: 0.5, power: -1}", "data.adaptive.power"),
    ("data.adaptive={share: 0.5, pool: 100}", "data.adaptive.pool: unknown key"),
    ("data.adaptive={share: '0.5'}", "data.adaptive.share"),
])
def test_bad_adaptive_settings_are_refused_naming_the_field(override, field):
    with pytest.raises(ValueError) as err:
        load_config("intersection/ssl-fast", [override])
    assert str(err.value).startswith(f"invalid config: {field}"), str(err.value)


def test_adaptive_sampling_for_a_method_without_collocation_is_refused():
    with pytest.raises(ValueError, match=r"^invalid config: data.adaptive: supervised draws no collocation"):
        load_config("intersection/sl-fast", ["data.adaptive={share: 0.5}"])


def test_without_the_learners_scorer_the_pool_cannot_be_built(quick_config):
    config = quick_config("intersection/ssl-reference", extra=[ADAPTIVE])
    datamodule = build_datamodule(config)
    with pytest.raises(ValueError, match="^data.adaptive: scoring the pool needs the learner's residual"):
        datamodule.training_batch(("collocation",), 200_000, datamodule.generator(CPU), CPU)


@pytest.mark.parametrize("preset, extra", [
    ("intersection/ssl-reference", ["data.time_window={start_step: 1, growth_steps: 6}"]),
    ("intersection/hl-reference", ["method.supervised_steps=2", "data.time_window={start_step: 2, growth_steps: 4}",
                                   "data.supervised_batch=64"]),
    ("intersection/vh-reference", ["data.time_window={start_step: 1, growth_steps: 3}",
                                   "method.hardening_gamma={kind: linear, start: 0.5, end: 5, n_values: 5, "
                                   "steps_per_value: 2}"]),
])
def test_resume_with_adaptive_sampling_gives_the_uninterrupted_weights(preset, extra, quick_config, intersection_data,
                                                                      tmp_path):
    """The mid-run checkpoint (step 4) lies inside the refresh block [3, 6) whose pool was built at step 3 with
    step 3's weights: only the pool saved in the checkpoint lets the resumed run draw the same batches (a
    resume without it rebuilds the pool from step 4's weights and ends elsewhere)."""
    config = quick_config(preset, intersection_data, extra=extra + [
        "trainer.max_steps=10", "trainer.checkpoint_every_steps=4", "trainer.validate_every_steps=3",
        "data.adaptive={share: 0.5, pool_points: 3000, refresh_steps: 3}"])
    whole = fit(config, workdir=tmp_path / "whole", tracking=None, progress=False)
    killed = fit(config, workdir=tmp_path / "killed", tracking=None, progress=False, stop_after_steps=6)
    mid_run = killed.checkpoint.parent / "step-4.ckpt"
    state = torch.load(mid_run, weights_only=False)
    assert state["global_step"] == 4 and state["GameDataModule"]["adaptive_pool"]["built_at"] == 3
    resumed = fit(config, workdir=tmp_path / "resumed", tracking=None, progress=False, resume_from=str(mid_run))
    expected = torch.load(whole.checkpoint, weights_only=False)
    got = torch.load(resumed.checkpoint, weights_only=False)
    assert whole.steps == resumed.steps == 10 and expected["GameDataModule"]["adaptive_pool"]["built_at"] == 9
    for name, value in expected["state_dict"].items():
        assert torch.equal(value, got["state_dict"][name]), name
    for key in ("time_to_go", "x"):
        assert torch.equal(expected["GameDataModule"]["adaptive_pool"]["points"][key],
                           got["GameDataModule"]["adaptive_pool"]["points"][key])

    state["GameDataModule"]["adaptive_pool"] = {}  # the same checkpoint without its pool
    torch.save(state, tmp_path / "no-pool.ckpt")
    rebuilt = fit(config, workdir=tmp_path / "rebuilt", tracking=None, progress=False,
                  resume_from=str(tmp_path / "no-pool.ckpt"))
    other = torch.load(rebuilt.checkpoint, weights_only=False)["state_dict"]
    assert any(not torch.equal(value, other[name]) for name, value in expected["state_dict"].items())


def test_a_pool_in_a_checkpoint_of_a_config_without_adaptive_sampling_is_refused(quick_config):
    adaptive = build_datamodule(quick_config("intersection/ssl-reference", extra=[ADAPTIVE]))
    learner = build_learner(quick_config("intersection/ssl-reference", extra=[ADAPTIVE]))
    _collocation(learner, adaptive, 200_000)
    plain = build_datamodule(quick_config("intersection/ssl-reference"))
    with pytest.raises(ValueError, match="^resume: the checkpoint holds an adaptive collocation pool"):
        plain.load_state_dict(adaptive.state_dict())


def test_the_pool_rebuild_is_timed_for_wall_clock_budgets_only_where_it_happens(quick_config, intersection_data,
                                                                                tmp_path):
    from sweeps.pruning import PoolTimer

    ssl = ["data.time_window={start_step: 0, growth_steps: 1}", "trainer.max_steps=20"]
    hl = ["method.supervised_steps=15", "data.time_window={start_step: 15, growth_steps: 1}",
          "trainer.max_steps=20", "data.supervised_batch=64"]
    timed = {}
    for name, preset, extra in (("ssl adaptive", "intersection/ssl-reference", [*ssl, ADAPTIVE]),
                                ("ssl uniform", "intersection/ssl-reference", ssl),
                                ("hl supervised phase", "intersection/hl-reference", [*hl, ADAPTIVE])):
        timer = PoolTimer(at=8)
        fit(quick_config(preset, intersection_data, extra=extra), workdir=tmp_path / name.replace(" ", "-"),
            tracking=None, progress=False, stop_after_steps=10, callbacks=[timer], export=False)
        timed[name] = timer.seconds
    assert timed["ssl adaptive"] > 0 and timed["ssl uniform"] is None and timed["hl supervised phase"] is None


def test_adaptive_runs_carry_a_label_of_their_own():
    from configs.identity import RunIdentity

    labels = {preset: RunIdentity.from_config(load_config(preset)).method_label
              for preset in ("intersection/ssl-fast", "intersection/ssl-adaptive-fast", "intersection/hl-fast",
                             "intersection/hl-adaptive-fast", "intersection/vh-adaptive-fast")}
    assert labels == {"intersection/ssl-fast": "SSL", "intersection/ssl-adaptive-fast": "SSL-adaptive",
                      "intersection/hl-fast": "HL", "intersection/hl-adaptive-fast": "HL-adaptive",
                      "intersection/vh-adaptive-fast": "VH-adaptive"}
    ident = RunIdentity.from_config(load_config("intersection/hl-adaptive-fast"))
    assert RunIdentity.from_tags(ident.to_tags()) == ident and RunIdentity.from_json(ident.to_json()) == ident
    older = {k: v for k, v in ident.to_tags().items() if k != "nashlab.collocation"}  # a run from before the field
    assert RunIdentity.from_tags(older).collocation == "uniform"
