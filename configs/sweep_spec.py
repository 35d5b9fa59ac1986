"""Typed specs of sweeps (Optuna studies) and equal-budget comparisons; no torch import.

A spec is a YAML (or JSON) mapping validated strictly into :class:`SweepSpec` or :class:`ComparisonSpec`
before any trial starts: unknown keys, wrong types, unknown choices and a search space that does not fit the
base preset are ``ValueError``s that start with the field they name. The CLI, the workers and the HTTP API
all validate with these models, so a spec accepted by one is accepted by all.

Specs are data only: no import paths, no shell, no file paths (datasets are described by how they are
generated and live in the work directory under their content).

Search-space keys are config paths (``network.activation``, ``optimiser.learning_rate``,
``method.normalisers.hji``, ``data.collocation_points``) or the derived hardening keys
``hardening.levels``, ``hardening.gamma_start``, ``hardening.gamma_end``, ``hardening.spacing`` (linear or
geometric), which rebuild ``method.hardening_gamma`` so that the levels share the steps of the base
schedule, ``hybrid.supervised_share`` (HL's phase split: ``method.supervised_steps`` and
``data.time_window.start_step`` both at that share of ``trainer.max_steps``), and ``preset``, a choice of
base presets (the trial's preset replaces ``base``). A parameter with ``when: {path: value}`` is sampled
only when that other parameter took that value
(``network.sine_omega_0`` only for ``network.activation: sine``).

Preset names (``base``, the ``preset`` choices and ``preset_overrides`` keys of a sweep, each method's
``preset`` of a comparison) are checked when the spec is read: one that is neither shipped nor a YAML file is
refused naming the field, and a former per-configuration name (``intersection/hl-fast-a-na``) naming its new
spelling. ``types`` (a sweep's one, a comparison's list) picks type configurations as ``nashlab train
--types`` does: the types and each configuration's output scale and normalisers.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import Field, ValidationError, field_validator, model_validator

from configs.budget import Budget
from configs.loader import check_preset
from configs.schedules import Frozen

METRICS = ("value_mae", "value_median_ae", "control_mae", "avoidable_collision_rate", "collision_rate")
HARDENING_KEYS = ("hardening.levels", "hardening.gamma_start", "hardening.gamma_end", "hardening.spacing")
#: a derived key: HL's phase split, the share of the schedule's steps that are SL only (moves the phase boundary
#: ``method.supervised_steps`` and the HJI time window's start together)
PHASE_KEY = "hybrid.supervised_share"
#: a search-space key that picks the trial's base preset (Table II puts SL and SSL beside HL)
PRESET_KEY = "preset"
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,79}$")
Scalar = str | int | float | bool | None


# ------------------------------------------------------------------------------------ search space
class _Param(Frozen):
    #: sample this parameter only when each named parameter took the given value
    when: dict[str, Scalar] = Field(default_factory=dict)

    def active_for(self, values: dict[str, Any]) -> bool:
        """Whether this parameter's ``when`` conditions hold for ``values`` (the other parameters' values)."""
        return all(values.get(other) == wanted for other, wanted in self.when.items())


class Choice(_Param):
    kind: Literal["choice"]
    values: list[Scalar] = Field(min_length=1)

    def refuses(self, value) -> str | None:
        return None if value in self.values else f"{value!r} is not one of {self.values}"


class FloatRange(_Param):
    kind: Literal["float"]
    low: float
    high: float
    log: bool = False

    @model_validator(mode="after")
    def _range(self):
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise ValueError(f"low/high: need finite low < high, got {self.low}, {self.high}")
        if self.log and self.low <= 0:
            raise ValueError(f"low: a log range needs low > 0, got {self.low}")
        return self

    def refuses(self, value) -> str | None:
        ok = isinstance(value, int | float) and not isinstance(value, bool) and self.low <= value <= self.high
        return None if ok else f"{value!r} is not a number in [{self.low:g}, {self.high:g}]"


class IntRange(_Param):
    kind: Literal["int"]
    low: int
    high: int
    step: int = Field(default=1, gt=0)
    log: bool = False

    @model_validator(mode="after")
    def _range(self):
        if self.low >= self.high:
            raise ValueError(f"low/high: need low < high, got {self.low}, {self.high}")
        if self.log and (self.low <= 0 or self.step != 1):
            raise ValueError("log: a log integer range needs low > 0 and step 1")
        return self

    def refuses(self, value) -> str | None:
        ok = (isinstance(value, int) and not isinstance(value, bool) and self.low <= value <= self.high
              and (value - self.low) % self.step == 0)
        return None if ok else f"{value!r} is not an integer of range({self.low}, {self.high} + 1, {self.step})"


Param = Annotated[Choice | FloatRange | IntRange, Field(discriminator="kind")]


def _shipped_or_file(name: str) -> str:
    """``name`` if it is a shipped preset or a YAML file; else the loader's refusal (a former per-configuration
    preset is refused naming its new spelling), without its ``preset:`` prefix (the field names it)."""
    try:
        check_preset(name)
    except ValueError as exc:
        raise ValueError(str(exc).removeprefix("preset: ")) from None
    return name


class SamplerSpec(Frozen):
    name: Literal["tpe", "grid", "random", "nsga2"] = "tpe"
    seed: int = 0


class PrunerSpec(Frozen):
    """``median``: stop a trial whose reported metric is worse than the median of earlier trials at the same
    step; ``threshold``: stop one whose metric exceeds ``upper`` (a sanity floor, e.g. diverged runs)."""

    name: Literal["none", "median", "threshold"] = "none"
    upper: float | None = None
    #: trials that complete before any pruning
    startup_trials: int = Field(default=2, ge=0)
    #: validation reports ignored at the start of each trial
    warmup_reports: int = Field(default=1, ge=0)
    #: the validation metric reported during training (a ``val/...`` metric of the learner)
    metric: str = "val/value_mae"

    @model_validator(mode="after")
    def _upper(self):
        if (self.name == "threshold") != (self.upper is not None):
            raise ValueError("upper: give it with name: threshold, and only then")
        return self


#: the Nash-gap objectives of a sweep (each the worse of the two players' gap, :func:`sweeps.evaluate.
#: worse_player`): mean and median in cost units, and relative to ``|V|``; they need the spec's ``nash_gap``
NASH_GAP_OBJECTIVES = ("nash_gap_mean", "nash_gap_median", "nash_gap_rel_mean", "nash_gap_rel_median")
#: every metric a sweep may be scored on
OBJECTIVE_METRICS = ("value_mae", "value_median_ae", "control_mae", "avoidable_collision_rate", "collision_rate",
                     *NASH_GAP_OBJECTIVES)


class Objective(Frozen):
    metric: Literal[OBJECTIVE_METRICS]
    direction: Literal["minimize", "maximize"] = "minimize"


class NashGapSpec(Frozen):
    """The Nash gap of every trial's model on the validation set (``nashlab evaluate --nash-gap``): on ``n`` of
    its starts (drawn with ``seed``; all of them when it has no more), ``iterations`` Adam iterations a best
    response. It costs about as much as the closed loop of those starts times the iterations, outside the
    trial's training budget."""

    n: int = Field(default=50, gt=0)
    iterations: int = Field(default=200, gt=0)
    seed: int = Field(default=0, ge=0)


