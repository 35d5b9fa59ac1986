"""Typed configs, schedules and strict preset loading."""

from __future__ import annotations

import typing

import pytest

from configs import ExperimentConfig, flatten, list_presets, load_config
from configs.experiment import ACTIVATION_NAMES, NetworkConfig
from configs.schedules import Constant, Cosine, Custom, Geometric, Linear, Ramp, TimeWindow
from modules.networks import ACTIVATIONS


def test_every_shipped_preset_loads_and_is_frozen():
    names = list_presets()
    assert {"intersection/hl-reference", "intersection/sl-reference", "intersection/ssl-reference",
            "intersection/vh-reference", "narrow_road/hl-reference", "toy/ssl"} <= set(names)
    for name in names:
        config = load_config(name)
        assert isinstance(config, ExperimentConfig) and config.name == name
    with pytest.raises(Exception, match="frozen"):
        config.trainer.max_steps = 3


def test_reference_presets_hold_the_reference_numbers():
    hl = load_config("intersection/hl-reference")
    assert (hl.method.supervised_steps, hl.trainer.max_steps, hl.method.boundary_norm) == (100_000, 200_000, "l2")
    assert [s.value_at(0) for _, s in hl.method.normalisers] == [40, 120, 15, 200]
    assert (hl.data.collocation_points, hl.data.terminal_points, hl.network.output_scale) == (30_000, 1000, 1.0)
    assert hl.optimiser.learning_rate.value_at(123_456) == 2e-5 and hl.data.supervised_batch is None
    assert hl.network.width == 64 and hl.network.depth == 4 and hl.network.activation == "tanh"
    ssl = load_config("intersection/ssl-reference", types="na,na")
    assert (ssl.network.output_scale, ssl.method.boundary_norm, ssl.trainer.max_steps) == (0.1, "l1", 270_000)
    assert (ssl.method.normalisers.boundary.value, ssl.method.normalisers.hji.value) == (2.5, 200)
    assert (ssl.data.time_window.start_step, ssl.data.time_window.growth_steps) == (10_000, 260_000)
    vh = load_config("intersection/vh-reference")
    gamma = vh.method.hardening_gamma
    assert gamma.levels()[0] == 0.001 and gamma.levels()[-1] == 5.0 and len(gamma.levels()) == 50
    assert gamma.value_at(5399) == 0.001 and gamma.value_at(5400) == pytest.approx(0.001 + 4.999 / 49)
    assert gamma.value_at(269_999) == 5.0 and gamma.end_step == vh.trainer.max_steps
    sl = load_config("intersection/sl-reference", types="na,na")
    assert (sl.method.normalisers.value.value, sl.network.output_scale) == (80, 0.1)
    nr = load_config("narrow_road/vh-reference")
    assert nr.method.hardening_gamma.steps_per_value == 7200 and nr.data.time_window.growth_steps == 6200


def test_time_window_follows_the_reference_counter():
    window = TimeWindow(start_step=10, growth_steps=100)
    assert [window.value_at(s) for s in (0, 9, 10, 11, 60, 110, 10_000)] == [0, 0, 0, 0.01, 0.5, 1, 1]
    assert window.end_step == 110


def test_schedule_kinds_are_pure_functions_of_the_step():
    assert Constant(value=3.0).value_at(10**9) == 3.0 and Constant(value=3.0).end_step is None
    linear = Linear(kind="linear", start=0.0, end=1.0, n_values=3, steps_per_value=10, start_step=5)
    assert [linear.value_at(s) for s in (0, 14, 15, 25, 35, 1000)] == [0, 0, 0.5, 1, 1, 1] and linear.end_step == 35
    geometric = Geometric(kind="geometric", start=1e-3, end=10.0, n_values=5, steps_per_value=1)
    assert [round(geometric.value_at(s), 12) for s in range(5)] == [1e-3, 1e-2, 1e-1, 1.0, 10.0]
    custom = Custom(kind="custom", values=(5.0, 1.0, 0.5), steps_per_value=2)
    assert [custom.value_at(s) for s in range(7)] == [5, 5, 1, 1, 0.5, 0.5, 0.5]
    ramp = Ramp(kind="ramp", start=1.0, end=3.0, start_step=10, steps=10)
    assert [ramp.value_at(s) for s in (0, 15, 20, 99)] == [1, 2, 3, 3]
    cosine = Cosine(kind="cosine", start=1.0, end=0.0, steps=10)
    assert cosine.value_at(0) == 1.0 and cosine.value_at(5) == pytest.approx(0.5) and cosine.value_at(10) == 0.0


def test_a_bare_number_is_a_constant_schedule_and_yaml_reads_2e_5():
    config = load_config("intersection/hl-reference", ["optimiser.learning_rate=3e-4", "method.normalisers.hji=100"])
    assert isinstance(config.optimiser.learning_rate, Constant) and config.optimiser.learning_rate.value == 3e-4
    assert config.method.normalisers.hji.value_at(0) == 100


