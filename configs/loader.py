"""YAML presets, ``--set`` overrides and strict loading into :class:`~configs.experiment.ExperimentConfig`.

A preset is ``configs/presets/<name>.yaml`` (``name`` may contain ``/``, e.g. ``intersection/hl-reference``)
or a path to any YAML file. A preset may start with ``extends: <other preset>``: the other preset is read
first and this file's keys are merged into it (mappings recursively, everything else replaced).

A preset is one method and schedule; ``types`` (``"a,na"``; ``nashlab train PRESET --types a,na``, a spec's
``types``) picks a type configuration of a game that has them: ``configs/presets/<game>/types.yaml`` (the
game's type table, not a preset) holds per configuration and method the output scale and normalisers, merged
over the preset as an ``extends`` child is, and ``game.params.types`` is set. The former per-configuration
copies (``intersection/hl-fast-a-na``) are refused naming this spelling.

Overrides are ``key.sub=value`` strings; the value is parsed as YAML (``3``, ``2.0e-5``, ``2e-5``, ``l1``,
``[a, na]``, ``{kind: cosine, start: 1e-3, end: 1e-5, steps: 5000}``, ``null``).

Every problem is a ``ValueError`` whose message names the field and the fix, raised before any work starts.
"""

from __future__ import annotations

import json
import re
import typing
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from configs.experiment import ExperimentConfig

PRESET_DIR = Path(__file__).resolve().parent / "presets"


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads ``2e-5`` (no dot) as a float, as YAML 1.2 and every user do."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                  |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                  |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                  |[-+]?\.(?:inf|Inf|INF)
                  |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."),
)


def parse_value(text: str) -> Any:
    """A ``--set`` value: YAML scalar, list or mapping."""
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        raise ValueError(f"override value {text!r} is not valid YAML ({exc.problem}); quote it or fix the syntax") \
            from None


#: the file of a game's preset folder that holds its type configurations (``types``), not a preset
TYPE_TABLE = "types.yaml"


def list_presets() -> list[str]:
    """Names of all shipped presets."""
    return sorted(str(p.relative_to(PRESET_DIR).with_suffix("")) for p in PRESET_DIR.rglob("*.yaml")
                  if p.name != TYPE_TABLE)


def _read_yaml(path: Path) -> dict:
    try:
        raw = yaml.load(path.read_text(), Loader=_Loader) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"preset: {path} is not valid YAML: {exc}") from None
    if not isinstance(raw, dict):
        raise ValueError(f"preset: {path} must hold a mapping at the top level")
    return raw


def type_table(game: str | None) -> dict[str, dict] | None:
    """``{"a,na": {method name: overlay}}``: the type configurations of ``game``'s presets, or None when the
    game has none (its player types are fixed, or in the state as in ``intersection_types``)."""
    path = PRESET_DIR / str(game) / TYPE_TABLE
    return _read_yaml(path) if game and path.is_file() else None


def _retired(name: str) -> tuple[str, str] | None:
    """``(preset, types)`` when ``name`` is a former per-configuration copy of a preset (``<preset>-a-na``)."""
    for preset in list_presets():
        pair = name.removeprefix(preset + "-").replace("-", ",")
        if name.startswith(preset + "-") and pair in (type_table(read_preset(preset)["game"]["name"]) or {}):
            return preset, pair
    return None


def _preset_path(name: str) -> Path:
    path = Path(name)
    if path.suffix in (".yaml", ".yml") and path.exists():
        return path
    shipped = PRESET_DIR / f"{name}.yaml"
    if shipped.exists() and shipped.name != TYPE_TABLE:
        return shipped
    if shipped.name == TYPE_TABLE and shipped.exists():
        raise ValueError(f"preset: {name!r} is the type table of {shipped.parent.name}'s presets, not a preset; "
                         f"pick a type configuration with types, e.g. --types a,na")
    retired = _retired(name)
    if retired is not None:
        preset, pair = retired
        raise ValueError(f"preset: {name!r} is no longer a preset of its own; write {preset} with types {pair} "
                         f"(nashlab train {preset} --types {pair}; a spec names {preset} and lists {pair} in its "
                         f"types)")
    close = [p for p in list_presets() if name.split("/")[-1] in p] or list_presets()
    raise ValueError(f"preset: {name!r} is neither a shipped preset nor a YAML file; choose one of {close}")


def check_preset(name: str) -> None:
    """Refuse, as loading would, a name that is neither a shipped preset nor a YAML file (specs check theirs
    when they are read)."""
    _preset_path(name)


def _merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for key, value in top.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _read(name: str, chain: tuple[str, ...]) -> dict:
    path = _preset_path(name)
    if str(path) in chain:
        raise ValueError(f"preset: {name!r} extends itself through {' -> '.join(chain)}; break the cycle")
    raw = _read_yaml(path)
    parent = raw.pop("extends", None)
    if parent is not None:
        raw = _merge(_read(parent, (*chain, str(path))), raw)
    return raw


def read_preset(name: str, types: str | None = None) -> dict:
    """The raw mapping of a preset with its ``extends`` chain resolved and, with ``types`` (``"a,na"``), that
    type configuration applied (:func:`with_types`)."""
    raw = _read(name, ())
    return raw if types is None else with_types(raw, types, name)


