"""Value networks: sizes, initialisations, normalisation, swap, gradients, export."""

from __future__ import annotations

import math

import pytest
import torch

from configs.experiment import NetworkConfig
from games.intersection import Intersection
from games.narrow_road import NarrowRoad
from modules.export import interchange_model, load_value_model
from modules.networks import MLP, CostateNetwork, LearnableSlope, ValueNetwork, build_value_network
from modules.problems import GameProblem


def _linears(module):
    return [m for m in module.modules() if isinstance(m, torch.nn.Linear)]


@pytest.mark.parametrize("game, count", [(Intersection(), 12_929), (NarrowRoad(), 13_185)])
def test_reference_architecture_has_the_reference_parameter_count(game, count):
    network = build_value_network(game, NetworkConfig())
    assert sum(p.numel() for p in network.parameters()) == count
    assert len(_linears(network)) == 5


def test_initialisations_follow_the_spec():
    torch.manual_seed(0)
    tanh = MLP(5, 1, 256, 3, "tanh")
    assert _linears(tanh)[1].weight.std().item() == pytest.approx(math.sqrt(2 / 512), rel=0.05)
    relu = MLP(5, 1, 256, 3, "relu")
    assert _linears(relu)[1].weight.std().item() == pytest.approx(math.sqrt(2 / 256), rel=0.05)
    sine = MLP(5, 1, 64, 3, "sine", omega_0=30.0)
    first, second = _linears(sine)[:2]
    assert first.weight.abs().max() <= 1 / 5 and first.weight.abs().max() > 0.9 / 5
    bound = math.sqrt(6 / 64) / 30
    assert second.weight.abs().max() <= bound and second.weight.abs().max() > 0.9 * bound
    assert sine.layers[1].omega_0 == 30.0
    gelu = MLP(5, 1, 64, 2, "gelu")
    assert isinstance(gelu.layers[1], torch.nn.GELU) and gelu.layers[1].approximate == "none"
    with pytest.raises(ValueError, match="swish"):
        MLP(5, 1, 64, 2, "swish")


def test_inputs_are_normalised_from_the_hj_box_and_time_to_go_enters_raw():
    game = Intersection()
    network = build_value_network(game, NetworkConfig())
    box = game.domain("hj")
    x = torch.tensor([box.lower, box.upper], dtype=torch.float32)
    rows = network.input_rows(torch.tensor([0.5, 2.5]), x)
    assert torch.equal(rows[:2, 0], torch.tensor([0.5, 2.5]))
    assert torch.allclose(rows[0, 1:], -torch.ones(4)) and torch.allclose(rows[1, 1:], torch.ones(4))
    assert rows.shape == (4, 5)  # swap: player 2's rows follow


@pytest.mark.parametrize("game", [Intersection(), NarrowRoad()])
def test_swap_network_gives_player_two_the_swapped_value(game):
    network = build_value_network(game, NetworkConfig())
    x = torch.tensor(game.sample("hj", 16, __import__("numpy").random.default_rng(0)), dtype=torch.float32)
    tau = torch.rand(16) * 3
    values = network(tau, x)
    swapped = network(tau, game.swap(x))
    assert torch.allclose(values[:, 1], swapped[:, 0], atol=1e-6)


@pytest.mark.parametrize("players", ["swap", "two_head"])
@pytest.mark.parametrize("game", [Intersection(), NarrowRoad()])
def test_costates_are_physical_gradients_of_each_players_value(game, players):
    network = build_value_network(game, NetworkConfig(players=players, output_scale=0.1))
    torch.manual_seed(1)
    x = torch.tensor(game.sample("hj", 32, __import__("numpy").random.default_rng(1)), dtype=torch.float32)
    tau = (torch.rand(32) * 3).requires_grad_(True)
    x.requires_grad_(True)
    value, dvalue_dtau, costate = network.value_and_gradients(tau.detach(), x.detach())
    reference = network(tau, x)
    for i in range(2):
        d_tau, d_x = torch.autograd.grad(reference[:, i].sum(), (tau, x), retain_graph=True)
        assert torch.allclose(costate[:, i], d_x, atol=1e-6, rtol=1e-4)
        assert torch.allclose(dvalue_dtau[:, i], d_tau, atol=1e-6, rtol=1e-4)
    assert torch.allclose(value, reference)


def test_swap_requires_equal_player_blocks():
    with pytest.raises(ValueError, match="two_head"):
        ValueNetwork([0.0] * 3, [1.0] * 3, (1, 2), players="swap")


