"""A seconds budget's plan re-made in flight (``sweeps.compare.elastic_plan``, ``replanned_steps``,
``sweeps.pruning.ElasticPlan``, ``configs.budget.stretch_rest``). The plan is bought with a step rate measured
before the run; on these VMs the rate then drifts by 20-30% within minutes. A check on one early reading that
abandoned the run and trained it again cut schedules on momentary slowdowns (hl-300s: two of three runs ended
43-79 s early). Now the run keeps checking its rate and stretches or squeezes the rest of its schedule to the
seconds left, without training anything twice."""

from __future__ import annotations

import math
import time
from datetime import timedelta

import pytest
import pytorch_lightning as pl
import torch

from configs import load_config
from configs.budget import PlannedCost, replanned_steps, scale_to_steps, stretch_rest
from sweeps.compare import (
    REPLAN_EVERY,
    REPLAN_TARGET,
    REPLAN_TOLERANCE,
    WARP_LIMITS,
    CellPlan,
    elastic_plan,
    first_phase_end,
    planned_cost,
)
from sweeps.pruning import reschedule
from training.fit import fit


def _toy(steps: int = 400, extra=()):
    return load_config("toy/ssl", ["trainer.cpu_threads=1", f"trainer.max_steps={steps}",
                                   "trainer.log_every_steps=1000", *extra])


def _plan(config, steps: int, per_step: float, first: float, seconds: float) -> CellPlan:
    from sweeps.compare import _scaled

    params = {"budget.mode": "seconds", "budget.steps": str(steps), "budget.seconds_per_step": f"{per_step:.6f}",
              "budget.training_seconds": f"{seconds:.2f}"}
    return CellPlan(_scaled(config, steps), params, timedelta(seconds=seconds), first)


# ------------------------------------------------------------------------------------------ the schedule clock
def test_stretching_the_rest_of_a_schedule_keeps_the_steps_trained_and_the_shape_ahead():
    hl = scale_to_steps(load_config("intersection/hl-450s"), 20_000)
    once = stretch_rest(hl, 1_000, 30_000)  # faster than planned: the rest over more steps
    twice = stretch_rest(once, 5_000, 12_000)  # then slower: squeezed
    assert all(once.trainer.schedule_step(g) == g for g in range(1_001))
    assert all(twice.trainer.schedule_step(g) == once.trainer.schedule_step(g) for g in range(5_001))
    assert twice.trainer.max_steps == 12_000 and twice.trainer.schedule_steps == 20_000
    assert twice.trainer.schedule_step(12_000) == 20_000
    steps = [twice.trainer.schedule_step(g) for g in range(5_000, 12_001)]
    assert all(b >= a for a, b in zip(steps, steps[1:]))  # the schedules never run backwards
    # HL's phase boundary (a schedule step) comes in proportion to the steps left, as every event ahead does
    here, boundary = once.trainer.schedule_step(5_000), hl.method.supervised_steps
    reached = next(g for g in range(5_000, 12_001) if twice.trainer.schedule_step(g) >= boundary)
    assert abs(reached - (5_000 + (boundary - here) * 7_000 / (20_000 - here))) <= 1
    # and the learning rate ends where the preset's ends
    assert twice.optimiser.learning_rate.value_at(twice.trainer.schedule_step(12_000)) == \
        hl.optimiser.learning_rate.value_at(20_000)
    with pytest.raises(ValueError, match=r"^budget: .* schedule clock"):
        scale_to_steps(twice, 5_000, name="budget")
    with pytest.raises(ValueError, match=r"^trainer.schedule_clock: cannot stretch"):
        stretch_rest(twice, 12_000, 13_000)