# ------------------------------------------------------------------------------------ data
class DatasetSpec(Frozen):
    """A ground-truth set made by ``nashlab generate`` in the work directory (reused by its content)."""

    n: int = Field(gt=0)
    domain: Literal["gt", "xp", "hj"] = "gt"
    seed: int = 0
    dt: float = Field(default=0.1, gt=0)
    #: evaluation only: keep starts whose ground truth is collision-free (Case 2's test set)
    collision_free: bool = False
    #: evaluation only: the first N starts (after collision_free)
    limit: int | None = Field(default=None, gt=0)


class TestSpec(DatasetSpec):
    label: str = Field(default="", max_length=40)


def _check_disjoint(named: dict[str, DatasetSpec]) -> None:
    """Training, validation and test sets of one study must not share starts: distinct (domain, seed)."""
    seen: dict[tuple, str] = {}
    for field, spec in named.items():
        key = (spec.domain, spec.seed)
        if key in seen:
            raise ValueError(f"{field}.seed: {spec.seed} on domain {spec.domain} is also {seen[key]}'s; the sets "
                             f"would share starts; give each set its own seed")
        seen[key] = field


class _Spec(Frozen):
    name: str
    description: str = ""

    @model_validator(mode="after")
    def _name(self):
        if not _NAME.match(self.name):
            raise ValueError(f"name: {self.name!r} must be 1-80 letters, digits, '_', '-' or '.', starting with a "
                             f"letter or digit")
        return self


