"""Name -> game constructor. A new game is one file in games/ plus one line here."""

from __future__ import annotations

import dataclasses

from games.base import DifferentialGame
from games.intersection import Intersection
from games.intersection_types import IntersectionTypes
from games.lq import LinearQuadratic
from games.narrow_road import NarrowRoad

GAMES: dict[str, type[DifferentialGame]] = {
    "intersection": Intersection,
    "intersection_types": IntersectionTypes,
    "narrow_road": NarrowRoad,
    "lq": LinearQuadratic,
}


def make_game(name: str, **params) -> DifferentialGame:
    """Build a registered game; unknown names and parameters raise ``ValueError`` naming the fix."""
    if name not in GAMES:
        raise ValueError(f"game: {name!r} is not a registered game; choose one of {sorted(GAMES)}")
    cls = GAMES[name]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(params) - set(fields))
    if unknown:
        raise ValueError(f"{unknown[0]}: is not a parameter of the {name} game; known: {', '.join(sorted(fields))}")
    return cls(**{k: _coerce(name, fields[k], v) for k, v in params.items()})


def _coerce(game: str, field: dataclasses.Field, value):
    """A parameter value as its field's type (CLI and YAML values arrive as strings, lists, ints)."""
    kind = field.type if isinstance(field.type, str) else getattr(field.type, "__name__", "")
    try:
        if kind == "float":
            if isinstance(value, bool):
                raise TypeError
            return float(value)  # accepts "inf"
        if kind == "str":
            if not isinstance(value, str):
                raise TypeError
            return value
    except (TypeError, ValueError):
        raise ValueError(f"{field.name}: {value!r} is not a {kind} (a parameter of the {game} game)") from None
    return value