@pytest.mark.parametrize("clock, words", [
    ("[[10, 10, 90, 80]]", "last stretch ends at step 90, not at trainer.max_steps = 100"),
    ("[[10, 12, 90, 90]]", "must start where the clock stands at step 10 (schedule step 10)"),
    ("[[0, 0, 100, 100]]", "starts at step 0"),
    ("[[10, 10, 90, 90], [5, 5, 95, 95]]", "must start after the one before"),
])
def test_a_schedule_clock_that_jumps_or_ends_elsewhere_is_refused_naming_the_field(clock, words):
    with pytest.raises(ValueError, match="trainer.schedule_clock") as refused:
        _toy(100, [f"trainer.schedule_clock={clock}"])
    assert words in str(refused.value)
    good = _toy(100, ["trainer.schedule_clock=[[10, 10, 390, 90]]"])  # 390 schedule steps left in 90 steps
    assert good.trainer.schedule_steps == 400 and good.trainer.schedule_step(55) == 10 + 45 * 390 // 90


# ------------------------------------------------------------------------------------------------ the pricing
def test_the_steps_left_follow_the_rate_the_run_meets_each_phase_at_its_own_price():
    def replan(*args):
        return replanned_steps(*args, tolerance=REPLAN_TOLERANCE, limits=WARP_LIMITS)

    cost = PlannedCost(first=0.01, rest=0.02, boundary=1_000)
    # at step 500 of 2 000: 500 steps at 10 ms and 1 000 at 20 ms left, 25 s
    assert cost.between(500, 2_000) == pytest.approx(25.0)
    assert replan(cost, 1.0, 25.0, 500, 500, 2_000, 2_000) is None  # as planned
    assert replan(cost, 0.75, 25.0, 500, 500, 2_000, 2_000) == 2_500  # cheaper: 1 500 / 0.75 left
    assert replan(cost, 1.25, 25.0, 500, 500, 2_000, 2_000) == 1_700  # dearer: 1 500 / 1.25
    assert replan(cost, 1.02, 25.0, 500, 500, 2_000, 2_000) is None  # inside the tolerance
    # a schedule squeezed before: the price is of the schedule steps left (1 200: 200 at 10 ms, 1 000 at 20 ms)
    assert replan(cost, 1.0, 22.0, 500, 800, 2_000, 1_200) == 1_700
    # one reading moves the steps left by at most the limits
    assert replan(cost, 0.01, 25.0, 500, 500, 2_000, 2_000) == 500 + WARP_LIMITS[1] * 1_500
    assert replan(cost, 100.0, 25.0, 500, 500, 2_000, 2_000) == 500 + WARP_LIMITS[0] * 1_500
    assert replan(cost, 1.0, 0.0, 500, 500, 2_000, 2_000) is None  # no seconds left: the cap decides


def test_a_plan_prices_its_first_phase_at_its_measured_rate_and_the_rest_at_what_makes_the_mean():
    hl = load_config("intersection/hl-450s")
    plan = _plan(hl, 20_000, per_step=0.02, first=0.015, seconds=400.0)
    cost = planned_cost(plan)
    assert cost.boundary == first_phase_end(plan.config) == plan.config.method.supervised_steps
    assert cost.first == 0.015 and cost.rest > 0.02
    assert cost.between(0, 20_000) == pytest.approx(0.02 * 20_000, rel=1e-6)
    ssl = planned_cost(_plan(load_config("intersection/ssl-fast"), 15_000, 0.03, 0.03, 400.0))
    assert ssl.first == ssl.rest == 0.03


@pytest.mark.parametrize("preset", ["intersection/ssl-fast", "intersection/vh-450s"])
def test_the_elastic_plan_times_only_steps_of_the_open_window_it_was_measured_on(preset):
    """SSL and VH open with boundary-only steps (every collocation point at t = T, values only: about half the
    cost). Their step rate is measured with the window open, so the checks time steps after it opens: timing from
    step 5 read SSL's runs as 0.52-0.61x of their plan (the main job, 2026-12-24)."""
    from sweeps.compare import boundary_only_steps

    plan = _plan(load_config(preset), 15_000, per_step=0.03, first=0.03, seconds=400.0)
    window = plan.config.data.time_window
    assert window.start_step > 0 and boundary_only_steps(plan.config) == window.start_step + 1
    elastic = elastic_plan(plan)
    assert elastic.warmup == window.start_step + 1 + 5 and elastic.every == math.ceil(REPLAN_EVERY * 15_000)
    assert elastic.seconds == 400.0 and elastic.target == REPLAN_TARGET
    for other in ("intersection/hl-450s", "intersection/pr-pno-fast"):  # their opening phases are measured apart
        assert elastic_plan(_plan(load_config(other), 15_000, 0.03, 0.02, 400.0)).warmup == 5
    hl = load_config("intersection/hl-450s")
    assert elastic_plan(_plan(hl, 100, 0.02, 0.015, 10.0)) is None  # too short to check: the cap alone
    assert elastic_plan(CellPlan(plan.config, plan.params, None)) is None  # not a seconds budget


