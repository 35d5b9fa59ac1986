"""Budgets: every shipped preset rescaled to any step count keeps its shape; Budget modes; `train --steps`."""

from __future__ import annotations

from collections import Counter

import pytest
from pydantic import ValidationError

from configs import Budget, flatten, list_presets, load_config, scale_to_steps
from configs.budget import points_per_step, points_seen, smallest_budget, steps_for_points, steps_for_seconds
from configs.schedules import TimeWindow, _Span, _Staircase
from service.cli import main

BUDGETS = (10, 137, 5000)
STEP_FIELDS = {"trainer.max_steps", "trainer.validate_every_steps", "trainer.checkpoint_every_steps",
               "trainer.log_every_steps", "method.supervised_steps", "method.pretrain_steps"}


def _timed(schedule) -> bool:
    return isinstance(schedule, TimeWindow | _Span | _Staircase)


def _stretches(config) -> dict[str, int]:
    """Steps spent in each stretch of the run: HL's phases, the window's pre-training, growth and full
    stretches, each schedule's span, read from the config's own fields."""
    steps, out = config.trainer.max_steps, {}
    if config.method.name == "hybrid":
        out["supervised phase"] = config.method.supervised_steps
        out["hybrid phase"] = steps - config.method.supervised_steps
    for path, schedule in config.schedules().items():
        if _timed(schedule):
            out[f"{path} before"] = schedule.start_step
            out[f"{path} span"] = schedule.end_step - schedule.start_step
            out[f"{path} after"] = steps - schedule.end_step
    return out


@pytest.mark.parametrize("preset", list_presets())
def test_every_preset_rescales_to_any_budget_and_keeps_its_shape(preset):
    config = load_config(preset)
    old = config.trainer.max_steps
    assert scale_to_steps(config, old) == config  # its own length gives back the same config
    before = _stretches(config)
    for steps in BUDGETS:
        if steps < smallest_budget(config):
            with pytest.raises(ValueError, match=rf"^--steps: {steps} is too few steps .* use --steps "
                                                 rf"{smallest_budget(config)} or more"):
                scale_to_steps(config, steps)
            continue
        scaled = scale_to_steps(config, steps)
        assert scaled.trainer.max_steps == steps
        # nothing but step counts changed
        changed = {k for k, v in flatten(scaled).items() if flatten(config)[k] != v}
        assert changed <= STEP_FIELDS | {f"{path}.{field}" for path in config.schedules()
                                         for field in ("start_step", "steps", "steps_per_value", "growth_steps")}
        for cadence in ("validate_every_steps", "checkpoint_every_steps", "log_every_steps"):
            every = getattr(scaled.trainer, cadence)
            assert 1 <= every <= steps
            assert abs(every - getattr(config.trainer, cadence) * steps / old) <= 0.5 or every == 1
        for path, schedule in config.schedules().items():
            new = scaled.schedules()[path]
            if _timed(schedule):
                assert new.end_step <= steps
                if schedule.end_step == old:  # a schedule that ended with the run still does
                    assert new.end_step == steps, path
            else:
                assert new == schedule
        # shape: every stretch keeps its share within rounding; one shorter than a step keeps exactly one,
        # and each of those may take a step from a neighbour
        after = _stretches(scaled)
        nonempty = [k for k, v in before.items() if v]
        short = sum(1 for k in nonempty if before[k] * steps / old < 1)
        for key, count in before.items():
            share = count * steps / old
            assert (after[key] == 0) == (count == 0), key
            assert abs(after[key] - share) <= 1 + short or (after[key] == 1 and share < 1), (key, after[key], share)


@pytest.mark.parametrize("preset", [p for p in list_presets() if "/vh" in p])
def test_hardening_levels_keep_their_share_and_at_least_one_step(preset):
    config = load_config(preset)
    gamma = config.method.hardening_gamma
    levels = len(gamma.levels())
    assert smallest_budget(config) == levels
    with pytest.raises(ValueError, match=rf"^--steps: {levels - 1} is too few steps for {preset}: "
                                         rf"method.hardening_gamma has {levels} values"):
        scale_to_steps(config, levels - 1)
    for steps in (levels, 137, 5000, levels * 7 + 3):
        scaled = scale_to_steps(config, steps).method.hardening_gamma
        counts = Counter(scaled.index_at(k) for k in range(steps))
        assert sorted(counts) == list(range(levels)) and scaled.levels() == gamma.levels()
        assert all(abs(counts[i] - gamma.length / levels * steps / config.trainer.max_steps) < 1 for i in counts)
        assert scaled.end_step == steps and scaled.value_at(steps - 1) == gamma.levels()[-1]
        if config.data.time_window.end_step == gamma.steps_per_value and steps > levels:
            # the window's growth still ends with the first gamma value, as in the reference
            assert scale_to_steps(config, steps).data.time_window.end_step == counts[0]


