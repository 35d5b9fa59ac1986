"""Budgets: how long a run is (gradient steps, wall-clock seconds or points seen), and the rescaling of a
config's step-indexed schedules to a number of steps.

:func:`scale_to_steps` returns a config whose every step-indexed quantity is rescaled in proportion, so
that a preset shortened (or lengthened) to ``n`` steps keeps its shape: HL's phase boundary
``method.supervised_steps``, the time window (``data.time_window.start_step`` and ``growth_steps``), every
schedule in :meth:`~configs.experiment.ExperimentConfig.schedules` (learning rate, loss normalisers, the
hardening ``gamma``), and the validation / checkpoint / logging cadences. The rule:

* every step at which a schedule changes (a phase boundary, the start or end of a window, ramp, cosine or
  staircase, the run's end) moves to ``round(step * n / max_steps)``, so steps that coincided still
  coincide and a schedule that ended with the run still does;
* every stretch between two such steps keeps at least one step (the neighbouring stretches give it back),
  so no phase, window growth or span vanishes; fewer steps than stretches is refused;
* a staircase keeps its values and spreads them over its new length, ``steps_per_value`` when that is a
  whole number of steps, else ``steps`` (the values share it evenly); fewer steps than values is refused;
* cadences (``trainer.validate_every_steps``, ``checkpoint_every_steps``, ``log_every_steps``) scale too,
  clamped to ``[1, n]``, so a run validates and checkpoints as often relative to its length.

Re-planning in flight (a wall-clock budget whose run meets another step rate than it was planned on) does not
rescale: :func:`stretch_rest` keeps the steps trained and spreads the schedule steps still ahead over the new
number of steps left, through ``trainer.schedule_clock`` (every schedule is read at its schedule step), priced
by :class:`PlannedCost` and decided by :func:`replanned_steps`.

``n == max_steps`` gives back an equal config. Refusals are ``ValueError`` starting with ``--steps:`` (or
the ``name`` passed) that say the smallest budget that fits.

A :class:`Budget` is one of ``steps``, ``seconds`` (wall clock, converted to steps by a measured step rate:
:func:`steps_for_seconds`) or ``points`` (points seen, converted by the config's points per step:
:func:`points_per_step`). A "point" is one joint state, as in :mod:`configs.experiment` (with the swap
network each point is two network rows, for every method alike).

The command line writes durations and budgets in one grammar (:func:`parse_duration`, :func:`parse_budget`):
``train --max-time`` and ``sweep|compare|paper --budget`` both take ``1h30m``, ``20m``, ``450s``, ``2d`` and
``01:30:00``; a budget may also be ``300steps`` (or a bare ``300``), ``steps=300``, ``points=5e6``,
``seconds=600`` or ``preset``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Literal

from pydantic import Field, model_validator

from configs.experiment import ExperimentConfig, uses_collocation, uses_rollouts, uses_supervised
from configs.schedules import Frozen, TimeWindow, _Span, _Staircase

MODES = ("steps", "seconds", "points", "preset")

_NUMBER = r"(\d+(?:\.\d+)?)"
_DURATION = re.compile(rf"^(?:{_NUMBER}d)?\s*(?:{_NUMBER}h)?\s*(?:{_NUMBER}m)?\s*(?:{_NUMBER}s)?$")
#: what a duration may look like, for error messages
DURATION_FORMS = "1h30m, 20m, 450s, 2d or 01:30:00 (units d, h, m, s; or HH:MM:SS)"
_BUDGET_FORMS = ("a duration such as 1h30m, 20m, 450s or 01:30:00 (units d, h, m, s), 2000steps, points=5000000 "
                 "or preset")


def parse_duration(text: str, flag: str = "--max-time") -> float:
    """Seconds of a duration: ``1h30m``, ``20m``, ``450s``, ``2d``, ``1.5h`` or ``HH:MM:SS`` (``01:30:00``); anything
    else (a bare number, an unknown unit, zero) is a ``ValueError`` starting with ``flag`` that lists the units."""
    text = str(text).strip()
    if re.fullmatch(r"\d+:\d{1,2}:\d{1,2}", text):
        h, m, s = map(int, text.split(":"))
        seconds = float(3600 * h + 60 * m + s)
    else:
        match = _DURATION.match(text.replace(" ", ""))
        if not (text and match and any(match.groups())):
            steps = " (a number of steps is --steps N)" if flag == "--max-time" and text.endswith("steps") else ""
            raise ValueError(f"{flag}: {text!r} is not a duration; write e.g. {DURATION_FORMS}{steps}")
        d, h, m, s = (float(g) if g else 0.0 for g in match.groups())
        seconds = 86400 * d + 3600 * h + 60 * m + s
    if not seconds > 0:
        raise ValueError(f"{flag}: {text!r} is no time at all; give a positive duration, e.g. {DURATION_FORMS}")
    return seconds


_COUNT = re.compile(r"^(?:(steps|points)\s*=\s*([0-9.eE+]+)|([0-9.eE+]+)\s*(steps|points)?)$")


def parse_budget(text: str, flag: str = "--budget") -> dict:
    """A :class:`Budget` mapping from the command line: a duration (:func:`parse_duration`'s grammar, or
    ``seconds=600``) is wall-clock seconds; ``300steps``, ``300`` or ``steps=300`` optimiser steps; ``points=5e6``
    or ``5e6points`` points seen; ``preset`` each preset's own schedule. Refusals start with ``flag``."""
    text = str(text).strip()
    forms = _BUDGET_FORMS
    if text == "preset":
        return {"preset": True}
    if text.startswith("seconds="):
        number = text.removeprefix("seconds=").strip()
        try:
            value = float(number)
        except ValueError:
            value = math.nan
        if not (value > 0 and math.isfinite(value)):
            raise ValueError(f"{flag}: {text!r}: seconds must be a positive number; write e.g. seconds=600")
        return {"seconds": value}
    match = _COUNT.match(text)
    if not match:
        try:
            return {"seconds": parse_duration(text, flag)}
        except ValueError:
            raise ValueError(f"{flag}: {text!r} is not a budget; write {forms}") from None
    mode = match.group(1) or match.group(4) or "steps"
    number = match.group(2) or match.group(3)
    try:
        value = float(number)
    except ValueError:
        raise ValueError(f"{flag}: {number!r} is not a number; write {forms}") from None
    if not value > 0:
        raise ValueError(f"{flag}: {text!r} must be positive")
    if value != int(value):
        raise ValueError(f"{flag}: {mode} must be a whole number, got {number}")
    return {mode: int(value)}

