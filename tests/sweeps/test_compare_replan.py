"""A seconds budget's plan checked inside its run (``sweeps.compare.plan_check``, ``replan``,
``sweeps.objective.fit_within_budget``). The main job of 2026-12-24 had six of 15 schedules cut by the cap at
90-97%: each was planned on a step rate measured while the other worker was not training, then trained beside
it. A run whose first steps cost more than the plan's slack allows is abandoned and trained again on the rate it
met, in the seconds left, so the schedule finishes. The next main job had the reverse: HL's runs finished in
254-308 s of the 384-399 s they were given (steps 13-27% cheaper than measured), so a run whose steps cost less
than ``REPLAN_FASTER`` of the plan is planned again too, with more steps; each new run is checked again, up to
``MAX_REPLANS`` new plans."""

from __future__ import annotations

import time
from datetime import timedelta

import pytest
import pytorch_lightning as pl

from configs import Budget, load_config
from sweeps.compare import (
    MAX_REPLANS,
    REPLAN_FASTER,
    REPLAN_MIN_STEPS,
    SAFETY,
    CellPlan,
    first_phase_end,
    plan_check,
    replan,
    spend,
)
from training.interrupt import RunAbandoned


def _toy(steps: int = 400):
    return load_config("toy/ssl", ["trainer.cpu_threads=1", f"trainer.max_steps={steps}",
                                   "trainer.log_every_steps=1000"])


def test_the_check_abandons_a_run_whose_steps_cost_more_than_planned_and_passes_one_within_its_slack(tmp_path):
    from sweeps.pruning import PlanCheck
    from training.fit import fit

    config = _toy()
    with pytest.raises(RunAbandoned, match="planned again") as raised:
        fit(config, tmp_path, tracking=None, progress=False, export=False,
            callbacks=[PlanCheck(at=50, planned=1e-7, limit=1 / SAFETY)])
    assert raised.value.details["step"] == 50 and raised.value.details["slowdown"] > 1e3
    with pytest.raises(RunAbandoned, match=r"planned again \(fewer steps\)"):
        fit(config, tmp_path, tracking=None, progress=False, export=False,
            callbacks=[PlanCheck(at=50, planned=1e-7, limit=1 / SAFETY, faster=REPLAN_FASTER)])
    with pytest.raises(RunAbandoned, match=r"planned again \(more steps\)") as raised:
        fit(config, tmp_path, tracking=None, progress=False, export=False,
            callbacks=[PlanCheck(at=50, planned=10.0, limit=1 / SAFETY, faster=REPLAN_FASTER)])
    assert raised.value.details["slowdown"] < 1e-2
    check = PlanCheck(at=50, planned=10.0, limit=1 / SAFETY)  # no lower bound given: none
    result = fit(config, tmp_path, tracking=None, progress=False, export=False, callbacks=[check])
    assert result.steps == 400 and result.stopped_early is None and check.slowdown < 1e-2
    with pytest.raises(ValueError, match="after its warm-up"):
        PlanCheck(at=5, planned=1.0, limit=1.1)
    with pytest.raises(ValueError, match="bracket the plan"):
        PlanCheck(at=50, planned=1.0, limit=1.1, faster=1.2)


class _Paced(pl.Callback):
    """Each step ends ``pace`` seconds after the one before (its own work, validation included, inside them)."""

    def __init__(self, pace: float):
        self.pace, self.last = pace, None

    def on_train_batch_end(self, *args):
        if self.last is not None:
            time.sleep(max(0.0, self.last + self.pace - time.perf_counter()))
        self.last = time.perf_counter()


def _plan(config, steps: int, per_step: float, first: float, seconds: float) -> CellPlan:
    from sweeps.compare import _scaled

    params = {"budget.mode": "seconds", "budget.steps": str(steps), "budget.seconds_per_step": f"{per_step:.6f}"}
    return CellPlan(_scaled(config, steps), params, timedelta(seconds=seconds), config, first)


