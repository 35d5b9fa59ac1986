"""Every method trains on the parametric Case 1 (the player types in the state, ``intersection_types``), from
its shipped ``fast`` preset made cheap, and the one model is then evaluated on a test set of each fixed type
pair: one training serves every configuration."""

from __future__ import annotations

import math

import pytest
import torch

from configs import list_presets, scale_to_steps
from games.intersection import THETA
from games.pmp.generate import GenerationConfig, generate
from games.registry import make_game
from training.fit import fit

# the preset's whole schedule rescaled (--steps) to a few steps; VH needs one per gamma level (50)
STEPS = {"sl": 6, "ssl": 6, "hl": 6, "pr": 6, "vh": 50}
CHEAP = {"pr": ["method.rollout_starts=8", "method.rollout_steps=6"]}


@pytest.fixture(scope="module")
def parametric_data(tmp_path_factory):
    """6 real ground-truth trajectories of intersection_types with theta1, theta2 anywhere in [1, 5]."""
    out = tmp_path_factory.mktemp("gt") / "types"
    generate(GenerationConfig(game="intersection_types", n=6, seed=0), out, jobs=1, progress=False)
    return out


@pytest.fixture(scope="module")
def fixed_type_tests(tmp_path_factory):
    """Two starts at dt 0.02 for each of the four fixed type pairs (domains gt-a-a ... gt-na-na)."""
    tests = {}
    for pair in ("a-a", "a-na", "na-a", "na-na"):
        out = tmp_path_factory.mktemp("test") / pair
        generate(GenerationConfig(game="intersection_types", n=2, domain=f"gt-{pair}", seed=1000, dt=0.02), out,
                 jobs=1, progress=False)
        tests[pair] = out
    return tests


def test_every_method_has_a_parametric_preset():
    methods = {name.split("/")[1].split("-")[0] for name in list_presets() if name.startswith("intersection_types/")}
    assert methods == set(STEPS)


@pytest.mark.parametrize("method", sorted(STEPS))
def test_one_parametric_model_trains_and_is_evaluated_on_every_type_pair(method, quick_config, parametric_data,
                                                                         fixed_type_tests, workdir):
    from evaluation.run import evaluate_models, load_models
    from evaluation.testset import load_test_set

    config = quick_config(f"intersection_types/{method}-fast", parametric_data, extra=CHEAP.get(method, []))
    config = scale_to_steps(config, STEPS[method])
    result = fit(config, workdir=workdir, tracking=None, progress=False)
    assert result.steps == STEPS[method]
    weights = torch.load(result.checkpoint, weights_only=False)["state_dict"]
    assert all(torch.isfinite(v).all() for v in weights.values())
    game = make_game("intersection_types")
    models = load_models([str(result.value_model)], game="intersection_types")
    tests = [load_test_set(path, label=pair) for pair, path in fixed_type_tests.items()]
    results = evaluate_models(models, tests, workdir=workdir, log_runs=False, figure=False)
    assert len(results) == 4  # the one model, on each of the four configurations
    for res, pair in zip(results, fixed_type_tests):
        metrics = res.evaluation.summary["metrics"]
        assert metrics["n_starts"] == 2 and 0 <= metrics["collision_rate"] <= 1
        assert all(math.isfinite(v) for v in metrics.values() if isinstance(v, float))
        x = res.evaluation.arrays["x"]  # [starts, steps + 1, 6]: the types ride along and never change
        t1, t2 = (THETA[t] for t in pair.split("-"))
        assert x.shape[-1] == game.state_dim and (x[..., 2] == t1).all() and (x[..., 5] == t2).all()
