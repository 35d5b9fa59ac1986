"""Optuna pruning and step-rate measurement as small Lightning callbacks on ``pytorch_lightning``.

optuna-integration's pruning callback imports ``lightning.pytorch``, a different namespace from the
``pytorch_lightning`` nashlab trains with, so it is never called there; this one is.
"""

from __future__ import annotations

import math
import time

import pytorch_lightning as pl


class OptunaPruning(pl.Callback):
    """Report ``metric`` to the trial after each validation; raise ``optuna.TrialPruned`` when told to.

    The first ``warmup_reports`` reports are never pruned on (early validation values say little)."""

    def __init__(self, trial, metric: str = "val/value_mae", warmup_reports: int = 1):
        self.trial, self.metric, self.warmup_reports = trial, metric, warmup_reports
        self.reports = 0

    def on_validation_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        import optuna

        value = trainer.callback_metrics.get(self.metric)
        if value is None:
            return
        value = float(value)
        if not math.isfinite(value):
            raise optuna.TrialPruned(f"{self.metric} is {value} at step {trainer.global_step}")
        from sweeps.study import durable

        durable(lambda: self.trial.report(value, step=trainer.global_step), "reporting to the pruner")
        self.reports += 1
        if self.reports > self.warmup_reports and durable(self.trial.should_prune, "asking the pruner"):
            raise optuna.TrialPruned(f"pruned at step {trainer.global_step}: {self.metric} = {value:.4g}")


class StepTimer(pl.Callback):
    """Wall-clock seconds per training step, measured after ``warmup`` steps (for converting seconds to steps),
    with the process's CPU seconds over the same steps and the intra-op threads the steps ran with: a step
    whose process waited for a core shows as wall-clock the CPU did not spend (:attr:`utilisation`)."""

    def __init__(self, warmup: int = 10):
        self.warmup = warmup
        self.t0: float | None = None
        self.cpu0 = 0.0
        self.step0 = 0
        self.seconds_per_step: float | None = None
        self.cpu_seconds_per_step: float | None = None
        self.threads = 1

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        import torch

        step = trainer.global_step
        if step == self.warmup:
            self.t0, self.cpu0, self.step0 = time.perf_counter(), time.process_time(), step
            self.threads = torch.get_num_threads()
        elif self.t0 is not None and step > self.step0:
            self.seconds_per_step = (time.perf_counter() - self.t0) / (step - self.step0)
            self.cpu_seconds_per_step = (time.process_time() - self.cpu0) / (step - self.step0)

    @property
    def utilisation(self) -> float | None:
        """CPU seconds the process spent per wall-clock second per intra-op thread over the timed steps: about 1
        for a one-thread run that had its core, well below 1 for one that shared it; None before a timed step."""
        if not self.seconds_per_step or self.cpu_seconds_per_step is None:
            return None
        return self.cpu_seconds_per_step / (self.seconds_per_step * self.threads)


class PoolTimer(pl.Callback):
    """Wall-clock seconds of one rebuild of the adaptive collocation pool (``data.adaptive``): scoring
    ``pool_points`` candidates with the learner, timed once at step ``at`` on the training device (the second
    of two scorings, after a warm-up one), with a generator of its own so the run's batches are untouched.
    ``seconds`` stays None without ``data.adaptive`` or when step ``at`` draws no collocation points."""

    def __init__(self, at: int = 10):
        self.at = at
        self.seconds: float | None = None

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        import torch

        datamodule, step = trainer.datamodule, trainer.global_step
        settings = pl_module.config.data.adaptive
        if step != self.at or settings is None or "collocation" not in pl_module.batch_keys(step):
            return
        device = pl_module.device
        generator = torch.Generator(device=device).manual_seed(0)
        candidates = datamodule.uniform_collocation(settings.pool_points, 0, 1.0, generator, device)
        for _ in range(2):
            started = time.perf_counter()
            float(pl_module.collocation_scores(candidates, step).sum())  # waits for the device
            self.seconds = time.perf_counter() - started


