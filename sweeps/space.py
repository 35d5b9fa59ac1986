"""A sweep's search space as a function of the Optuna trial, and the trial's training config.

:func:`suggest` samples the spec's parameters (a parameter with ``when`` only where its condition holds);
:func:`trial_config` turns the sampled values into ``--set`` overrides of the base preset (picked by
``preset`` when the space has that key), rebuilds the hardening schedule from the derived ``hardening.*``
keys and HL's phase split from ``hybrid.supervised_share``, sets the data, and rescales every schedule to
the trial's step budget. :func:`check_space` validates the space against the base preset before any trial
starts, so that a typo in a path or a range the config refuses is an error naming ``search_space.<key>``,
not a failed trial.
"""

from __future__ import annotations

import json
from typing import Any

from configs.budget import scale_to_steps
from configs.experiment import uses_supervised
from configs.loader import apply_overrides, read_preset, validate
from configs.sweep_spec import HARDENING_KEYS, PHASE_KEY, PRESET_KEY, Choice, FloatRange, SweepSpec


def active(spec: SweepSpec, values: dict[str, Any], key: str) -> bool:
    """Whether ``key``'s ``when`` conditions hold for the values sampled so far."""
    return spec.search_space[key].active_for(values)


def _ordered(spec: SweepSpec) -> list[str]:
    """Keys with every parameter after the ones its ``when`` depends on."""
    done: list[str] = []
    pending = list(spec.search_space)
    while pending:
        ready = [k for k in pending if all(o in done for o in spec.search_space[k].when)]
        if not ready:
            raise ValueError(f"search_space.{pending[0]}.when: the conditions form a cycle")
        done += ready
        pending = [k for k in pending if k not in ready]
    return done


def suggest(trial, spec: SweepSpec) -> dict[str, Any]:
    """The trial's values, ``{key: value}`` (inactive conditional parameters left out)."""
    values: dict[str, Any] = {}
    for key in _ordered(spec):
        if not active(spec, values, key):
            continue
        param = spec.search_space[key]
        if isinstance(param, Choice):
            values[key] = trial.suggest_categorical(key, param.values)
        elif isinstance(param, FloatRange):
            values[key] = trial.suggest_float(key, param.low, param.high, log=param.log)
        else:
            values[key] = trial.suggest_int(key, param.low, param.high, step=param.step, log=param.log)
    return values


