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


class PlanCheck(StepTimer):
    """The check of a wall-clock budget's plan inside its run: at step ``at`` (inside the run's first phase) the
    steps since ``warmup`` are compared with ``planned``, the seconds a step of that phase was measured to cost
    before the run. Slower by more than ``limit`` (the plan's slack, ``1 / SAFETY``: the schedule could not finish
    inside the cap), or faster than ``faster`` of the plan (the schedule would leave much of the budget unused),
    raises :class:`~training.interrupt.RunAbandoned` with the ratio in :attr:`slowdown`, so that the caller plans
    the steps again on the rate the run really gets (a neighbour that started training after the measurement,
    or stopped) instead of letting the cap cut the schedule or the budget go unspent."""

    def __init__(self, at: int, planned: float, limit: float, faster: float = 0.0, warmup: int = 5):
        if not warmup < at:
            raise ValueError(f"the plan check's step ({at}) must come after its warm-up ({warmup})")
        if not 0 <= faster < 1 < limit:
            raise ValueError(f"the plan check's bounds must bracket the plan: 0 <= faster ({faster:g}) < 1 < "
                             f"limit ({limit:g})")
        super().__init__(warmup=warmup)
        self.at, self.planned, self.limit, self.faster = at, planned, limit, faster
        self.slowdown: float | None = None  # measured / planned at step ``at``

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        from training.interrupt import RunAbandoned

        super().on_train_batch_end(trainer, pl_module, outputs, batch, batch_idx)
        if trainer.global_step != self.at or not self.seconds_per_step:
            return
        self.slowdown = self.seconds_per_step / self.planned
        if self.slowdown > self.limit or self.slowdown < self.faster:
            way = "fewer" if self.slowdown > self.limit else "more"
            raise RunAbandoned(f"at step {self.at} a step cost {1e3 * self.seconds_per_step:.1f} ms against the "
                               f"{1e3 * self.planned:.1f} ms planned ({self.slowdown:.2f}x): planned again "
                               f"({way} steps)", slowdown=self.slowdown, step=self.at)
