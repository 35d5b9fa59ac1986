"""Equal-budget comparisons: what each cell (method x types x seed) may spend, and on what.

Budget modes (``budget`` of a :class:`~configs.sweep_spec.ComparisonSpec`):

* ``seconds``: wall-clock per cell, **ground truth included** (the paper's sense). A method that trains on
  PMP trajectories (SL, HL) pays the recorded solver seconds of exactly the trajectories it uses, whether
  they were generated now or reused from the work directory, so a warm cache changes no result. It buys the
  largest ``n`` (at most the pool's size, and at most the preset's ``data.max_trajectories`` where it sets one)
  whose cost is at most ``ground_truth.max_share`` of the budget;
  methods without ground truth (SSL, VH) pay nothing. The rest, less the few seconds spent measuring the
  step rate and the fixed cost of a run around its steps (building it, the final validation, checkpoint,
  export and MLflow logging), trains: the trainer measures its own seconds per step on this machine (each
  phase of a hybrid run separately, a contended measurement taken again), schedules ``SAFETY`` of the steps
  that fit, rescales every schedule of the preset to them, and caps the run at the remaining seconds (a cap
  that cuts the schedule is tagged on the run, ``nashlab.stopped_early``). With residual-adaptive collocation
  (``data.adaptive``) the rate adds one pool rebuild, timed separately, per ``refresh_steps`` steps of the
  collocation phase. What the steps then really cost is logged beside it (``timing/*`` metrics). The plan is
  re-made in flight (:func:`elastic_plan`, :class:`~sweeps.pruning.ElasticPlan`): every ``REPLAN_EVERY`` of
  its steps (at least ``REPLAN_MIN_STEPS``; after any boundary-only opening, :func:`boundary_only_steps`) the
  run compares what its last two stretches of steps cost with what the plan priced them at (each phase at its
  own measured rate, :class:`PlannedCost`), and where the seconds left at that rate buy more than
  ``REPLAN_TOLERANCE`` more or fewer steps than the schedule has left, it stretches or squeezes the rest of its
  schedule to them (:func:`configs.budget.stretch_rest`: every phase, window and ramp ahead in proportion, the
  steps trained untouched), planned to end at ``REPLAN_TARGET`` of the training seconds; no check after
  ``REPLAN_UNTIL`` of the schedule, and at most ``WARP_LIMITS`` of the steps left per re-plan. These VMs drift
  by 20-30% within minutes, so a run follows the machine it meets instead of one early reading: nothing is
  abandoned or trained twice. What changed is recorded on the run (``budget.replans``,
  ``budget.replanned_to_steps``, ``budget.replan_slowdown``, ``budget.replan_history``); the cap stays the
  last word (a cut is tagged).
* ``steps``: every cell trains that many gradient steps (schedules rescaled), ground truth free.
* ``points``: every cell sees that many points (steps = points / rows per step of its preset).

Everything decided here is recorded as ``budget.*`` params of the cell's MLflow run; the tables that read them
back (``cells.csv``, a sweep's ``runs.csv``) are :mod:`sweeps.tables`.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import time
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path

import numpy as np

from configs.budget import PlannedCost, scale_to_steps, steps_for_points
from configs.experiment import uses_collocation, uses_supervised
from configs.loader import load_config
from configs.schedules import TimeWindow
from configs.sweep_spec import ComparisonSpec, GroundTruthRule
from sweeps.data import trajectory_seconds

log = logging.getLogger(__name__)

#: share of the steps that fit the measured rate that is scheduled (validation and checkpoints cost time too)
SAFETY = 0.9
#: seconds a tracked run spends on MLflow beyond an untracked one (creating the run, params, artifacts)
TRACKING_SECONDS = 3.0
#: steps timed per measurement (after a few warm-up steps)
CALIBRATION_STEPS = 40
#: a one-thread measurement whose process had less of a core than this was contended: measured again
CONTENDED_UTILISATION = 0.8
#: measurements of a phase at most, the least contended kept
CALIBRATION_TRIES = 3
#: a seconds-budget run re-plans in flight every this share of its first plan's steps (at least REPLAN_MIN_STEPS)
REPLAN_EVERY = 0.05
REPLAN_MIN_STEPS = 100
#: ... when the seconds left buy more than this share more or fewer steps than its schedule has left
REPLAN_TOLERANCE = 0.03
#: ... planning the schedule's end at this share of the training seconds (validations are in the rate measured;
#: the rest is slack for the last stretch, after the last check)
REPLAN_TARGET = 0.97
#: ... and not after this share of its schedule
REPLAN_UNTIL = 0.9
#: the steps left change by at most these factors in one re-plan (one reading at most halves or doubles them)
WARP_LIMITS = (0.5, 2.0)


@dataclass(frozen=True)
class CellPlan:
    config: object  # ExperimentConfig, every schedule rescaled to the cell's steps
    params: dict[str, str]
    max_time: timedelta | None
    first_phase_seconds_per_step: float | None = None  # seconds mode: what a step of the run's first phase cost


def afford(seconds: list[float], budget_seconds: float, rule: GroundTruthRule) -> tuple[int, float]:
    """``(n, cost)``: the most trajectories (a prefix of the pool) whose solver seconds fit the rule."""
    cumulative = np.cumsum(seconds)
    n = int(np.searchsorted(cumulative, rule.max_share * budget_seconds, side="right"))
    if n < rule.min_trajectories:
        cost = float(cumulative[min(rule.min_trajectories, len(seconds)) - 1])
        raise ValueError(f"budget.seconds: {budget_seconds:g} s cannot pay for ground_truth.min_trajectories = "
                         f"{rule.min_trajectories} trajectories ({cost:.1f} s > {rule.max_share:g} of the budget); "
                         f"raise the budget or lower ground_truth.min_trajectories")
    return n, float(cumulative[n - 1])


def ground_truth_charge(config, budget, rule: GroundTruthRule, pool: str | None) -> tuple[int | None, float]:
    """``(n, seconds)``: the trajectories of ``pool`` that ``config``'s method buys under a seconds ``budget`` and
    what they cost (:func:`afford`); ``(None, 0.0)`` for a method without ground truth or another budget.

    A preset (or a sweep's sample) that sets ``data.max_trajectories`` buys at most that many, a prefix of the
    pool, and pays only for those: fewer trajectories leave more of the budget to train on, which is what a study
    of the ground truth's share weighs."""
    if budget.seconds is None or not uses_supervised(config.method) or not pool:
        return None, 0.0
    seconds = trajectory_seconds(Path(pool))
    cap = config.data.max_trajectories
    rule.refuse_cap(cap)
    if cap is not None:
        seconds = seconds[:cap]
    return afford(seconds, budget.seconds, rule)


def cell_config(spec: ComparisonSpec, cell: dict, datasets: dict[str, str], trajectories: int | None = None):
    """The cell's config before budgeting: the method's preset at the cell's type configuration (its types,
    output scale and normalisers), the method's overrides, seed and data."""
    method = next(m for m in spec.methods if m.label == cell["method"])
    types = cell["types"] or None
    preset = method.preset
    overrides = [f"{k}={json.dumps(v)}" for k, v in method.overrides.items()]
    key = types or "-"
    overrides += [f"trainer.seed={cell['seed']}", f"data.dataset={json.dumps(datasets['data/' + key])}"]
    validation = datasets.get(f"validation/{key}")
    if validation:
        overrides.append(f"data.validation_dataset={json.dumps(validation)}")
    if trajectories is not None:
        overrides.append(f"data.max_trajectories={trajectories}")
    config = load_config(preset, overrides, types=types)
    if config.game.name != spec.game:
        raise ValueError(f"methods.{method.label}.preset: {preset} is a {config.game.name} preset, the "
                         f"comparison's game is {spec.game}")
    return config


def _with(config, section: str, **fields):
    """``config`` with ``fields`` of its ``section`` replaced (no validation: a timing probe, never a run)."""
    return config.model_copy(update={section: getattr(config, section).model_copy(update=fields)})


def phase_variants(config) -> list[tuple[object, float]]:
    """What the step rate of ``config`` is timed on: ``(probe, weight)`` per phase whose steps cost differently,
    the weight the phase's share of the run. Each probe is the config at a length the timing fits in, with its
    HJI window open from step 0 (the boundary-only start is cheaper) and, for a method with phases, held in one
    of them: HL's supervised and hybrid phases (the hybrid one carries twice the rows); PR's terminal
    pre-training (no rollouts, every collocation point at t = T) and its rollout phase."""
    probe = scale_to_steps(config, max(config.trainer.max_steps, 10 * CALIBRATION_STEPS))
    if uses_collocation(config.method):
        probe = _with(probe, "data", time_window=TimeWindow(start_step=0, growth_steps=1))
    opening, last = _opening_phase(config), probe.trainer.max_steps - 1
    if opening is None:
        return [(probe, 1.0)]
    field, steps = opening
    share = steps / config.trainer.max_steps
    first, rest = _with(probe, "method", **{field: last}), _with(probe, "method", **{field: 0})
    if field == "pretrain_steps":  # PR's pre-training: every collocation point at t = T, no window
        first = _with(first, "data", time_window=TimeWindow(start_step=probe.trainer.max_steps, growth_steps=1))
    return [(first, share), (rest, 1.0 - share)]


def _opening_phase(config) -> tuple[str, int] | None:
    """The method field that ends the phase a run of ``config`` starts in, and its steps: HL's supervised steps
    (0 for a hybrid run without them), PR's terminal pre-training; None for a method of one phase."""
    method = config.method
    if method.name == "hybrid":
        return "supervised_steps", method.supervised_steps
    if method.name == "pontryagin" and method.pretrain_steps:
        return "pretrain_steps", method.pretrain_steps
    return None


@dataclass(frozen=True)
class StepRate:
    """A cell's measured step rate (:func:`measure_step_rate`)."""

    seconds_per_step: float  # phase-weighted
    first_phase_seconds_per_step: float  # the phase a run starts in (HL's supervised one, PR's pre-training)
    fixed_seconds: float  # a run around its steps: building the learner and data, final validation, export
    measuring_seconds: float  # what the measurement took, every try included
    utilisation: float  # the lowest over phases of the kept measurement's CPU / (wall x threads)
    tries: int  # measurements taken, over all phases
    contended: bool  # a kept measurement is still contended (one thread, utilisation < CONTENDED_UTILISATION)
    load_average: float  # the machine's one-minute load average when the measurement ended


def contended(utilisation: float | None, threads: int) -> bool:
    """Whether a measurement's process waited for its core: only decidable for one intra-op thread, where an
    idle machine gives a utilisation of about 1 (several threads rarely keep every core busy on small
    matrices, so a low reading there says nothing)."""
    return threads == 1 and utilisation is not None and utilisation < CONTENDED_UTILISATION


def measure_step_rate(config, workdir: Path) -> StepRate:
    """Measured seconds per step of ``config`` on this machine (phase-weighted for hybrid), the fixed seconds
    of a run around its steps (building the learner and data, the final validation, checkpoint and export),
    and the seconds the measurement took. A phase whose measurement was contended (another process took its
    core: a test suite or a solver starting beside it) is measured again, up to ``CALIBRATION_TRIES`` times,
    and its least contended measurement kept; one still contended is logged as a warning and recorded
    (``budget.calibration_contended``) rather than silently planning the run on a slow reading."""
    from sweeps.pruning import PoolTimer, StepTimer
    from training.fit import fit

    started = time.perf_counter()
    cost, fixed, lowest, tries, still_contended, first = 0.0, None, math.inf, 0, False, None
    for variant, weight in phase_variants(config):
        best = None
        for _ in range(CALIBRATION_TRIES):
            timer, pool = StepTimer(warmup=5), PoolTimer(at=CALIBRATION_STEPS + 5)
            t0 = time.perf_counter()
            fit(variant, workdir=workdir, tracking=None, stop_after_steps=CALIBRATION_STEPS + 5, progress=False,
                callbacks=[timer, pool], export=fixed is None)
            tries += 1
            per_step = timer.seconds_per_step or math.inf
            if fixed is None:  # less the pool timer's own two scorings
                fixed = max(0.0, time.perf_counter() - t0 - (CALIBRATION_STEPS + 5) * per_step
                            - 2 * (pool.seconds or 0))
            if pool.seconds is not None:  # the variant's steps draw collocation: a pool rebuild every refresh_steps
                every = variant.data.adaptive.refresh_steps
                timed = sum(1 for s in range(5, CALIBRATION_STEPS + 5) if s % every == 0)  # already in per_step
                per_step += pool.seconds * (1 / every - timed / CALIBRATION_STEPS)
            utilisation = timer.utilisation if timer.utilisation is not None else 1.0
            if best is None or utilisation > best[1]:
                best = (per_step, utilisation, timer.threads)
            if not contended(utilisation, timer.threads):
                break
        per_step, utilisation, threads = best
        if contended(utilisation, threads):
            still_contended = True
            log.warning("step rate measured on a contended machine: %.0f%% of a core after %d tries "
                        "(%.1f ms a step); the cell's steps follow this reading", 100 * utilisation,
                        CALIBRATION_TRIES, 1e3 * per_step)
        cost += weight * per_step
        lowest = min(lowest, utilisation)
        if first is None and weight > 0:
            first = per_step
    return StepRate(cost, first, fixed, time.perf_counter() - started, lowest, tries, still_contended,
                    os.getloadavg()[0])


def spend(config, budget, workdir: Path, charged: float = 0.0, trajectories: int | None = None) -> CellPlan:
    """``config`` rescaled to what ``budget`` buys, after ``charged`` seconds of ground truth (seconds mode)."""
    params = {"budget.mode": budget.mode}
    max_time = first_phase = None
    if budget.seconds is not None:
        rate = measure_step_rate(config, workdir)
        per_step, fixed, measuring = rate.seconds_per_step, rate.fixed_seconds, rate.measuring_seconds
        first_phase = rate.first_phase_seconds_per_step
        training = budget.seconds - charged - measuring - fixed - TRACKING_SECONDS
        steps = _steps_that_fit(training, per_step, f"budget.seconds: {budget.seconds:g} s")
        max_time = timedelta(seconds=training)
        params.update({"budget.total_seconds": f"{budget.seconds:g}", "budget.ground_truth_seconds": f"{charged:.2f}",
                       "budget.trajectories": str(trajectories or 0), "budget.measuring_seconds": f"{measuring:.2f}",
                       "budget.training_seconds": f"{training:.2f}", "budget.seconds_per_step": f"{per_step:.6f}",
                       "budget.fixed_seconds": f"{fixed + TRACKING_SECONDS:.2f}",
                       "budget.safety": f"{SAFETY:g}", "budget.calibration_utilisation": f"{rate.utilisation:.3f}",
                       "budget.calibration_tries": str(rate.tries),
                       "budget.calibration_contended": str(rate.contended).lower(),
                       "budget.load_average": f"{rate.load_average:.2f}"})
    elif budget.steps is not None:
        steps = budget.steps
    elif budget.preset:
        steps = config.trainer.max_steps
    else:
        steps = steps_for_points(config, budget.points)
        params["budget.points"] = str(budget.points)
    params["budget.steps"] = str(steps)
    return CellPlan(_scaled(config, steps), params, max_time, first_phase)


def _steps_that_fit(training: float, per_step: float, what: str) -> int:
    steps = int(SAFETY * training / per_step)
    if steps < 10:
        raise ValueError(f"{what} leaves {training:.0f} s of training ({per_step * 1e3:.1f} ms a step); raise the "
                         f"budget")
    return steps


def _scaled(config, steps: int):
    scaled = scale_to_steps(config, steps, name="budget")
    # logging is observation, not schedule: a shorter run logs no more often than its preset (MLflow writes cost)
    logging_every = min(config.trainer.log_every_steps, steps)
    return scaled.model_copy(update={"trainer": scaled.trainer.model_copy(update={"log_every_steps": logging_every})})


def first_phase_end(config) -> int:
    """The step where the run of ``config`` leaves the phase it starts in (its last step + 1 for one phase)."""
    opening = _opening_phase(config)
    return opening[1] if opening and opening[1] > 0 else config.trainer.max_steps


def boundary_only_steps(config) -> int:
    """The steps a run of ``config`` opens with before the phase its first measurement is of: those of a
    collocation method of one phase (SSL, VH) whose time window opens at ``data.time_window.start_step``, where
    every collocation point sits at the terminal time and a step evaluates values only, no input gradients
    (about half the cost of the steps measured, :func:`phase_variants`, whose window is open from step 0);
    0 for a run that has none, or one whose opening phase is measured apart (HL's supervised, PR's terminal
    pre-training)."""
    opening = _opening_phase(config)
    if (opening and opening[1] > 0) or not uses_collocation(config.method):
        return 0
    data = config.data
    if data.terminal_points == data.collocation_points or data.time_window.start_step == 0:
        return 0  # every step or none is boundary-only beyond step 0, the measured ones alike
    return data.time_window.start_step + 1  # the window is still 0 on its start step


def planned_cost(plan: CellPlan) -> PlannedCost:
    """What ``plan`` (seconds mode) priced each of its steps at: its first phase at the rate measured for it, the
    rest at what makes the phase-weighted rate it bought its steps with (one rate for a method of one phase)."""
    mean, first = float(plan.params["budget.seconds_per_step"]), plan.first_phase_seconds_per_step
    boundary, steps = first_phase_end(plan.config), plan.config.trainer.max_steps
    share = boundary / steps
    rest = (mean - share * first) / (1 - share) if share < 1 else mean
    return PlannedCost(first, rest if rest > 0 else mean, boundary)


def elastic_plan(plan: CellPlan):
    """The :class:`~sweeps.pruning.ElasticPlan` of a seconds-budget plan (None for another budget, or a run too
    short to check: the cap then stands alone). Its first check comes ``REPLAN_EVERY`` of the steps after its
    warm-up, which follows any boundary-only opening (:func:`boundary_only_steps`: its steps cost about half
    the measured ones, and timing them against the open window's price read a run as twice as fast as it was)."""
    from sweeps.pruning import ElasticPlan

    if plan.max_time is None or plan.first_phase_seconds_per_step is None:
        return None
    steps = plan.config.trainer.max_steps
    every = max(REPLAN_MIN_STEPS, math.ceil(REPLAN_EVERY * steps))
    warmup = boundary_only_steps(plan.config) + 5
    if warmup + every > REPLAN_UNTIL * steps:
        return None
    return ElasticPlan(planned_cost(plan), plan.max_time.total_seconds(), warmup=warmup, every=every,
                       target=REPLAN_TARGET, tolerance=REPLAN_TOLERANCE, until=REPLAN_UNTIL, limits=WARP_LIMITS)


def plan_cell(spec: ComparisonSpec, cell: dict, datasets: dict[str, str], workdir: Path) -> CellPlan:
    """How the cell spends the budget (see the module docstring)."""
    config = cell_config(spec, cell, datasets)
    n, charged = ground_truth_charge(config, spec.budget, spec.ground_truth, datasets[f"data/{cell['types'] or '-'}"])
    if n is not None:
        config = cell_config(spec, cell, datasets, trajectories=n)
    plan = spend(config, spec.budget, workdir, charged, n)
    params = {**plan.params, "budget.cell": cell["slot"]}
    if n is not None:
        params["budget.rule"] = f"largest n with solver seconds <= {spec.ground_truth.max_share:g} x budget"
    return dataclasses.replace(plan, params=params)


def check_cells(spec: ComparisonSpec, datasets: dict[str, str] | None = None) -> None:
    """Refuse, before any trial starts, a cell whose preset cannot take the budget (steps and points modes;
    a wall-clock budget is converted to steps only inside the trial, where the step rate is measured), or
    whose ``data.max_trajectories`` is below what a wall-clock budget's ground-truth rule lets it buy."""
    datasets = datasets or {f"data/{t or '-'}": "not-generated-yet" for t in spec.types or [""]}
    for cell in spec.cells():
        config = cell_config(spec, cell, datasets)  # the preset, its overrides and the game
        if spec.budget.seconds is not None:
            if uses_supervised(config.method):
                try:
                    spec.ground_truth.refuse_cap(config.data.max_trajectories)
                except ValueError as exc:
                    raise ValueError(f"{exc} (cell {cell['slot']})") from None
            continue
        if spec.budget.preset:
            continue  # the preset's own schedule always fits itself
        steps = spec.budget.steps or steps_for_points(config, spec.budget.points)
        try:
            scale_to_steps(config, steps, name="budget")
        except ValueError as exc:
            raise ValueError(f"{exc} (cell {cell['slot']})") from None