def with_types(raw: dict, types: str, preset: str = "the preset") -> dict:
    """``raw`` at the type configuration ``types``: ``game.params.types`` set and the game's type table's
    section for the preset's method merged over it (output scale, normalisers); the description names the
    configuration instead of the preset's own."""
    game = (raw.get("game") or {}).get("name")
    table = type_table(game)
    if table is None:
        raise ValueError(f"types: {preset} is a {game} preset, whose game has no type configurations to pick; "
                         f"leave types out")
    pair = ",".join(t.strip() for t in str(types).split(","))
    if pair not in table:
        raise ValueError(f"types: {types!r} is not a type configuration of {game}; choose one of {', '.join(table)}")
    method = (raw.get("method") or {}).get("name")
    out = _merge(raw, (table[pair] or {}).get(method) or {})
    out = _merge(out, {"game": {"params": {"types": pair.split(",")}}})
    own = ((raw.get("game") or {}).get("params") or {}).get("types")
    description = str(raw.get("description", ""))
    if own is not None and f"({','.join(own)})" in description:
        out["description"] = description.replace(f"({','.join(own)})", f"({pair})")
    elif description and own != pair.split(","):
        out["description"] = f"{description}, types ({pair})"
    return out


def apply_overrides(raw: dict, overrides: typing.Iterable[str]) -> dict:
    """``raw`` with each ``key.sub=value`` applied (new keys are created; the schema judges them)."""
    out = json.loads(json.dumps(raw))  # deep copy
    for item in overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key or any(not part for part in key.split(".")):
            raise ValueError(f"override {item!r}: write it as key.sub=value, e.g. trainer.max_steps=1000")
        node = out
        parts = key.split(".")
        for depth, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                where = ".".join(parts[:depth + 1])
                raise ValueError(f"override {item!r}: {where} is {child!r}, not a mapping; set {where} as a whole, "
                                 f"e.g. {where}={{kind: constant, value: 1.0}}")
            node = child
        node[parts[-1]] = parse_value(text)
    return out


def _models_in(annotation) -> list[type[BaseModel]]:
    """The model classes an annotation (plain, optional, annotated or a union) can hold."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in typing.get_args(annotation) for m in _models_in(arg)]


def _tag_of(model: type[BaseModel]) -> str | None:
    for key in ("kind", "name"):
        field = model.model_fields.get(key)
        if field is not None and typing.get_origin(field.annotation) is typing.Literal:
            return typing.get_args(field.annotation)[0]
    return None


def _walk(loc) -> tuple[list[str], type[BaseModel] | None, list[type[BaseModel]]]:
    """Dotted path of an error location (union tags dropped), the model the last key was looked up in, and
    the model classes the located field can hold."""
    model, owner, members, path, loc = ExperimentConfig, None, [], [], list(loc)
    while loc:
        part = loc.pop(0)
        owner, members = model, []
        path.append(str(part))
        if model is None or not isinstance(part, str) or part not in model.model_fields:
            model = None
            continue
        members = _models_in(model.model_fields[part].annotation)
        model = members[0] if len(members) == 1 else None
        if len(members) > 1 and loc:  # a discriminated union: pydantic puts the tag next
            tag = loc.pop(0)
            model = next((m for m in members if _tag_of(m) == tag), None)
    return path, owner, members


def _explain(error: dict) -> str:
    """One line for one pydantic error: dotted path, what is wrong, and the fix."""
    path, owner, members = _walk(error["loc"])
    where = ".".join(path) or "config"
    kind, message = error["type"], error["msg"]
    tags = [t for t in map(_tag_of, members) if t]
    if kind == "extra_forbidden":
        parent = ".".join(path[:-1])
        known = f"; known keys{' of ' + parent if parent else ''}: {', '.join(owner.model_fields)}" if owner else ""
        hint = "; YAML needs a space after ':' in {key: value}" if ":" in path[-1] else ""
        return f"{where}: unknown key{known}{hint}"
    if kind == "missing":
        return f"{where}: missing; add it to the preset or pass --set {where}=VALUE"
    if kind == "value_error":  # a model's own check: its message names the field, or the model's path is added
        message = message.removeprefix("Value error, ")
        return message if not path or message.startswith(where) else f"{where}: {message}"
    if "constant" in tags:
        return (f"{where}: a schedule is a number or a mapping with kind: one of {', '.join(tags)} "
                f"(got {error.get('input')!r})")
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        return f"{where}: {message}"
    return f"{where}: {message} (got {error.get('input')!r})"


def validate(raw: dict) -> ExperimentConfig:
    """Strict validation of a raw mapping (JSON semantics: integers may fill floats, nothing else coerces)."""
    try:
        return ExperimentConfig.model_validate_json(json.dumps(raw))
    except ValidationError as exc:
        lines = [_explain(e) for e in exc.errors()]
        raise ValueError("invalid config: " + "; ".join(lines)) from None


def load_config(preset: str, overrides: typing.Iterable[str] = (), types: str | None = None) -> ExperimentConfig:
    """Read ``preset`` at the type configuration ``types`` (None: the preset's own), apply ``overrides`` and
    validate; the config's ``name`` defaults to the preset's."""
    raw = read_preset(preset, types)
    raw.setdefault("name", preset)
    return validate(apply_overrides(raw, overrides))


def flatten(config: BaseModel) -> dict[str, str]:
    """Every field as ``dotted.path -> value`` text (MLflow params)."""
    out: dict[str, str] = {}

    def walk(prefix: str, value):
        if isinstance(value, dict) and value:
            for key, child in value.items():
                walk(f"{prefix}.{key}" if prefix else key, child)
        else:
            out[prefix] = json.dumps(value) if isinstance(value, list | dict) else str(value)

    walk("", config.model_dump(mode="json"))
    return out