def reschedule(trainer, learner, steps: int) -> None:
    """Train on from the trainer's current step to ``steps`` with the rest of the learner's schedule stretched or
    squeezed to fit (:func:`configs.budget.stretch_rest`): the learner, the datamodule and the loop go on with the
    new config, and later checkpoints record it."""
    from configs.budget import stretch_rest

    config = stretch_rest(learner.config, trainer.global_step, steps)
    learner.reschedule(config)
    trainer.datamodule.config = config
    trainer.fit_loop.epoch_loop.max_steps = steps


class ElasticPlan(pl.Callback):
    """A wall-clock budget's plan re-made in flight. The run is priced by ``cost`` (a
    :class:`~configs.budget.PlannedCost`: seconds a step of each phase was measured to cost before the run) and
    must end inside ``seconds`` (the cap, counted from the start of training as Lightning's own timer counts it).
    From step ``warmup`` on, every ``every`` steps it compares the wall-clock of its last two stretches of
    ``every`` steps (validations and checkpoints included) with their price: ``slowdown``, above 1 slower than
    planned. The schedule left (schedule step ``s`` to its end) then costs ``slowdown`` times its price; when the
    seconds until ``target`` of ``seconds`` buy more than ``tolerance`` more or fewer steps than the run has left,
    the rest of the schedule is stretched or squeezed to them (:func:`configs.budget.stretch_rest`, at most the
    factors ``limits`` of the steps left at once: :func:`~configs.budget.replanned_steps`, :func:`reschedule`), the
    steps trained keeping what they read. No check after ``until`` of the schedule. :attr:`history`
    holds each re-plan: ``(step, steps before, steps after, slowdown)``.

    A budgeted run is never resumed (a comparison's killed cell trains again from step 0), so the checks' timing
    is not in the checkpoint; the schedule they left is (the learner's config)."""

    def __init__(self, cost, seconds: float, *, warmup: int, every: int, target: float, tolerance: float,
                 until: float, limits: tuple[float, float]):
        if every < 1 or warmup < 0 or not 0 < target <= 1 or not 0 < until < 1 or not limits[0] < 1 < limits[1]:
            raise ValueError(f"the elastic plan's settings are inconsistent: every={every}, warmup={warmup}, "
                             f"target={target}, until={until}, limits={limits}")
        self.cost, self.seconds, self.warmup, self.every = cost, seconds, warmup, every
        self.target, self.tolerance, self.until, self.limits = target, tolerance, until, limits
        self.history: list[tuple[int, int, int, float]] = []
        self.slowdown: float | None = None  # at the last check
        self._started = 0.0
        self._priced = 0.0  # seconds the plan priced the steps since the warm-up at
        self._marks: list[tuple[float, float]] = []  # (wall-clock, priced) at the warm-up and at each check

    def on_train_start(self, trainer, pl_module) -> None:
        self._started = time.perf_counter()

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        step, now = trainer.global_step, time.perf_counter()
        clock = pl_module.config.trainer
        if step > self.warmup:
            self._priced += self.cost.of(clock.schedule_step(step - 1))  # the step just trained
        if step == self.warmup:
            self._marks = [(now, 0.0)]
        if step <= self.warmup or (step - self.warmup) % self.every:
            return
        self._marks.append((now, self._priced))
        then, priced_then = self._marks[max(0, len(self._marks) - 3)]  # the last two stretches
        self.slowdown = (now - then) / max(self._priced - priced_then, 1e-12)
        if step > self.until * clock.max_steps:
            return
        from configs.budget import replanned_steps

        steps = replanned_steps(self.cost, self.slowdown, self.target * self.seconds - (now - self._started), step,
                                clock.schedule_step(step), clock.schedule_steps, clock.max_steps, self.tolerance,
                                self.limits)
        if steps is not None:
            self.history.append((step, clock.max_steps, steps, self.slowdown))
            reschedule(trainer, pl_module, steps)

    def record(self) -> dict[str, str]:
        """The re-plans as ``budget.*`` params (none made: only ``budget.replans`` 0)."""
        if not self.history:
            return {"budget.replans": "0"}
        return {"budget.replans": str(len(self.history)), "budget.replanned_to_steps": str(self.history[-1][2]),
                "budget.replan_slowdown": f"{self.history[-1][3]:.3f}",
                "budget.replan_history": "; ".join(f"{at}: {old}->{new} ({slow:.2f}x)"
                                                   for at, old, new, slow in self.history)[:500]}
