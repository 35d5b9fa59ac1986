"""Schedules: values that change with the global optimiser step, as pure functions of that step.

Every quantity that varies during training (learning rate, loss normalisers, the hardening shape gamma,
the time window of the collocation points) is one of these frozen models, so a run resumed at step ``k``
recomputes exactly the value an uninterrupted run had at step ``k``; nothing is counted inside a
dataset or a loss.

Kinds (``kind`` selects one; a bare number in YAML means ``constant``):

* ``constant``: ``value`` for every step.
* ``linear`` / ``geometric``: a staircase of ``n_values`` values spaced evenly (``linspace``) or
  geometrically (``geomspace``) from ``start`` to ``end``; value ``i`` holds for ``steps_per_value``
  steps starting at ``start_step + i * steps_per_value``, the last value afterwards. Value hardening's
  gamma is ``linear`` 0.001 -> 5, 50 values of 5 400 steps in the reference. Instead of
  ``steps_per_value`` a staircase may give its whole length ``steps``: the values share it as evenly as
  whole steps allow (value ``i`` starts ``round(i * steps / n_values)`` steps after ``start_step``), which is
  how :func:`configs.budget.scale_to_steps` fits 80 values into 137 steps.
* ``custom``: the same staircase over an explicit list ``values``.
* ``ramp``: continuous linear interpolation from ``start`` (at ``start_step``) to ``end`` (at
  ``start_step + steps``), constant outside.
* ``cosine``: half-cosine from ``start`` to ``end`` over the same span (learning-rate decay).

:class:`TimeWindow` is the expanding time window of the self-supervised curriculum.

``end_step`` is the first step at which a schedule has reached its final value's stretch (``None`` for a
constant); the experiment config refuses a schedule whose end lies beyond ``trainer.max_steps``.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, field_validator, model_validator


class Frozen(BaseModel):
    """Base of every config model: frozen, unknown keys rejected, no silent type coercion."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class Constant(Frozen):
    kind: Literal["constant"] = "constant"
    value: float

    def value_at(self, step: int) -> float:
        return self.value

    @property
    def end_step(self) -> int | None:
        return None


class _Staircase(Frozen):
    """Shared fields of the staircase kinds: each of ``levels()`` held for ``steps_per_value`` steps, or all
    of them sharing ``steps`` as evenly as whole steps allow (exactly one of the two is given)."""

    steps_per_value: int | None = Field(default=None, gt=0)
    steps: int | None = Field(default=None, gt=0)
    start_step: int = Field(default=0, ge=0)

    @model_validator(mode="after")
    def _one_length(self):
        if (self.steps_per_value is None) == (self.steps is None):
            raise ValueError("a staircase takes steps_per_value (the steps each value holds) or steps (its whole "
                             "length, shared evenly by the values), exactly one of them")
        n = len(self.levels())
        if self.steps is not None and self.steps < n:
            raise ValueError(f"steps {self.steps} cannot hold {n} values of at least one step each; raise steps to "
                             f"{n} or more")
        return self

    @property
    def length(self) -> int:
        """Steps from ``start_step`` to the end of the last value."""
        return self.steps if self.steps is not None else len(self.levels()) * self.steps_per_value

    def index_at(self, step: int) -> int:
        """Index of the value in force at ``step`` (0 before ``start_step``, the last one after the end)."""
        k, n = max(step - self.start_step, 0), len(self.levels())
        if self.steps_per_value is not None:
            return min(k // self.steps_per_value, n - 1)
        # value i starts at round(i * steps / n) (halves up): the largest such i with that start <= k
        return min((n * (2 * k + 1) - 1) // (2 * self.steps), n - 1)

    def value_at(self, step: int) -> float:
        return self.levels()[self.index_at(step)]

    @property
    def end_step(self) -> int:
        """Step after which the last value has been used for its full share."""
        return self.start_step + self.length


class Linear(_Staircase):
    kind: Literal["linear"]
    start: float
    end: float
    n_values: int = Field(ge=2)

    def levels(self) -> list[float]:
        n = self.n_values
        return [self.start + i * (self.end - self.start) / (n - 1) for i in range(n)]


class Geometric(_Staircase):
    kind: Literal["geometric"]
    start: float = Field(gt=0)
    end: float = Field(gt=0)
    n_values: int = Field(ge=2)

    def levels(self) -> list[float]:
        n, ratio = self.n_values, self.end / self.start
        return [self.start * ratio ** (i / (n - 1)) for i in range(n)]


class Custom(_Staircase):
    kind: Literal["custom"]
    values: tuple[float, ...] = Field(min_length=1)

    @field_validator("values", mode="before")
    @classmethod
    def _list_is_tuple(cls, value):
        """YAML gives a list, and the schedule union's number check (a before-validator) hands it on as a
        Python value, where strict mode takes only a tuple: without this no custom schedule would load."""
        return tuple(value) if isinstance(value, list) else value

    def levels(self) -> list[float]:
        return list(self.values)


class _Span(Frozen):
    start: float
    end: float
    start_step: int = Field(default=0, ge=0)
    steps: int = Field(gt=0)

    def progress(self, step: int) -> float:
        """Fraction of the span done at ``step``: 0 up to ``start_step``, ``k / steps`` on step ``start_step + k``."""
        return min(max(step - self.start_step, 0) / self.steps, 1.0)

    @property
    def end_step(self) -> int:
        return self.start_step + self.steps


class Ramp(_Span):
    kind: Literal["ramp"]

    def value_at(self, step: int) -> float:
        return self.start + (self.end - self.start) * self.progress(step)


class Cosine(_Span):
    kind: Literal["cosine"]

    def value_at(self, step: int) -> float:
        return self.end + (self.start - self.end) * 0.5 * (1 + math.cos(math.pi * self.progress(step)))


def _number_is_constant(value):
    """A bare number in YAML or ``--set`` means a constant schedule."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        return {"kind": "constant", "value": float(value)}
    return value


Schedule = Annotated[
    Constant | Linear | Geometric | Custom | Ramp | Cosine,
    Field(discriminator="kind"),
    BeforeValidator(_number_is_constant),
]


class TimeWindow(Frozen):
    """The expanding time-to-go window of the collocation points, as a fraction of the horizon.

    ``value_at(step)`` is 0 before ``start_step`` (every collocation point sits at the terminal time: the
    boundary-only pre-training of SSL), then ``k / growth_steps`` on step ``start_step + k`` (the reference's
    counter starts at 0, so its first curriculum step is boundary-only too), and 1 from
    ``start_step + growth_steps`` on. Time to go is drawn uniformly in ``[0, value_at(step) * T]``.
    """

    start_step: int = Field(default=0, ge=0)
    growth_steps: int = Field(default=1, gt=0)

    def value_at(self, step: int) -> float:
        return min(max(step - self.start_step, 0) / self.growth_steps, 1.0)

    @property
    def end_step(self) -> int:
        return self.start_step + self.growth_steps