class GroundTruthRule(Frozen):
    """How many trajectories a supervised method buys out of a wall-clock budget.

    A method that consumes ground truth pays the recorded solver seconds of the trajectories it trains on
    (whether they are generated now or reused). It takes the largest ``n <= data.n`` whose cost is at most
    ``max_share`` of the budget; the rest of the budget trains.
    """

    max_share: float = Field(default=0.5, gt=0, lt=1)
    #: fewest trajectories worth training on; a budget that cannot pay for them is refused
    min_trajectories: int = Field(default=20, gt=0)

    def refuse_cap(self, cap: int | None) -> None:
        """Refuse a method's ``data.max_trajectories`` (what it may buy at most) below ``min_trajectories``."""
        if cap is not None and cap < self.min_trajectories:
            raise ValueError(f"data.max_trajectories: {cap} is below the spec's ground_truth.min_trajectories "
                             f"= {self.min_trajectories}; raise data.max_trajectories or lower "
                             f"ground_truth.min_trajectories")


# ------------------------------------------------------------------------------------ sweep
class SweepSpec(_Spec):
    """An Optuna study over a base preset: every trial one training (an MLflow child run)."""

    kind: Literal["sweep"] = "sweep"
    base: str
    #: the type configuration of games that have them (``a,na``: types, output scale and normalisers,
    #: ``configs/presets/<game>/types.yaml``); None = the base preset's own
    types: str | None = None
    #: fixed ``--set`` overrides of every trial (config paths -> values), applied before the sampled ones
    overrides: dict[str, Any] = Field(default_factory=dict)
    #: more fixed overrides for the trials of one base preset (with a ``preset`` parameter), after ``overrides``
    preset_overrides: dict[str, dict[str, Any]] = Field(default_factory=dict)
    data: DatasetSpec | None = None
    validation: DatasetSpec
    search_space: dict[str, Param] = Field(min_length=1)
    sampler: SamplerSpec = SamplerSpec()
    pruner: PrunerSpec = PrunerSpec()
    objectives: list[Objective] = Field(min_length=1, max_length=2)
    trials: int = Field(gt=0, le=10_000)
    budget: Budget
    #: train each trial's configuration once per seed (``trainer.seed``) and score it on all of them; None: once,
    #: at the base preset's own seed. Where the outcome is bimodal by seed, a configuration is only as good as
    #: its worst seed
    seeds: list[int] | None = Field(default=None, min_length=1)
    #: how the seeds' scores make the trial's: "worst" (per objective, the largest of a minimised metric, the
    #: smallest of a maximised one) or "mean"
    seed_aggregate: Literal["worst", "mean"] = "worst"
    #: with a seconds budget, what a method that trains on ground truth (SL, HL) may buy of ``data``: it pays the
    #: recorded solver seconds of the trajectories it uses, as a comparison's cells do
    ground_truth: GroundTruthRule = GroundTruthRule()
    #: configurations tried first, in order, before the sampler proposes any (Optuna's enqueued trials): each a
    #: value for every search-space key that is active for it, e.g. the base preset's own settings, so that the
    #: study shows what its best configuration beats. They count in ``trials``
    first_trials: list[dict[str, Scalar]] = Field(default_factory=list)
    #: also measure each trial's Nash gap on the validation set (needed by a ``nash_gap_*`` objective; without
    #: one, the gap is recorded beside the objectives, in the trial's results and ``runs.csv``)
    nash_gap: NashGapSpec | None = None

    @field_validator("base")
    @classmethod
    def _known_base(cls, name: str) -> str:
        return _shipped_or_file(name)

    @model_validator(mode="after")
    def _consistent(self):
        choice = self.search_space.get(PRESET_KEY)
        for i, name in enumerate(choice.values if isinstance(choice, Choice) else ()):
            try:
                _shipped_or_file(str(name))
            except ValueError as exc:
                raise ValueError(f"search_space.{PRESET_KEY}.values[{i}]: {exc}") from None
        for name in self.preset_overrides:
            try:
                _shipped_or_file(name)
            except ValueError as exc:
                raise ValueError(f"preset_overrides.{name}: {exc}") from None
        for key, param in self.search_space.items():
            for other in param.when:
                if other not in self.search_space:
                    raise ValueError(f"search_space.{key}.when: {other} is not a parameter of this search space")
        if self.sampler.name == "grid":
            ranged = [k for k, p in self.search_space.items() if not isinstance(p, Choice)]
            if ranged:
                raise ValueError(f"sampler.name: grid needs every parameter to be a choice; {ranged[0]} is a range")
            size = math.prod(len(p.values) for p in self.search_space.values())
            if self.trials > size:
                raise ValueError(f"trials: the grid has {size} points; set trials to {size} or fewer (more would "
                                 f"repeat points)")
            conditional = [k for k, p in self.search_space.items() if p.when]
            if conditional:
                raise ValueError(f"sampler.name: grid samples every parameter in every trial; drop "
                                 f"search_space.{conditional[0]}.when or use another sampler")
        for i, objective in enumerate(self.objectives):
            if objective.metric in NASH_GAP_OBJECTIVES and self.nash_gap is None:
                raise ValueError(f"objectives[{i}].metric: {objective.metric} needs the Nash gap measured; add "
                                 f"nash_gap: {{n: 50}} (the validation starts it is measured on)")
        if self.pruner.name != "none" and len(self.objectives) > 1:
            raise ValueError("pruner.name: Optuna cannot prune multi-objective studies; use none")
        if len(self.first_trials) > self.trials:
            raise ValueError(f"first_trials: {len(self.first_trials)} configurations, more than trials = "
                             f"{self.trials}; raise trials or drop some")
        for i, values in enumerate(self.first_trials):
            for key, value in values.items():
                if key not in self.search_space:
                    raise ValueError(f"first_trials[{i}].{key}: not a search_space key; use one of "
                                     f"{sorted(self.search_space)}")
                param = self.search_space[key]
                if not param.active_for(values):
                    raise ValueError(f"first_trials[{i}].{key}: inactive here (its when {param.when} does not "
                                     f"hold); leave it out")
                refusal = param.refuses(value)
                if refusal:
                    raise ValueError(f"first_trials[{i}].{key}: {refusal}")
            for key, param in self.search_space.items():
                if key not in values and param.active_for(values):
                    raise ValueError(f"first_trials[{i}].{key}: missing; give every active search_space key "
                                     f"a value")
        if self.seeds is not None and len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds: must be unique, got {self.seeds}")
        if self.seeds is not None and len(self.seeds) > 1 and self.pruner.name != "none":
            raise ValueError("pruner.name: a trial of several seeds is judged on all of them, not pruned on the "
                             "first one's curve; use none or one seed")
        sets = {"data": self.data} if self.data is not None else {}
        sets["validation"] = self.validation
        _check_disjoint(sets)
        return self

    def grid(self) -> dict[str, list]:
        """The grid sampler's search space (every parameter a choice)."""
        return {k: list(p.values) for k, p in self.search_space.items()}