# ------------------------------------------------------------------------------------ exact, whatever happens
class _Reschedule(pl.Callback):
    """Re-plans at fixed steps, ``{step: new last step}``, through the same :func:`reschedule` the plan uses."""

    def __init__(self, plans: dict[int, int]):
        self.plans = plans

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        if trainer.global_step in self.plans:
            reschedule(trainer, pl_module, self.plans[trainer.global_step])


class _Reader(pl.Callback):
    """What each step read: its learning rate and the batch it was given, ``{global step: (lr, keys)}``."""

    def __init__(self):
        self.read, self.lr = {}, None

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        self.lr = trainer.optimizers[0].param_groups[0]["lr"]

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        self.read[trainer.global_step - 1] = (self.lr, tuple(sorted(batch)))


def _same_weights(a, b):
    first, second = torch.load(a, weights_only=False), torch.load(b, weights_only=False)
    for name, value in first["state_dict"].items():
        assert torch.equal(value, second["state_dict"][name]), name
    for x, y in zip(first["optimizer_states"][0]["state"].values(), second["optimizer_states"][0]["state"].values()):
        assert all(torch.equal(x[k], y[k]) for k in x)


@pytest.mark.parametrize("preset, extra", [
    ("intersection/hl-reference", ["method.supervised_steps=5", "data.time_window={start_step: 5, growth_steps: 5}",
                                   "data.supervised_batch=64",
                                   "optimiser.learning_rate={kind: cosine, start: 1e-3, end: 1e-4, steps: 12}"]),
    ("intersection/pr-pno-fast", ["method.rollout_starts=8", "method.rollout_steps=5", "method.pretrain_steps=3",
                                  "method.target_refresh_steps=3", "data.collocation_points=64",
                                  "data.terminal_points=8", "data.time_window={start_step: 3, growth_steps: 6}",
                                  "optimiser.learning_rate={kind: cosine, start: 1e-3, end: 1e-4, steps: 12}"]),
    ("narrow_road/vh-reference", ["data.time_window={start_step: 1, growth_steps: 3}",
                                  "method.hardening_gamma={kind: geometric, start: 0.01, end: 5, n_values: 4, "
                                  "steps_per_value: 3}"]),
])
def test_a_schedule_re_made_in_flight_trains_what_its_final_config_trains_from_the_start(preset, extra, quick_config,
                                                                                        tmp_path, request):
    """Lengthened at step 4 to 20 steps (past the 12 the loader was built for: Lightning starts another epoch)
    and squeezed at step 9 to 16: the run equals, bit for bit, a run of the config it ended with, and that
    config's own run resumes exactly from a checkpoint taken inside a stretch."""
    data = request.getfixturevalue("intersection_data" if preset.startswith("intersection") else "narrow_road_data")
    config = quick_config(preset, data, extra=extra + ["trainer.max_steps=12", "trainer.checkpoint_every_steps=6",
                                                       "trainer.validate_every_steps=5"])
    reader = _Reader()
    live = fit(config, workdir=tmp_path / "live", tracking=None, progress=False,
               callbacks=[_Reschedule({4: 20, 9: 16}), reader])
    final = live.module.config
    # every step read the schedules at its schedule step: the learning rate, and the batch the phase asks for
    clock, learner = final.trainer, live.module
    for step, (lr, keys) in reader.read.items():
        assert lr == pytest.approx(final.optimiser.learning_rate.value_at(clock.schedule_step(step)), rel=1e-12), step
        assert keys == tuple(sorted(learner.batch_keys(clock.schedule_step(step)))), step
    phases = {keys for _, keys in reader.read.values()}
    assert len(phases) == 2 if "vh" not in preset else len(phases) == 1
    assert final.trainer.max_steps == 16 and final.trainer.schedule_steps == 12
    assert [list(s) for s in final.trainer.schedule_clock] == [[4, 4, 8, 16], [9, 6, 6, 7]]
    assert live.steps == 16 and live.stopped_early is None
    recorded = torch.load(live.checkpoint, weights_only=False)["hyper_parameters"]["config"]
    assert recorded == final.model_dump(mode="json")  # the checkpoint says what was trained
    straight = fit(final, workdir=tmp_path / "straight", tracking=None, progress=False)
    assert straight.steps == 16
    _same_weights(live.checkpoint, straight.checkpoint)
    killed = fit(final, workdir=tmp_path / "killed", tracking=None, progress=False, stop_after_steps=14)
    mid_run = killed.checkpoint.parent / "step-12.ckpt"
    resumed = fit(final, workdir=tmp_path / "resumed", tracking=None, progress=False, resume_from=str(mid_run))
    assert resumed.steps == 16
    _same_weights(straight.checkpoint, resumed.checkpoint)