def _hardening(raw: dict, values: dict[str, Any]) -> dict | None:
    """``method.hardening_gamma`` rebuilt from the ``hardening.*`` keys, over the base schedule's steps."""
    chosen = {k.split(".", 1)[1]: v for k, v in values.items() if k in HARDENING_KEYS}
    if not chosen:
        return None
    base = (raw.get("method") or {}).get("hardening_gamma")
    if not isinstance(base, dict) or base.get("kind") not in ("linear", "geometric", "custom"):
        raise ValueError("search_space.hardening: the base preset has no staircase method.hardening_gamma "
                         "(a value-hardening preset is needed)")
    base_levels = base.get("n_values") or len(base.get("values", ())) or 1
    span = int(base["steps_per_value"]) * int(base_levels)
    levels = int(chosen.get("levels", base_levels))
    if levels < 2 or levels > span:
        raise ValueError(f"search_space.hardening.levels: {levels} levels do not fit the base schedule's {span} "
                         f"steps; use 2 to {span}")
    values_list = base.get("values") or ()
    start = float(chosen.get("gamma_start", base.get("start", values_list[0] if values_list else 0.001)))
    end = float(chosen.get("gamma_end", base.get("end", values_list[-1] if values_list else 5.0)))
    spacing = chosen.get("spacing", base["kind"] if base["kind"] != "custom" else "linear")
    if spacing not in ("linear", "geometric"):
        raise ValueError(f"search_space.hardening.spacing: {spacing!r}; use linear or geometric")
    # the new staircase spans the base one exactly: levels that do not divide it share it (a step more or less)
    length = {"steps_per_value": span // levels} if span % levels == 0 else {"steps": span}
    return {"kind": spacing, "start": start, "end": end, "n_values": levels, **length,
            "start_step": int(base.get("start_step", 0))}


def _phase_split(raw: dict, share: float) -> None:
    """HL's phase boundary and the time window's start, both moved to ``share`` of the schedule's steps."""
    method, data = raw.get("method") or {}, raw.get("data") or {}
    if method.get("name") != "hybrid":
        raise ValueError(f"search_space.{PHASE_KEY}: the base preset is not a hybrid (HL) preset; it has no phase "
                         f"split")
    if not 0 < share < 1:
        raise ValueError(f"search_space.{PHASE_KEY}: {share} is not a share of the steps; use a value in (0, 1)")
    boundary = round(share * int(raw["trainer"]["max_steps"]))
    method["supervised_steps"] = boundary
    data["time_window"] = {**(data.get("time_window") or {}), "start_step": boundary}


def overrides_for(values: dict[str, Any]) -> list[str]:
    """``key=value`` overrides for the config paths among ``values`` (JSON values are valid YAML)."""
    return [f"{key}={json.dumps(value)}" for key, value in values.items()
            if key not in HARDENING_KEYS and key not in (PRESET_KEY, PHASE_KEY)]


def trial_raw(spec: SweepSpec, values: dict[str, Any], *, seed: int | None = None,
              dataset: str | None = None, validation_dataset: str | None = None,
              max_trajectories: int | None = None) -> dict:
    """The raw config mapping of a trial, before validation (``max_trajectories``: what its budget bought of
    ``dataset``)."""
    base = values.get(PRESET_KEY, spec.base)
    raw = read_preset(base, spec.types)
    raw.setdefault("name", base)
    fixed = {**spec.overrides, **spec.preset_overrides.get(base, {})}
    overrides = [f"{k}={json.dumps(v)}" for k, v in fixed.items()] + overrides_for(values)
    if seed is not None:
        overrides.append(f"trainer.seed={seed}")
    if dataset is not None:
        overrides.append(f"data.dataset={json.dumps(dataset)}")
    if validation_dataset is not None:
        overrides.append(f"data.validation_dataset={json.dumps(validation_dataset)}")
    if max_trajectories is not None:
        overrides.append(f"data.max_trajectories={max_trajectories}")
    raw = apply_overrides(raw, overrides)
    hardening = _hardening(raw, values)
    if hardening is not None:
        raw["method"]["hardening_gamma"] = hardening
    if PHASE_KEY in values:
        _phase_split(raw, float(values[PHASE_KEY]))
    return raw


def trial_config(spec: SweepSpec, values: dict[str, Any], steps: int | None, **data):
    """The validated config of a trial, every schedule rescaled to ``steps`` (None: the preset's own)."""
    config = validate(trial_raw(spec, values, **data))
    return config if steps is None else scale_to_steps(config, steps, name="budget.steps")


def _probe_values(spec: SweepSpec) -> list[dict[str, Any]]:
    """Value sets that touch every choice and both ends of every range (one parameter moved at a time)."""
    first = {}
    for key, param in spec.search_space.items():
        first[key] = param.values[0] if isinstance(param, Choice) else param.low
    probes = [dict(first)]
    for key, param in spec.search_space.items():
        options = param.values[1:] if isinstance(param, Choice) else [param.high]
        probes += [{**first, key: option} for option in options]
    return probes


def check_space(spec: SweepSpec) -> None:
    """Refuse a search space the base preset cannot take, naming the parameter (checked at the spec's step
    budget when it is one, else at the preset's own length; with a wall-clock budget, a ``data.max_trajectories``
    below the ground-truth rule's minimum too), and each of ``first_trials``."""
    steps = spec.budget.steps
    for values in _probe_values(spec):
        try:
            config = trial_config(spec, values, steps)
            if spec.budget.seconds is not None and uses_supervised(config.method):
                spec.ground_truth.refuse_cap(config.data.max_trajectories)
        except ValueError as exc:
            moved = [k for k in values if str(k) in str(exc)] or list(values)
            raise ValueError(f"search_space.{moved[0]}: the base preset {spec.base} refuses {values}: {exc}") from None
    for i, values in enumerate(spec.first_trials):
        try:
            trial_config(spec, values, steps)
        except ValueError as exc:
            raise ValueError(f"first_trials[{i}]: the base preset {spec.base} refuses {values}: {exc}") from None
