"""The mechanics every learning method shares, as a LightningModule.

A method subclass says only which batch keys it needs at a step (:meth:`ValueLearner.batch_keys`) and
which named loss terms it forms from them (:meth:`ValueLearner.loss_terms`). This base

* divides each term by its normaliser at the current step (``method.normalisers.<term>``, a schedule) and
  sums them: ``loss = sum_k term_k / normaliser_k(step)``;
* logs every term, the total, the time window (in seconds of time to go), the hardening gamma and the
  learning rate;
* reads every schedule at the schedule step (:attr:`ValueLearner.schedule_step`: the global step, or the
  global step through ``trainer.schedule_clock`` after a wall-clock budget's re-plan);
* builds Adam with the learning-rate schedule (a ``LambdaLR`` stepped every optimiser step, so the rate is
  ``optimiser.learning_rate.value_at(step)``); Adam is torch's fused implementation (one kernel over
  every parameter instead of about ten per parameter: 0.2-0.25 ms less a step on one CPU thread,
  ``bench/step_breakdown.py``; its updates differ from the for-loop one's in the last bit);
* scores collocation candidates for residual-adaptive sampling (:meth:`ValueLearner.collocation_scores`,
  handed to the datamodule with every batch);
* validates with gradients enabled (the Trainer must run with ``inference_mode=False``): value MAE, median
  absolute value error and costate MAE on held-out ground truth (physical units), and HJI residual
  statistics on fixed collocation points.

The module's hyper-parameters are the whole config, so a checkpoint alone rebuilds it.
"""

from __future__ import annotations

import pytorch_lightning as pl
import torch

from modules import losses
from modules.problems import Evaluation, build_problem

VALIDATION_CHUNK = 32768