def test_shortening_a_preset_is_one_number_not_five_overrides():
    with pytest.raises(ValueError, match="--steps N"):  # the old way is refused and points at the new one
        load_config("intersection/hl-fast", ["trainer.max_steps=200"])
    config = scale_to_steps(load_config("intersection/hl-fast"), 200)
    assert (config.method.supervised_steps, config.data.time_window.start_step) == (150, 150)
    assert (config.data.time_window.growth_steps, config.optimiser.learning_rate.steps) == (25, 200)
    assert (config.trainer.validate_every_steps, config.trainer.checkpoint_every_steps) == (8, 8)
    assert config.optimiser.learning_rate.value_at(200) == pytest.approx(1e-5)
    # overrides first, then the rescaling: a changed preset keeps its own proportions
    changed = scale_to_steps(load_config("intersection/hl-fast", ["method.supervised_steps=60000",
                                                                   "data.time_window={start_step: 60000, "
                                                                   "growth_steps: 30000}"]), 12)
    assert (changed.method.supervised_steps, changed.data.time_window.end_step) == (6, 9)


def test_tiny_budgets_keep_one_step_per_stretch_or_are_refused():
    toy = scale_to_steps(load_config("toy/hl"), 3)  # 1000 SL steps, a 1-step window growth, 18 999 full
    assert (toy.method.supervised_steps, toy.data.time_window.start_step, toy.data.time_window.growth_steps) == \
        (1, 1, 1)
    with pytest.raises(ValueError, match=r"^--steps: 2 is too few steps for toy/hl: its schedules change at steps "
                                         r"1000, 1001 of 20000.*use --steps 3 or more$"):
        scale_to_steps(load_config("toy/hl"), 2)
    assert scale_to_steps(load_config("toy/sl"), 1).trainer.max_steps == 1  # one stretch: one step is enough


def test_a_staircase_that_starts_mid_run_is_refused_at_a_rounding_dip_with_the_next_budget_that_fits():
    config = load_config("intersection/vh-reference", [
        "trainer.max_steps=1000", "data.time_window={start_step: 0, growth_steps: 1}",
        "method.hardening_gamma={kind: linear, start: 0.01, end: 5, n_values: 7, steps_per_value: 13, "
        "start_step: 333}"])
    assert smallest_budget(config) == 70  # 7 values over 9.1% of the run
    with pytest.raises(ValueError, match=r"^--steps: 69 is too few .* 7 values .* use --steps 70 or more$"):
        scale_to_steps(config, 69)
    # at 71 the staircase's start rounds up and its end down: 6 steps; the message names the next fit, 72
    with pytest.raises(ValueError, match=r"^--steps: 71 is too few .* use --steps 72$"):
        scale_to_steps(config, 71)
    for steps in (70, 72):
        gamma = scale_to_steps(config, steps).method.hardening_gamma
        assert len({gamma.index_at(k) for k in range(steps)}) == 7


@pytest.mark.parametrize("steps", [0, -5, 2.5, True, "10"])
def test_a_budget_that_is_not_a_positive_whole_number_is_refused(steps):
    with pytest.raises(ValueError, match=r"^budget\.steps: .* is not a positive whole number of steps"):
        scale_to_steps(load_config("toy/sl"), steps, name="budget.steps")


def test_a_staircase_can_spread_its_values_over_any_length():
    short = ["trainer.max_steps=100", "data.time_window={start_step: 0, growth_steps: 1}"]
    config = load_config("intersection/vh-reference", [
        *short, "method.hardening_gamma={kind: custom, values: [4, 3, 2, 1, 0], steps: 13, start_step: 7}"])
    gamma = config.method.hardening_gamma
    # value i starts round(i * 13 / 5) = 0, 3, 5, 8, 10 steps after step 7, and holds to the end at step 20
    assert [gamma.value_at(k) for k in range(21)] == [4] * 10 + [3] * 2 + [2] * 3 + [1] * 2 + [0] * 4
    assert gamma.end_step == 20 and gamma.value_at(10_000) == 0.0
    for words, override in (("exactly one", "{kind: linear, start: 1, end: 2, n_values: 3}"),
                            ("exactly one", "{kind: linear, start: 1, end: 2, n_values: 3, steps: 6, "
                                            "steps_per_value: 2}"),
                            ("cannot hold 3 values", "{kind: linear, start: 1, end: 2, n_values: 3, steps: 2}")):
        with pytest.raises(ValueError, match=rf"invalid config: method.hardening_gamma: .*{words}"):
            load_config("intersection/vh-reference", [*short, f"method.hardening_gamma={override}"])