CADENCES = ("validate_every_steps", "checkpoint_every_steps", "log_every_steps")


class Budget(Frozen):
    """One run's budget, exactly one mode: ``{steps: 5000}``, ``{seconds: 600}``, ``{points: 10000000}`` or
    ``{preset: true}`` (each preset's own ``trainer.max_steps``)."""

    #: optimiser steps
    steps: int | None = Field(default=None, gt=0)
    #: wall-clock seconds of training; the trainer converts them to steps by its measured step rate
    seconds: float | None = Field(default=None, gt=0)
    #: points seen in training (steps x points per step, see :func:`points_per_step`)
    points: int | None = Field(default=None, gt=0)
    #: ``true``: every run trains its own preset's whole schedule (the paper's protocol: each method as published)
    preset: Literal[True] | None = None

    @model_validator(mode="after")
    def _one_mode(self):
        given = [mode for mode in MODES if getattr(self, mode) is not None]
        if len(given) != 1:
            raise ValueError(f"budget: give exactly one of {', '.join(MODES)} (got {', '.join(given) or 'none'})")
        return self

    @property
    def mode(self) -> str:
        return next(mode for mode in MODES if getattr(self, mode) is not None)

    def to_steps(self, config: ExperimentConfig | None = None, *, steps_per_second: float | None = None,
                 supervised_points: int | None = None) -> int:
        """The budget in optimiser steps: ``seconds`` needs the measured ``steps_per_second``, ``points`` the
        config (and ``supervised_points`` when it trains on full ground-truth batches)."""
        if self.steps is not None:
            return self.steps
        if self.preset:
            if config is None:
                raise ValueError("budget.preset: the steps are the preset's own; converting needs the run's config")
            return config.trainer.max_steps
        if self.seconds is not None:
            if steps_per_second is None:
                raise ValueError("budget.seconds: converting seconds to steps needs the measured steps per second")
            return steps_for_seconds(self.seconds, steps_per_second)
        if config is None:
            raise ValueError("budget.points: converting points to steps needs the run's config")
        return steps_for_points(config, self.points, supervised_points=supervised_points)


