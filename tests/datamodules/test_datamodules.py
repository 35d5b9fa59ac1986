"""Datamodules: split by trajectory, collocation sampling, exact RNG state."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from datamodules import build_datamodule
from datamodules.collocation import sample_collocation
from datamodules.synthetic import write_synthetic_dataset
from datamodules.trajectories import load_ground_truth, split_by_trajectory
from games.intersection import Intersection


def test_split_is_by_whole_trajectories(tmp_path):
    game = Intersection()
    write_synthetic_dataset(tmp_path / "gt", game, 40)
    truth = load_ground_truth(tmp_path / "gt", game)
    train, validation = split_by_trajectory(truth.n_trajectories, 0.25, seed=3)
    assert len(validation) == 10 and len(train) == 30 and not set(train) & set(validation)
    a, b = truth.subset(train).points(game.horizon), truth.subset(validation).points(game.horizon)
    starts = {tuple(x) for x in a["x"][a["time_to_go"] == 3.0].tolist()}
    assert not starts & {tuple(x) for x in b["x"][b["time_to_go"] == 3.0].tolist()}
    assert a["x"].shape == (30 * 31, 4) and a["costate"].shape == (30 * 31, 2, 4)
    assert torch.allclose(a["time_to_go"][:31], 3.0 - torch.arange(31) * 0.1, atol=1e-6)  # tau = T - t per row
    assert split_by_trajectory(5, 0.01, 0)[1].size == 1 and split_by_trajectory(5, 0.0, 0)[1].size == 0


def test_dataset_of_another_game_configuration_is_refused(tmp_path, quick_config):
    write_synthetic_dataset(tmp_path / "gt", Intersection(types=("a", "na")), 4)
    config = quick_config("intersection/hl-reference", tmp_path / "gt")
    with pytest.raises(ValueError, match=r"types \['a', 'na'\] there, \['a', 'a'\] here"):
        build_datamodule(config)


def test_supervised_methods_need_a_dataset(quick_config):
    with pytest.raises(ValueError, match="--data DIR"):
        build_datamodule(quick_config("intersection/sl-reference"))


def test_collocation_points_lie_in_the_box_and_the_window():
    lower, upper = torch.tensor([15.0, 15.0, 15.0, 15.0]), torch.tensor([105.0, 32.0, 105.0, 32.0])
    points = sample_collocation(5000, 100, lower, upper, 3.0, 0.25, torch.Generator().manual_seed(0))
    tau, x = points["time_to_go"], points["x"]
    assert tau.shape == (5000,) and x.shape == (5000, 4)
    assert (x >= lower).all() and (x <= upper).all()
    assert (tau[-100:] == 0).all() and tau.max() <= 0.75 and tau[:-100].min() > 0
    assert np.allclose(x.mean(0).numpy(), ((lower + upper) / 2).numpy(), rtol=0.02)


def test_datamodule_state_dict_resumes_the_sampler_exactly(quick_config, intersection_data):
    config = quick_config("intersection/hl-reference", intersection_data, extra=["data.supervised_batch=64"])
    first = build_datamodule(config)
    keys, cpu = ("supervised", "collocation"), torch.device("cpu")
    first.training_batch(keys, 150_000, first.generator(cpu), cpu)
    state = first.state_dict()
    expected = first.training_batch(keys, 150_001, first.generator(cpu), cpu)
    second = build_datamodule(config)
    second.load_state_dict(state)
    again = second.training_batch(keys, 150_001, second.generator(cpu), cpu)
    for key in keys:
        for name, value in expected[key].items():
            assert torch.equal(value, again[key][name])


def test_full_batch_is_every_training_point(quick_config, intersection_data):
    datamodule = build_datamodule(quick_config("intersection/sl-reference", intersection_data))
    batch = datamodule.training_batch(("supervised",), 0, datamodule.generator("cpu"), torch.device("cpu"))
    assert batch["supervised"]["x"].shape[0] == datamodule.train_truth.n_trajectories * 31
    assert datamodule.train_truth.n_trajectories + datamodule.validation_truth.n_trajectories == 6