# --------------------------------------------------------------------------------------- against the real clock
class _Paced(pl.Callback):
    """Each step ends ``pace`` seconds after the one before (its own work, validation included, inside them): a
    rate that does not depend on what else the machine runs (under xdist, another test)."""

    def __init__(self, pace: float):
        self.pace, self.last = pace, None

    def on_train_batch_end(self, *args):
        if self.last is not None:
            time.sleep(max(0.0, self.last + self.pace - time.perf_counter()))
        self.last = time.perf_counter()


def _paced_run(tmp_path, priced: float, pace: float, seconds: float = 20.0):
    from sweeps.compare import SAFETY

    base = _toy(10_000)
    steps = int(SAFETY * seconds / priced)
    plan = _plan(base, steps, per_step=priced, first=priced, seconds=seconds)
    elastic = elastic_plan(plan)
    started = time.perf_counter()
    result = fit(plan.config, tmp_path, tracking=None, progress=False, export=False, max_time=plan.max_time,
                 callbacks=[_Paced(pace), elastic])
    return plan, elastic, result, time.perf_counter() - started


@pytest.mark.slow
def test_a_run_faster_than_its_price_stretches_its_schedule_and_spends_its_budget(tmp_path):
    """Priced at 60 ms a step (a busy machine at the measurement), paced to 20 ms (the machine free again): the
    abandon-and-retrain check left such runs 20-35% of their seconds unspent. The run re-plans up, more than
    once, finishes its longer schedule inside the cap, and uses most of its seconds."""
    plan, elastic, result, took = _paced_run(tmp_path, priced=0.06, pace=0.02)
    # up at the first checks (by at most WARP_LIMITS a time); later checks correct both ways as the rate moves
    assert len(elastic.history) >= 2 and all(new > old for _, old, new, _ in elastic.history[:2])
    assert result.stopped_early is None
    assert result.steps == result.module.config.trainer.max_steps > 2 * plan.config.trainer.max_steps
    assert took > 0.8 * 20.0
    record = elastic.record()
    assert record["budget.replans"] == str(len(elastic.history))
    assert record["budget.replanned_to_steps"] == str(result.steps)


@pytest.mark.slow
def test_a_run_slower_than_its_price_squeezes_its_schedule_and_finishes_it(tmp_path):
    """Priced at 10 ms a step, paced to 30 ms (a neighbour began training after the measurement): the schedule
    as bought could not finish; the run re-plans down and finishes every step of its shorter schedule."""
    plan, elastic, result, took = _paced_run(tmp_path, priced=0.01, pace=0.03)
    assert elastic.history and elastic.history[0][2] < elastic.history[0][1]
    assert result.stopped_early is None
    assert result.steps == result.module.config.trainer.max_steps < 0.5 * plan.config.trainer.max_steps
    assert result.module.config.trainer.schedule_step(result.steps) == plan.config.trainer.max_steps