# ------------------------------------------------------------------------------------ comparison
class MethodEntry(Frozen):
    label: str = Field(max_length=20)
    #: the method's preset; each type configuration of the spec's ``types`` runs it at those types, with that
    #: configuration's output scale and normalisers (``configs/presets/<game>/types.yaml``)
    preset: str
    #: extra ``--set`` overrides for this method (config paths -> values)
    overrides: dict[str, Any] = Field(default_factory=dict)
    #: the type configurations this method runs on (a subset of the spec's ``types``); empty: all of them.
    #: A spec that completes a table measured in parts names only the missing cells this way.
    types: list[str] = Field(default_factory=list)

    @model_validator(mode="before")
    @classmethod
    def _retired_keys(cls, raw):
        if isinstance(raw, dict) and "presets_by_types" in raw:
            raise ValueError("presets_by_types: no longer a key: a type configuration's output scale and "
                             "normalisers come with the spec's types (configs/presets/<game>/types.yaml); delete it "
                             "and name the method's one preset")
        return raw

    @field_validator("preset")
    @classmethod
    def _known_preset(cls, name: str) -> str:
        return _shipped_or_file(name)


class ComparisonSpec(_Spec):
    """Methods x type configurations x seeds, each cell one trial under the same budget."""

    kind: Literal["comparison"] = "comparison"
    game: str
    methods: list[MethodEntry] = Field(min_length=1)
    #: player-type configurations (``a,a``); empty for games without types
    types: list[str] = Field(default_factory=list)
    seeds: list[int] = Field(min_length=1)
    budget: Budget
    ground_truth: GroundTruthRule = GroundTruthRule()
    #: the pool supervised methods draw their training trajectories from (first n of it)
    data: DatasetSpec
    #: a validation set for the learners' own validation metrics (disjoint from data and tests)
    validation: DatasetSpec | None = None
    tests: list[TestSpec] = Field(min_length=1)

    @model_validator(mode="after")
    def _consistent(self):
        labels = [m.label for m in self.methods]
        if len(set(labels)) != len(labels):
            raise ValueError(f"methods: labels must be unique, got {labels}")
        if len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds: must be unique, got {self.seeds}")
        if len(set(self.types)) != len(self.types):
            raise ValueError(f"types: must be unique, got {self.types}")
        for method in self.methods:
            stray = [t for t in method.types if t not in self.types]
            if stray:
                raise ValueError(f"methods.{method.label}.types: {stray[0]!r} is not one of types {self.types}; "
                                 f"remove it or add it to types")
            if len(set(method.types)) != len(method.types):
                raise ValueError(f"methods.{method.label}.types: must be unique, got {method.types}")
        sets: dict[str, DatasetSpec] = {"data": self.data}
        if self.validation is not None:
            sets["validation"] = self.validation
        sets.update({f"tests[{i}]": t for i, t in enumerate(self.tests)})
        _check_disjoint(sets)
        tests = [t.label or t.domain for t in self.tests]
        if len(set(tests)) != len(tests):
            raise ValueError(f"tests: labels must be unique (a label defaults to the domain), got {tests}")
        return self

    def cells(self) -> list[dict]:
        """Every (method, types, seed) cell, in a fixed order; ``slot`` names it uniquely."""
        return [{"slot": f"{m.label}|{t or '-'}|{s}", "method": m.label, "types": t, "seed": s}
                for m in self.methods for t in (self.types or [""]) if not m.types or t in m.types
                for s in self.seeds]