def test_budget_modes_are_exclusive_strict_and_convert_to_steps():
    assert Budget(steps=500).to_steps() == 500 and Budget(steps=500).mode == "steps"
    assert Budget(seconds=60).to_steps(steps_per_second=2.5) == 150
    with pytest.raises(ValueError, match="^budget.seconds: .*steps per second"):
        Budget(seconds=60).to_steps()
    hl = load_config("intersection/hl-fast")  # 90 000 steps of 1 024 points, then 30 000 of 2 048
    assert points_seen(hl) == 1024 * 120_000 + 1024 * 30_000 and points_per_step(hl) == 1280
    assert Budget(points=1280 * 777 + 5).to_steps(hl) == 777
    for bad, words in (({}, "exactly one"), ({"steps": 5, "seconds": 2.0}, "exactly one"),
                       ({"steps": "5"}, "steps"), ({"steps": 2.5}, "steps"), ({"steps": 0}, "greater than 0"),
                       ({"minutes": 3}, "minutes")):
        with pytest.raises(ValidationError, match=words):
            Budget.model_validate(bad)
    with pytest.raises(ValidationError, match="frozen"):
        Budget(steps=3).steps = 4


def test_points_budget_of_full_batch_runs_needs_the_training_set_size():
    sl = load_config("intersection/sl-reference")  # data.supervised_batch: null, every point every step
    with pytest.raises(ValueError, match="^budget.points: data.supervised_batch is null"):
        steps_for_points(sl, 10**9)
    assert steps_for_points(sl, 10**9, supervised_points=50_000) == 20_000
    ssl = load_config("intersection/ssl-fast")
    assert steps_for_points(ssl, 2048 * 300) == 300
    with pytest.raises(ValueError, match="^budget.points: 100 points are fewer than one step's 2048"):
        steps_for_points(ssl, 100)
    # the steps a points budget buys, rescaled, see those points within one step's worth
    hl = load_config("intersection/hl-fast")
    for points in (10**6, 3 * 10**7):
        scaled = scale_to_steps(hl, steps_for_points(hl, points))
        assert abs(points_seen(scaled) - points) <= 2048


def test_steps_for_seconds_rounds_down_and_refuses_nonsense():
    assert steps_for_seconds(10.0, 3.33) == 33 and steps_for_seconds(1.0, 1.0) == 1
    with pytest.raises(ValueError, match="^budget.seconds: 0.1 s at 2 steps/s is less than one step"):
        steps_for_seconds(0.1, 2.0)
    for rate in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="^steps_per_second:"):
            steps_for_seconds(10.0, rate)


def test_train_steps_rescales_the_preset_and_is_tracked(workdir):
    from mlflow import MlflowClient

    assert main(["train", "toy/hl", "--steps", "12", "--workdir", str(workdir)]) == 0
    client = MlflowClient(f"sqlite:///{workdir / 'mlflow.db'}")
    (run,) = client.search_runs([client.get_experiment_by_name("nashlab").experiment_id])
    expected = scale_to_steps(load_config("toy/hl"), 12)
    for key, value in flatten(expected).items():
        assert run.data.params[key] == value, key
    assert (run.data.params["trainer.max_steps"], run.data.params["method.supervised_steps"]) == ("12", "1")
    history = client.get_metric_history(run.info.run_id, "train/loss")
    assert len(history) == 12 and max(m.step for m in history) == 11  # all 12 steps ran, logged every step


def test_train_steps_too_small_is_one_line_exit_2_and_creates_nothing(workdir, capsys):
    assert main(["train", "toy/vh", "--steps", "40", "--workdir", str(workdir)]) == 2
    message = capsys.readouterr().err
    assert message == ("nashlab train: error: --steps: 40 is too few steps for toy/vh: method.hardening_gamma has 80 "
                       "values and each needs a step; use --steps 80 or more\n")
    assert not (workdir / "mlflow.db").exists() and not (workdir / "checkpoints").exists()


def test_an_evenly_shared_staircase_starts_value_i_at_round_i_steps_over_n():
    from configs.schedules import Custom

    for n in range(1, 8):
        for steps in range(n, 40):
            stair = Custom(kind="custom", values=tuple(float(i) for i in range(n)), steps=steps, start_step=3)
            starts = [3 + (2 * i * steps + n) // (2 * n) for i in range(n)]  # round(i * steps / n), halves up
            expected = [max(i for i in range(n) if starts[i] <= max(k, 3)) for k in range(steps + 6)]
            got = [stair.index_at(k) for k in range(steps + 6)]
            assert got == expected and stair.end_step == 3 + steps
            assert all(got.count(i) >= 1 for i in range(n))
