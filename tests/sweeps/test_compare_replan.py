"""A seconds budget's plan checked inside its run (``sweeps.compare.plan_check``, ``replan``,
``sweeps.objective.fit_within_budget``). The main job of 2026-12-24 had six of 15 schedules cut by the cap at
90-97%: each was planned on a step rate measured while the other worker was not training, then trained beside
it. A run whose first steps cost more than the plan's slack allows is abandoned and trained again on the rate it
met, in the seconds left, so the schedule finishes."""

from __future__ import annotations

from datetime import timedelta

import pytest

from configs import Budget, load_config
from sweeps.compare import REPLAN_MIN_STEPS, SAFETY, CellPlan, first_phase_end, plan_check, replan, spend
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
    check = PlanCheck(at=50, planned=10.0, limit=1 / SAFETY)
    result = fit(config, tmp_path, tracking=None, progress=False, export=False, callbacks=[check])
    assert result.steps == 400 and result.stopped_early is None and check.slowdown < 1e-2
    with pytest.raises(ValueError, match="after its warm-up"):
        PlanCheck(at=5, planned=1.0, limit=1.1)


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
    assert again.max_time == timedelta(seconds=380.0) and again.replanned and plan_check(again) is None
    # the phases in proportion: HL's supervised share and time window, rescaled from the preset again
    share = hl.method.supervised_steps / hl.trainer.max_steps
    assert again.config.method.supervised_steps / again.config.trainer.max_steps == pytest.approx(share, abs=1e-3)
    window = again.config.data.time_window
    assert window.start_step == again.config.method.supervised_steps
    assert window.growth_steps / again.config.trainer.max_steps == pytest.approx(
        hl.data.time_window.growth_steps / hl.trainer.max_steps, abs=1e-3)
    assert again.params["budget.replanned_from_steps"] == "20000"
    assert again.params["budget.replan_slowdown"] == "1.500" and again.params["budget.replan_spent_seconds"] == "20.00"
    assert again.params["budget.seconds_per_step"] == "0.030000" and again.first_phase_seconds_per_step == 0.0225
    # a run too short to be checked inside its first phase is left to its cap
    assert plan_check(_plan(hl, 2 * REPLAN_MIN_STEPS, 0.02, 0.015, 10.0)) is None
    assert plan_check(CellPlan(plan.config, plan.params, None)) is None  # not a seconds budget


@pytest.mark.slow
def test_a_run_slowed_after_its_measurement_is_trained_again_and_finishes_its_schedule(tmp_path):
    """The step rate measured as usual; then every step of the run is paced to 20 ms of wall-clock (several times
    its ~3 ms), as a step whose core another process took is. A pace, not a fixed wait or CPU load beside it: the
    share of a core a step gets depends on what else the machine runs (under xdist another test's), and a fixed
    10 ms wait on top of a contended ~3 ms step still varied by 17% between the two attempts (CI failed); a pace
    absorbs that variation, so the rate the first attempt meets is the rate the second gets. The first attempt is
    abandoned at its check (KILLED in MLflow, tagged), the second is planned on the rate it met, in the seconds
    left, and finishes every step of its schedule."""
    import time as clock

    import pytorch_lightning as pl
    from mlflow.tracking import MlflowClient

    from sweeps.objective import fit_within_budget
    from training.fit import Tracking, fit

    class Paced(pl.Callback):
        """Each step ends PACE seconds after the one before (its own work, validation included, inside them)."""
        PACE = 0.02

        def __init__(self):
            self.last = None

        def on_train_batch_end(self, *args):
            if self.last is not None:
                clock.sleep(max(0.0, self.last + self.PACE - clock.perf_counter()))
            self.last = clock.perf_counter()

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    # the store's tables made before the run, its artifacts in the test's directory (not ./mlruns of the checkout)
    MlflowClient(tracking_uri=uri).create_experiment("replan", artifact_location=(tmp_path / "artifacts").as_uri())
    plan = spend(_toy(10_000), Budget(seconds=20), tmp_path)
    assert plan_check(plan) is not None
    runs = []

    def train(plan):
        tracking = Tracking(uri=uri, experiment="replan", params=plan.params, on_run=runs.append)
        return fit(plan.config, tmp_path, tracking=tracking, max_time=plan.max_time, progress=False,
                   callbacks=[Paced(), *(c for c in (plan_check(plan),) if c)])

    result, later = fit_within_budget(train, plan)
    abandoned, kept = runs
    client = MlflowClient(tracking_uri=uri)
    assert client.get_run(abandoned).info.status == "KILLED"
    assert "planned again" in client.get_run(abandoned).data.tags["nashlab.abandoned"]
    final = client.get_run(kept)
    assert final.info.status == "FINISHED" and "nashlab.stopped_early" not in final.data.tags
    assert later.replanned and float(later.params["budget.replan_slowdown"]) > 1 / SAFETY
    assert 0 < float(later.params["budget.replan_spent_seconds"]) < float(plan.params["budget.training_seconds"])
    assert result.stopped_early is None
    assert result.steps == later.config.trainer.max_steps < plan.config.trainer.max_steps
    assert final.data.params["budget.replanned_from_steps"] == plan.params["budget.steps"]
