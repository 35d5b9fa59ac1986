"""Name -> game constructor. A new game is one file in games/ plus one line here."""

from __future__ import annotations

from games.base import DifferentialGame
from games.intersection import Intersection
from games.lq import LinearQuadratic
from games.narrow_road import NarrowRoad

GAMES: dict[str, type[DifferentialGame]] = {
    "intersection": Intersection,
    "narrow_road": NarrowRoad,
    "lq": LinearQuadratic,
}


def make_game(name: str, **params) -> DifferentialGame:
    """Build a registered game; unknown names and parameters raise ``ValueError`` naming the fix."""
    if name not in GAMES:
        raise ValueError(f"game: {name!r} is not a registered game; choose one of {sorted(GAMES)}")
    cls = GAMES[name]
    import dataclasses

    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(params) - fields)
    if unknown:
        raise ValueError(f"game parameter {unknown[0]!r} is unknown for {name}; known: {sorted(fields)}")
    return cls(**params)