def steps_for_seconds(seconds: float, steps_per_second: float) -> int:
    """Whole steps that fit in ``seconds`` at ``steps_per_second`` (rounded down)."""
    if not steps_per_second > 0 or not math.isfinite(steps_per_second):
        raise ValueError(f"steps_per_second: {steps_per_second!r} is not a positive step rate; measure it on a few "
                         f"steps first")
    steps = math.floor(seconds * steps_per_second)
    if steps < 1:
        raise ValueError(f"budget.seconds: {seconds} s at {steps_per_second:.4g} steps/s is less than one step; "
                         f"give at least {1 / steps_per_second:.3g} s")
    return steps


def points_seen(config: ExperimentConfig, supervised_points: int | None = None) -> int:
    """Points a run of ``config`` draws over its ``trainer.max_steps``: ground-truth points (``data.supervised_batch``
    a step, or all ``supervised_points`` of the training set when it is null) on every step that trains on
    them, plus ``data.collocation_points`` on every step that trains on those (HL: after its SL phase), plus
    the samples of Pontryagin rollouts."""
    method, data, steps = config.method, config.data, config.trainer.max_steps
    total = 0
    if uses_supervised(method):
        batch = data.supervised_batch if data.supervised_batch is not None else supervised_points
        if batch is None:
            raise ValueError("budget.points: data.supervised_batch is null (every ground-truth point on every step), "
                             "so the points per step depend on the dataset; pass its training point count or set "
                             "data.supervised_batch")
        total += batch * steps
    if uses_collocation(method):
        physics_steps = steps - (method.supervised_steps if method.name == "hybrid" else 0)
        if method.name == "pontryagin" and not method.hji:  # collocation points in its pre-training only
            physics_steps = method.pretrain_steps
        total += data.collocation_points * physics_steps
    if uses_rollouts(method):  # every sample of every rollout is a point the network is trained on
        total += method.rollout_starts * (method.rollout_steps + 1) * (steps - method.pretrain_steps)
    return total


def points_per_step(config: ExperimentConfig, supervised_points: int | None = None) -> float:
    """Mean points drawn per step over the run (HL's SL phase draws no collocation points)."""
    return points_seen(config, supervised_points) / config.trainer.max_steps


def steps_for_points(config: ExperimentConfig, points: int, supervised_points: int | None = None) -> int:
    """Whole steps of ``config`` (rescaled by :func:`scale_to_steps`) that see at most about ``points`` points."""
    per_step = points_per_step(config, supervised_points)
    steps = math.floor(points / per_step)
    if steps < 1:
        raise ValueError(f"budget.points: {points} points are fewer than one step's {per_step:.6g}; raise it")
    return steps


# ------------------------------------------------------------------------------ rescaling
def _events(config: ExperimentConfig) -> list[int]:
    """Sorted steps at which something in ``config`` changes, from 0 to ``trainer.max_steps``."""
    steps = {0, config.trainer.max_steps}
    if config.method.name == "hybrid":
        steps.add(config.method.supervised_steps)
    if config.method.name == "pontryagin" and config.method.pretrain_steps:
        steps.add(config.method.pretrain_steps)
    for schedule in config.schedules().values():
        if isinstance(schedule, TimeWindow | _Span | _Staircase):
            steps |= {schedule.start_step, schedule.end_step}
    return sorted(steps)