class ValueLearner(pl.LightningModule):
    def __init__(self, config, game=None):
        super().__init__()
        if isinstance(config, dict):  # from a checkpoint's hyper-parameters
            from configs.loader import validate

            config = validate(config)
        self.config = config
        # logger=False: training.tracking logs every config field once, flattened (network.width), itself
        self.save_hyperparameters({"config": config.model_dump(mode="json")}, logger=False)
        self.problem = build_problem(config, game)

    # ---------------------------------------------------------------- what a method states
    # Each method defines
    #   batch_keys(step) -> tuple[str, ...]: the batch entries it needs at `step`, from "supervised"
    #       (ground-truth points) and "collocation" (points of the time window);
    #   loss_terms(batch, step) -> dict[str, Tensor]: its named terms at `step`, from loss_value,
    #       loss_costate, loss_boundary, loss_hji (each divided by method.normalisers.<term> here).

    def hardening_gamma(self, step: int) -> float | None:
        """Penalty shape for the running loss at ``step``; None = the game's own."""
        return None

    # ------------------------------------------------------------------- shared term recipes
    def supervised_terms(self, points: dict, evaluation: Evaluation) -> dict[str, torch.Tensor]:
        """``loss_value`` and ``loss_costate`` of ground-truth points."""
        return {
            "loss_value": losses.loss_value(evaluation.value, self.problem.value_target(points)),
            "loss_costate": losses.loss_costate(evaluation.costate, self.problem.costate_target(points)),
        }

    def boundary_term(self, points: dict, value: torch.Tensor) -> torch.Tensor:
        """``loss_boundary`` over the rows of ``points`` that sit at the terminal time."""
        mask = self.problem.boundary_mask(points)
        target = self.problem.boundary_target({k: v[mask] for k, v in points.items()})
        return losses.loss_boundary(value[mask], target, self.config.method.boundary_norm)

    def hji_term(self, points: dict, evaluation: Evaluation, step: int) -> torch.Tensor:
        """``loss_hji`` over every row of ``points``."""
        return losses.loss_hji(self.problem.residual(points, evaluation, self.hardening_gamma(step)))

    def physics_terms(self, points: dict, step: int) -> dict[str, torch.Tensor]:
        """``loss_boundary`` on the rows of ``points`` at the terminal time and ``loss_hji`` on all of them; while
        every point sits at the terminal time (a boundary-only pre-training, the first curriculum step) only
        the boundary term, and only values are evaluated."""
        if self.all_terminal(step):
            return {"loss_boundary": self.boundary_term(points, self.problem.values(points))}
        evaluation = self.problem.evaluate(points)
        return {"loss_boundary": self.boundary_term(points, evaluation.value),
                "loss_hji": self.hji_term(points, evaluation, step)}

    def all_terminal(self, step: int) -> bool:
        """Whether every collocation point of ``step`` sits at the terminal time (pre-training)."""
        data = self.config.data
        return data.time_window.value_at(step) == 0 or data.terminal_points == data.collocation_points

    def collocation_scores(self, points: dict, step: int) -> torch.Tensor:
        """``|residual|`` summed over players at each of ``points``, ``[N]``, at ``step``'s penalty shape: what
        the adaptive collocation pool (``data.adaptive``) draws in proportion to. In chunks, on the points'
        device, keeping no graph (no parameter gradient is touched)."""
        gamma, scores = self.hardening_gamma(step), []
        with torch.enable_grad():
            for chunk in _chunks(points):
                evaluation = self.problem.evaluate(chunk, create_graph=False)
                scores.append(self.problem.residual(chunk, evaluation, gamma).detach().abs().sum(dim=-1))
        return torch.cat(scores)

    # ------------------------------------------------------------------------- mechanics
    def normaliser(self, term: str, step: int) -> float:
        return getattr(self.config.method.normalisers, term.removeprefix("loss_")).value_at(step)

    def total_loss(self, terms: dict[str, torch.Tensor], step: int) -> torch.Tensor:
        """The loss of a step: every term divided by its normaliser at ``step``, summed."""
        return sum(term / self.normaliser(name, step) for name, term in terms.items())

    @property
    def schedule_step(self) -> int:
        """The step the schedules are read at now: the global step through ``trainer.schedule_clock``."""
        return self.config.trainer.schedule_step(self.global_step)

    def reschedule(self, config) -> None:
        """Train on from here with ``config``, the same run but for ``trainer.max_steps`` and
        ``trainer.schedule_clock`` (a wall-clock budget's in-flight re-plan); later checkpoints record it."""
        self.config = config
        self.hparams["config"] = config.model_dump(mode="json")

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        step = self.schedule_step
        terms = self.loss_terms(batch, step)
        loss = self.total_loss(terms, step)
        if (self.global_step + 1) % self.config.trainer.log_every_steps == 0:  # what Lightning writes; self.log is slow
            metrics = self.step_metrics(step, loss, terms)
            self.log("train/loss", metrics.pop("train/loss"), prog_bar=True, batch_size=1)
            self.log_dict(metrics, batch_size=1)
        return loss

    def step_metrics(self, step: int, loss: torch.Tensor, terms: dict[str, torch.Tensor]) -> dict:
        """The total, every term, the time window (seconds of time to go), gamma and the learning rate."""
        metrics = {"train/loss": loss.detach(), **{f"train/{name}": term.detach() for name, term in terms.items()}}
        if "collocation" in self.batch_keys(step):
            metrics["train/time_window"] = self.config.data.time_window.value_at(step) * self.problem.horizon
        gamma = self.hardening_gamma(step)
        if gamma is not None:
            metrics["train/hardening_gamma"] = gamma
        metrics["train/lr"] = self.config.optimiser.learning_rate.value_at(step)
        return metrics

    def configure_optimizers(self):
        opt = self.config.optimiser
        optimiser = torch.optim.Adam(self.parameters(), lr=1.0, betas=opt.betas, eps=opt.eps,
                                     weight_decay=opt.weight_decay, fused=True)
        learning_rate = opt.learning_rate  # base lr 1.0 times the schedule: lr = value_at(schedule step)
        # the clock is read when each step's rate is set: a re-plan (reschedule) changes it mid-run
        schedule = torch.optim.lr_scheduler.LambdaLR(
            optimiser, lambda step: learning_rate.value_at(self.config.trainer.schedule_step(step)))
        return {"optimizer": optimiser, "lr_scheduler": {"scheduler": schedule, "interval": "step"}}

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        with torch.enable_grad():
            self.log_dict(self.validation_metrics(batch), batch_size=1)

    def validation_metrics(self, batch: dict) -> dict[str, float]:
        """Physical-unit errors on ``batch["trajectories"]`` and residual statistics on ``batch["collocation"]``."""
        scale, metrics = self.problem.output_scale, {}
        if "trajectories" in batch:
            value_errors, costate_errors = [], []
            for points in _chunks(batch["trajectories"]):
                evaluation = self.problem.evaluate(points, create_graph=False)
                value_errors.append((evaluation.value.detach() / scale - points["value"]).abs().flatten())
                costate_errors.append((evaluation.costate.detach() / scale - points["costate"]).abs().flatten())
            value_errors, costate_errors = torch.cat(value_errors), torch.cat(costate_errors)
            metrics["val/value_mae"] = value_errors.mean()
            metrics["val/value_median_abs_error"] = value_errors.median()
            metrics["val/costate_mae"] = costate_errors.mean()
        if "collocation" in batch:
            residuals, gamma = [], self.hardening_gamma(self.schedule_step)
            for points in _chunks(batch["collocation"]):
                evaluation = self.problem.evaluate(points, create_graph=False)
                residuals.append(self.problem.residual(points, evaluation, gamma).detach().abs().flatten() / scale)
            residuals = torch.cat(residuals)
            metrics["val/hji_residual_mean_abs"] = residuals.mean()
            metrics["val/hji_residual_median_abs"] = residuals.median()
            metrics["val/hji_residual_max_abs"] = residuals.max()
        return metrics


def _chunks(points: dict, size: int = VALIDATION_CHUNK):
    n = next(iter(points.values())).shape[0]
    for start in range(0, n, size):
        yield {k: v[start:start + size] for k, v in points.items()}