def test_a_new_plan_charges_the_spent_seconds_and_keeps_the_schedule_shape():
    hl = load_config("intersection/hl-fast")
    plan = _plan(hl, 20_000, per_step=0.02, first=0.015, seconds=400.0)
    check = plan_check(plan)
    assert check.at == 800 and check.at < first_phase_end(plan.config) and check.planned == 0.015  # 4% of 20 000
    again = replan(plan, slowdown=1.5, spent_seconds=20.0)
    assert again.config.trainer.max_steps == int(SAFETY * 380.0 / 0.03)
    assert again.max_time == timedelta(seconds=380.0) and again.replanned and again.replans == 1
    assert plan_check(again).planned == 0.0225  # the new run is checked again, against its own plan
    # the phases in proportion: HL's supervised share and time window, rescaled from the preset again
    share = hl.method.supervised_steps / hl.trainer.max_steps
    assert again.config.method.supervised_steps / again.config.trainer.max_steps == pytest.approx(share, abs=1e-3)
    window = again.config.data.time_window
    assert window.start_step == again.config.method.supervised_steps
    assert window.growth_steps / again.config.trainer.max_steps == pytest.approx(
        hl.data.time_window.growth_steps / hl.trainer.max_steps, abs=1e-3)
    assert again.params["budget.replanned_from_steps"] == "20000" and again.params["budget.replans"] == "1"
    assert again.params["budget.replan_slowdown"] == "1.500" and again.params["budget.replan_spent_seconds"] == "20.00"
    assert again.params["budget.seconds_per_step"] == "0.030000" and again.first_phase_seconds_per_step == 0.0225
    # faster than planned: planned up in what is left, and the record adds up over the new plans
    up = replan(again, slowdown=0.5, spent_seconds=10.0)
    assert up.config.trainer.max_steps == int(SAFETY * 370.0 / 0.015) > again.config.trainer.max_steps
    assert up.max_time == timedelta(seconds=370.0) and up.replans == 2 and up.params["budget.replans"] == "2"
    assert up.params["budget.replanned_from_steps"] == "20000"  # the first plan's, not the second's
    assert up.params["budget.replan_slowdown"] == "0.750" and up.params["budget.replan_spent_seconds"] == "30.00"
    assert up.config.method.supervised_steps / up.config.trainer.max_steps == pytest.approx(share, abs=1e-3)
    assert MAX_REPLANS == 2 and plan_check(up) is None  # the last new plan has only its cap
    # a run too short to be checked inside its first phase is left to its cap
    assert plan_check(_plan(hl, 2 * REPLAN_MIN_STEPS, 0.02, 0.015, 10.0)) is None
    assert plan_check(CellPlan(plan.config, plan.params, None)) is None  # not a seconds budget


@pytest.mark.parametrize("preset", ["intersection/ssl-fast", "intersection/vh-450s"])
def test_the_check_times_only_steps_of_the_open_window_it_was_measured_on(preset):
    """SSL and VH open with boundary-only steps (every collocation point at t = T, values only: about half the
    cost). Their step rate is measured with the window open, so the check times steps after it opens: timing from
    step 5 read SSL's runs as 0.52-0.61x of their plan and planned them up by ~1.8x, and the cap would have cut
    them (the main job, 2026-12-24)."""
    from sweeps.compare import boundary_only_steps

    config = load_config(preset)
    plan = _plan(config, 15_000, per_step=0.03, first=0.03, seconds=400.0)
    window = plan.config.data.time_window
    assert window.start_step > 0 and boundary_only_steps(plan.config) == window.start_step + 1
    assert window.value_at(window.start_step) == 0 < window.value_at(window.start_step + 1)
    check = plan_check(plan)
    assert check.warmup == window.start_step + 1 + 5  # its first timed step has the window open
    assert check.at - (window.start_step + 1) == 600  # 4% of 15 000 timed steps, as for a run with no opening
    assert check.planned == 0.03
    # HL's and PR's opening phases are measured apart: their check stays inside them, from step 5
    for other in ("intersection/hl-450s", "intersection/pr-pno-fast"):
        assert boundary_only_steps(load_config(other)) == 0
        assert plan_check(_plan(load_config(other), 15_000, 0.03, 0.02, 400.0)).warmup == 5