def _move(events: list[int], old: int, new: int) -> dict[int, int]:
    """Each event step of a run of ``old`` steps -> its step in a run of ``new`` steps: rounded in proportion
    (halves up), then pushed apart so that every stretch between two events keeps at least one step
    (forward), and pulled back so that the last event, the run's end, lands on ``new`` (backward).
    Needs ``new >= len(events) - 1``."""
    moved = [(2 * step * new + old) // (2 * old) for step in events]
    for i in range(1, len(moved)):
        moved[i] = max(moved[i], moved[i - 1] + 1)
    moved[-1] = new
    for i in range(len(moved) - 2, -1, -1):
        moved[i] = min(moved[i], moved[i + 1] - 1)
    return dict(zip(events, moved))


def _staircase_misfits(config: ExperimentConfig, moved: dict[int, int]) -> list[tuple[str, int, int]]:
    """(path, new length, values) of each staircase left fewer steps than it has values."""
    out = []
    for path, schedule in config.schedules().items():
        if isinstance(schedule, _Staircase):
            length = moved[schedule.end_step] - moved[schedule.start_step]
            if length < len(schedule.levels()):
                out.append((path, length, len(schedule.levels())))
    return out


def smallest_budget(config: ExperimentConfig, at_least: int = 1) -> int:
    """The fewest steps, ``at_least`` or more, that :func:`scale_to_steps` can fit ``config``'s schedules into."""
    events, old = _events(config), config.trainer.max_steps
    stretches = len(events) - 1
    steps = max(at_least, stretches)
    for schedule in config.schedules().values():
        if isinstance(schedule, _Staircase):
            # a staircase's new length is at most its share rounded up plus one push per stretch
            values = len(schedule.levels())
            steps = max(steps, (values - 1 - stretches) * old // schedule.length)
    while _staircase_misfits(config, _move(events, old, steps)):
        steps += 1
    return steps


def _rescaled(schedule, moved: dict[int, int]) -> dict[str, Any]:
    """The JSON mapping of one schedule over the moved event steps."""
    raw = schedule.model_dump(mode="json")
    if not isinstance(schedule, TimeWindow | _Span | _Staircase):
        return raw  # a constant
    start, length = moved[schedule.start_step], moved[schedule.end_step] - moved[schedule.start_step]
    raw["start_step"] = start
    if isinstance(schedule, TimeWindow):
        raw["growth_steps"] = length
    elif isinstance(schedule, _Span):
        raw["steps"] = length
    else:
        values = len(schedule.levels())
        whole = length % values == 0
        raw["steps_per_value"], raw["steps"] = (length // values, None) if whole else (None, length)
    return raw


def _set(raw: dict, path: str, value) -> None:
    *parents, last = path.split(".")
    for key in parents:
        raw = raw[key]
    raw[last] = value


def scale_to_steps(config: ExperimentConfig, steps: int, *, name: str = "--steps") -> ExperimentConfig:
    """``config`` with every step-indexed schedule rescaled in proportion to end at ``steps`` (the module's
    rule); ``name`` is the field refusals start with (a spec's ``budget.steps``, say)."""
    from configs.loader import validate

    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"{name}: {steps!r} is not a positive whole number of steps; e.g. {name} 5000")
    if config.trainer.schedule_clock:
        raise ValueError(f"{name}: {config.name} runs on a schedule clock (trainer.schedule_clock, set by a re-plan "
                         "in flight); rescale the preset it was planned from, or set trainer.schedule_clock=[]")
    old, events = config.trainer.max_steps, _events(config)
    if steps < len(events) - 1 or _staircase_misfits(config, _move(events, old, max(steps, len(events) - 1))):
        raise ValueError(_too_few(config, steps, events, name))
    moved = _move(events, old, steps)
    raw = config.model_dump(mode="json")
    for path, schedule in config.schedules().items():
        _set(raw, path, _rescaled(schedule, moved))
    if config.method.name == "hybrid":
        raw["method"]["supervised_steps"] = moved[config.method.supervised_steps]
    if config.method.name == "pontryagin" and config.method.pretrain_steps:
        raw["method"]["pretrain_steps"] = moved[config.method.pretrain_steps]
    raw["trainer"]["max_steps"] = steps
    for cadence in CADENCES:
        every = getattr(config.trainer, cadence)
        raw["trainer"][cadence] = min(max((2 * every * steps + old) // (2 * old), 1), steps)
    return validate(raw)


def stretch_rest(config: ExperimentConfig, at: int, steps: int) -> ExperimentConfig:
    """``config`` trained on from global step ``at`` to ``steps`` instead of ``trainer.max_steps``: the schedule
    steps still ahead (``schedule_step(at)`` to ``schedule_steps``) spread evenly over the ``steps - at`` global
    steps left (one more stretch of ``trainer.schedule_clock``), the steps before ``at`` reading the schedules
    exactly as before. Every phase, window and ramp ahead keeps its shape in proportion; what was trained stays
    what it was. A ``ValueError`` starting with ``trainer.schedule_clock:`` when nothing is left to stretch."""
    from configs.loader import validate

    trainer = config.trainer
    here, end = trainer.schedule_step(at), trainer.schedule_steps
    if not 0 < at < steps or here >= end:
        raise ValueError(f"trainer.schedule_clock: cannot stretch the rest of {config.name} from step {at} to "
                         f"{steps} (schedule step {here} of {end}); stretch from a step inside the run to a later one")
    clock = [list(stretch) for stretch in trainer.schedule_clock if stretch[0] < at]
    clock.append([at, here, end - here, steps - at])
    raw = config.model_dump(mode="json")
    raw["trainer"].update(max_steps=steps, schedule_clock=clock)
    return validate(raw)


# ------------------------------------------------------------------------------ re-planning in flight
@dataclass(frozen=True)
class PlannedCost:
    """The seconds a plan priced a step at, by schedule step: ``first`` in the phase the run starts in (schedule
    steps below ``boundary``), ``rest`` after it (the phase-weighted rate less the first phase's share)."""

    first: float
    rest: float
    boundary: int

    def of(self, schedule_step: int) -> float:
        return self.first if schedule_step < self.boundary else self.rest

    def between(self, start: int, end: int) -> float:
        """The seconds of schedule steps ``[start, end)`` at one global step each."""
        early = max(0, min(end, self.boundary) - start)
        return self.first * early + self.rest * (end - start - early)


def replanned_steps(cost: PlannedCost, slowdown: float, seconds_left: float, step: int, here: int, end: int,
                    steps: int, tolerance: float, limits: tuple[float, float]) -> int | None:
    """A wall-clock budget's re-plan in flight (:class:`sweeps.pruning.ElasticPlan`): the run's new last step at
    global ``step`` of ``steps`` (schedule step ``here`` of ``end``), or None to keep
    ``steps``: the schedule left is priced by ``cost`` times ``slowdown`` (what the latest steps cost over what
    they were priced at), and the steps that fit ``seconds_left`` at that price replace those left when they
    differ by more than ``tolerance`` of them, at most the factors ``limits`` of them."""
    left = steps - step
    if seconds_left <= 0 or here >= end or left < 1 or slowdown <= 0:
        return None  # the cap decides
    wanted = seconds_left / (slowdown * cost.between(here, end)) * (end - here)
    wanted = min(max(wanted, limits[0] * left), limits[1] * left)
    if abs(wanted - left) <= tolerance * left:
        return None
    return step + max(1, round(wanted))


def _too_few(config: ExperimentConfig, steps: int, events: list[int], name: str) -> str:
    stretches, lowest = len(events) - 1, smallest_budget(config)
    dip = steps > lowest  # rounding left a staircase that starts mid-run one step short here, not below
    need = smallest_budget(config, steps) if dip else lowest
    if need > stretches:  # a staircase binds
        at = steps if dip else need - 1
        path, _, values = _staircase_misfits(config, _move(events, config.trainer.max_steps, at))[0]
        why = f"{path} has {values} values and each needs a step"
    else:
        inner = ", ".join(map(str, events[1:-1]))
        why = (f"its schedules change at step{'s' if len(events) > 3 else ''} {inner} of {config.trainer.max_steps}, "
               f"and each of the {stretches} stretches between needs a step")
    return f"{name}: {steps} is too few steps for {config.name}: {why}; use {name} {need}{'' if dip else ' or more'}"