def test_overrides_replace_nested_fields_and_schedules():
    config = load_config("intersection/vh-reference", [
        "trainer.max_steps=600", "data.time_window={start_step: 10, growth_steps: 90}",
        "method.hardening_gamma={kind: geometric, start: 0.01, end: 5, n_values: 6, steps_per_value: 100}",
        "game.params.types=[na, na]", "network.activation=sine", "network.sine_omega_0=10"])
    assert config.game.build().types == ("na", "na") and config.network.sine_omega_0 == 10.0
    assert config.method.hardening_gamma.value_at(599) == pytest.approx(5.0)


@pytest.mark.parametrize("override, words", [
    ("network.widht=3", ["network.widht", "unknown key", "width"]),
    ("trainer.max_steps=ten", ["trainer.max_steps", "valid integer", "ten"]),
    ("trainer.max_steps=2.5", ["trainer.max_steps", "valid integer"]),
    ("network.activation=swish", ["network.activation", "'tanh'", "'gelu'", "swish"]),
    ("method.boundary_norm=l3", ["method.boundary_norm", "'l1' or 'l2'"]),
    ("method.name=magic", ["method", "magic", "hybrid"]),
    ("trainer.max_steps=1000", ["data.time_window", "200000", "raise trainer.max_steps"]),
    ("method.supervised_steps=300000", ["trainer.max_steps", "300000"]),
    ("optimiser.learning_rate={kind: cosine, start: 1e-3, end: 0, steps: 999999}",
     ["optimiser.learning_rate", "999999"]),
    ("method.normalisers.value=lots", ["method.normalisers.value", "a schedule is a number or a mapping"]),
    ("method.normalisers.gradient=3", ["method.normalisers.gradient", "unknown key", "costate"]),
    ("game.params.types=[a, b]", ["game", "types", "na"]),
    ("game.params.colour=red", ["game", "colour", "known"]),
    ("data.terminal_points=40000", ["data.terminal_points", "collocation_points"]),
    ("optimiser.learning_rate.kind=cosine", ["optimiser.learning_rate", "not a mapping", "as a whole"]),
    ("maxsteps", ["key.sub=value"]),
])
def test_bad_overrides_name_the_field_and_the_fix(override, words):
    with pytest.raises(ValueError) as error:
        load_config("intersection/hl-reference", [override])
    for word in words:
        assert word in str(error.value), (word, str(error.value))


def test_schedule_that_does_not_reach_its_end_is_refused():
    with pytest.raises(ValueError, match=r"method.hardening_gamma: the schedule reaches its end at step 270000"):
        load_config("intersection/vh-reference", ["trainer.max_steps=269999"])


def test_unknown_preset_lists_the_shipped_ones():
    with pytest.raises(ValueError, match="intersection/hl-reference"):
        load_config("intersection/hl")


def test_preset_files_extend_and_cycles_are_refused(tmp_path):
    child = tmp_path / "child.yaml"
    child.write_text("extends: intersection/hl-reference\nnetwork: {activation: gelu}\n")
    config = load_config(str(child))
    assert config.network.activation == "gelu" and config.method.normalisers.costate.value == 120
    loop = tmp_path / "loop.yaml"
    loop.write_text(f"extends: {loop}\n")
    with pytest.raises(ValueError, match="extends itself"):
        load_config(str(loop))


def test_flatten_lists_every_leaf_field():
    config = load_config("intersection/vh-reference")
    params = flatten(config)
    assert params["method.hardening_gamma.n_values"] == "50" and params["game.params.types"] == '["a", "a"]'
    assert params["optimiser.learning_rate.value"] == "2e-05" and params["network.players"] == "swap"
    assert all(not isinstance(v, dict) for v in params.values())
    assert {k.split(".")[0] for k in params} == set(ExperimentConfig.model_fields)


def test_the_activation_choices_are_the_registry():
    literal = NetworkConfig.model_fields["activation"].annotation
    assert set(typing.get_args(literal)) == set(ACTIVATION_NAMES) == set(ACTIVATIONS)


def test_vh_fast_is_its_former_12000_step_schedule_rescaled_to_48000_steps():
    """``intersection/vh-fast`` went from 240 to 960 steps a gamma level (docs/results/value-hardening/): it must
    be exactly the former preset under ``--steps 48000``, and ``--steps 12000`` must give the former preset back,
    so the measurements of either schedule reproduce from the one preset."""
    from configs.budget import scale_to_steps

    former = load_config("intersection/vh-reference", [
        "method.hardening_gamma={kind: linear, start: 0.001, end: 5.0, n_values: 50, steps_per_value: 240}",
        "data.collocation_points=2048", "data.terminal_points=33",
        "data.time_window={start_step: 50, growth_steps: 190}",
        "optimiser.learning_rate={kind: cosine, start: 1.0e-3, end: 1.0e-5, steps: 12000}", "trainer.max_steps=12000",
        "trainer.validate_every_steps=500", "trainer.checkpoint_every_steps=1000", "trainer.cpu_threads=1"])
    now = load_config("intersection/vh-fast")
    assert now.method.hardening_gamma.steps_per_value == 960 and now.trainer.max_steps == 48_000
    strip = lambda c: c.model_dump(exclude={"name", "description"})  # noqa: E731
    assert strip(scale_to_steps(former, 48_000)) == strip(now)
    assert strip(scale_to_steps(now, 12_000)) == strip(former)