@pytest.mark.parametrize("players, activation", [("swap", "tanh"), ("two_head", "sine"), ("swap", "gelu")])
def test_exported_torchscript_equals_the_module_on_random_states(tmp_path, players, activation):
    game = Intersection()
    problem = GameProblem(game, NetworkConfig(players=players, activation=activation, output_scale=0.1))
    path = tmp_path / "value_model.pt"
    interchange_model(problem).save(str(path))
    model = load_value_model(path)
    assert isinstance(model, torch.jit.ScriptModule) and model.state_dim == 4 and model.state_names == "d1,v1,d2,v2"
    rng = __import__("numpy").random.default_rng(2)
    x = torch.tensor(game.sample("hj", 257, rng), dtype=torch.float32)
    t = torch.rand(257) * game.horizon
    with torch.no_grad():
        expected = problem.network(game.horizon - t, x) / 0.1  # time since the start in, physical values out
        assert torch.allclose(model(t, x), expected, atol=1e-5, rtol=1e-5)
    assert model(t[:1], x[:1]).shape == (1, 2)


@pytest.mark.parametrize("activation", ["tanh", "sine"])
def test_a_learnable_slope_starts_as_the_fixed_one_and_learns(activation):
    box = Intersection().domain("hj")
    torch.manual_seed(3)
    fixed = ValueNetwork(list(box.lower), list(box.upper), (2, 2), activation=activation, width=16, depth=3)
    torch.manual_seed(3)
    learnable = ValueNetwork(list(box.lower), list(box.upper), (2, 2), activation=activation, width=16, depth=3,
                             slope_scale=10.0)
    slopes = [m.slope for m in learnable.modules() if isinstance(m, LearnableSlope)]
    assert len(slopes) == 3 and all(float(a.detach()) == pytest.approx(0.1) for a in slopes)  # one per layer, n a = 1
    assert {f"mlp.layers.{2 * k + 1}.slope" for k in range(3)} <= set(learnable.state_dict())  # in checkpoints
    x = torch.tensor(Intersection().sample("hj", 64, __import__("numpy").random.default_rng(0)), dtype=torch.float32)
    tau = torch.rand(64) * 3
    assert torch.allclose(learnable(tau, x), fixed(tau, x), atol=1e-6)  # the same function at the start
    optimiser = torch.optim.Adam(learnable.parameters(), lr=1e-2)
    learnable(tau, x).square().sum().backward()
    assert all(a.grad is not None and float(a.grad.abs()) > 0 for a in slopes)
    optimiser.step()
    assert all(float(a.detach()) != pytest.approx(0.1, abs=1e-4) for a in slopes)
    assert not torch.allclose(learnable(tau, x), fixed(tau, x), atol=1e-4)
    problem = GameProblem(Intersection(), NetworkConfig(slope_scale=10.0, width=16, depth=2))
    scripted = interchange_model(problem)  # the exported model carries its slopes
    with torch.no_grad():
        assert torch.allclose(scripted(3.0 - tau, x), problem.network(tau, x), atol=1e-5)


@pytest.mark.parametrize("players", ["swap", "two_head"])
def test_the_costate_head_gives_each_player_its_costate_in_physical_order(players):
    game = Intersection()
    torch.manual_seed(0)
    network = build_value_network(game, NetworkConfig(players=players, width=16, depth=2))
    head = CostateNetwork(network, width=16, depth=2)
    x = torch.tensor(game.sample("hj", 32, __import__("numpy").random.default_rng(1)), dtype=torch.float32)
    tau = torch.rand(32) * 3
    costate = head(network.input_rows(tau, x))
    assert costate.shape == (32, 2, 4)
    if players == "swap":
        # player 2 at (x1, x2) is player 1 at (x2, x1), its components put back in physical order
        swapped = head(network.input_rows(tau, x[:, [2, 3, 0, 1]]))
        assert torch.allclose(costate[:, 1], swapped[:, 0][:, [2, 3, 0, 1]], atol=1e-6)
        assert not torch.allclose(costate[:, 1], swapped[:, 0], atol=1e-3)  # the reordering is not vacuous
    else:
        assert not torch.allclose(costate[:, 0], costate[:, 1], atol=1e-3)


def test_load_value_model_refuses_other_files(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_value_model(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a model")
    with pytest.raises(ValueError, match="neither"):
        load_value_model(junk)
    plain = tmp_path / "plain.pt"
    torch.save({"weights": torch.zeros(2)}, plain)
    with pytest.raises(ValueError, match="without a nashlab config"):
        load_value_model(plain)