Spec = SweepSpec | ComparisonSpec
SPEC_DIR = Path(__file__).resolve().parent.parent / "sweeps" / "specs"


def _explain(exc: ValidationError) -> str:
    lines = []
    for error in exc.errors():
        where = ".".join(str(p) for p in error["loc"] if p not in ("choice", "float", "int")) or "spec"
        where = where.replace(".[", "[")
        message = error["msg"].removeprefix("Value error, ")
        if error["type"] == "extra_forbidden":
            lines.append(f"{where}: unknown key")
        elif error["type"] == "missing":
            lines.append(f"{where}: missing")
        elif error["type"] == "value_error":
            # a nested model's check names its own fields: put the path in front; the spec's own checks name theirs
            lines.append(f"{where}: {message}" if error["loc"] else message)
        else:
            lines.append(f"{where}: {message} (got {error.get('input')!r})")
    return "; ".join(lines)


def parse_spec(raw: Any, kind: str | None = None) -> Spec:
    """Validate a mapping into a sweep or comparison spec (``kind`` from the mapping unless given)."""
    if not isinstance(raw, dict):
        raise ValueError("spec: must be a mapping at the top level")
    if kind is not None and raw.get("kind") not in (None, kind):
        command = {"sweep": "sweep", "comparison": "compare"}.get(raw.get("kind"), "sweep or compare")
        raise ValueError(f"kind: this is a {raw.get('kind')} spec, not a {kind}; run it with nashlab {command}")
    kind = kind or raw.get("kind")
    model = {"sweep": SweepSpec, "comparison": ComparisonSpec}.get(kind)
    if model is None:
        raise ValueError(f"kind: {kind!r} is not a spec kind; write kind: sweep or kind: comparison")
    try:
        return model.model_validate_json(json.dumps(raw))
    except ValidationError as exc:
        raise ValueError(_explain(exc)) from None


def load_spec_text(text: str, kind: str | None = None) -> Spec:
    """A spec from YAML or JSON text (safe YAML: no Python tags)."""
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"spec: not valid YAML or JSON ({getattr(exc, 'problem', exc)})") from None
    return parse_spec(raw, kind)


def list_specs() -> list[str]:
    return sorted(p.stem for p in SPEC_DIR.glob("*.yaml"))


def load_spec(name_or_path: str, kind: str | None = None) -> Spec:
    """A shipped spec by name (``table2-activation``) or a YAML file."""
    path = Path(name_or_path)
    if not (path.suffix in (".yaml", ".yml", ".json") and path.is_file()):
        path = SPEC_DIR / f"{name_or_path}.yaml"
        if not path.is_file():
            raise ValueError(f"spec: {name_or_path!r} is neither a shipped spec nor a YAML file; shipped: "
                             f"{', '.join(list_specs())}")
    return load_spec_text(path.read_text(), kind)