@pytest.mark.slow
def test_a_run_slowed_after_its_measurement_is_trained_again_and_finishes_its_schedule(tmp_path):
    """The step rate measured as usual; then every step of the run is paced to 20 ms of wall-clock (several times
    its ~3 ms), as a step whose core another process took is. A pace, not a fixed wait or CPU load beside it: the
    share of a core a step gets depends on what else the machine runs (under xdist another test's), and a fixed
    10 ms wait on top of a contended ~3 ms step still varied by 17% between the two attempts (CI failed); a pace
    absorbs that variation, so the rate the first attempt meets is the rate the second gets. The first attempt is
    abandoned at its check (KILLED in MLflow, tagged), the second is planned on the rate it met, in the seconds
    left, and finishes every step of its schedule."""
    from mlflow.tracking import MlflowClient

    from sweeps.objective import fit_within_budget
    from training.fit import Tracking, fit

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    # the store's tables made before the run, its artifacts in the test's directory (not ./mlruns of the checkout)
    MlflowClient(tracking_uri=uri).create_experiment("replan", artifact_location=(tmp_path / "artifacts").as_uri())
    plan = spend(_toy(10_000), Budget(seconds=20), tmp_path)
    assert plan_check(plan) is not None
    runs = []

    def train(plan):
        tracking = Tracking(uri=uri, experiment="replan", params=plan.params, on_run=runs.append)
        return fit(plan.config, tmp_path, tracking=tracking, max_time=plan.max_time, progress=False,
                   callbacks=[_Paced(0.02), *(c for c in (plan_check(plan),) if c)])

    result, later = fit_within_budget(train, plan)
    # a step's own work can outgrow the pace on a machine this loaded (under xdist, beside a comparison's two
    # workers): the new run's check then meets that and plans once more, as it should, up to MAX_REPLANS
    *abandoned, kept = runs
    client = MlflowClient(tracking_uri=uri)
    assert 1 <= len(abandoned) == later.replans <= MAX_REPLANS
    assert all(client.get_run(r).info.status == "KILLED" for r in abandoned)
    assert "planned again (fewer steps)" in client.get_run(abandoned[0]).data.tags["nashlab.abandoned"]
    final = client.get_run(kept)
    assert final.info.status == "FINISHED" and "nashlab.stopped_early" not in final.data.tags
    assert later.replanned and float(later.params["budget.replan_slowdown"]) > 1 / SAFETY
    assert 0 < float(later.params["budget.replan_spent_seconds"]) < float(plan.params["budget.training_seconds"])
    assert result.stopped_early is None
    assert result.steps == later.config.trainer.max_steps < plan.config.trainer.max_steps
    assert final.data.params["budget.replanned_from_steps"] == plan.params["budget.steps"]


@pytest.mark.slow
def test_a_run_faster_than_its_measurement_is_trained_again_on_more_steps_and_spends_its_budget(tmp_path):
    """The reverse: a plan made on 60 ms a step (a busy machine at the measurement) whose run is paced to 20 ms
    (the machine free again). The first attempt is abandoned at its check as too fast, the new plan schedules
    over twice the steps in the seconds left (less the first attempt's ~2 s at 100 steps and its setup), its own
    check passes (the rate it planned on is the rate it gets), and it finishes every step of its longer schedule
    inside the budget."""
    from mlflow.tracking import MlflowClient

    from sweeps.compare import _scaled
    from sweeps.objective import fit_within_budget
    from training.fit import Tracking, fit

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    MlflowClient(tracking_uri=uri).create_experiment("replan", artifact_location=(tmp_path / "artifacts").as_uri())
    base, seconds, measured = _toy(10_000), 20.0, 0.06
    steps = int(SAFETY * seconds / measured)
    params = {"budget.mode": "seconds", "budget.steps": str(steps), "budget.seconds_per_step": f"{measured:.6f}",
              "budget.training_seconds": f"{seconds:.2f}"}
    plan = CellPlan(_scaled(base, steps), params, timedelta(seconds=seconds), base, measured)
    runs, checks = [], []

    def train(plan):
        tracking = Tracking(uri=uri, experiment="replan", params=plan.params, on_run=runs.append)
        check = plan_check(plan)
        checks.append(check)
        return fit(plan.config, tmp_path, tracking=tracking, max_time=plan.max_time, progress=False,
                   callbacks=[_Paced(0.02), *(c for c in (check,) if c)])

    result, later = fit_within_budget(train, plan)
    *abandoned, kept = runs  # one new plan, or two where a step outgrew the pace (see the test above)
    client = MlflowClient(tracking_uri=uri)
    assert 1 <= len(abandoned) == later.replans <= MAX_REPLANS
    assert all(client.get_run(r).info.status == "KILLED" for r in abandoned)
    assert "planned again (more steps)" in client.get_run(abandoned[0]).data.tags["nashlab.abandoned"]
    assert checks[0].slowdown < REPLAN_FASTER
    assert checks[-1] is None or REPLAN_FASTER <= checks[-1].slowdown <= 1 / SAFETY  # the kept run's check passed
    final = client.get_run(kept)
    assert final.info.status == "FINISHED" and "nashlab.stopped_early" not in final.data.tags
    assert float(later.params["budget.replan_slowdown"]) < REPLAN_FASTER
    assert result.stopped_early is None
    assert result.steps == later.config.trainer.max_steps > 1.5 * plan.config.trainer.max_steps
    assert final.data.params["budget.replanned_from_steps"] == str(steps)
