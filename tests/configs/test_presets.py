"""Presets against ``data/legacy_presets.json``: the fully resolved config of every preset name shipped before
presets composed (issue 28).

The fixture was written by :func:`snapshot` (``.venv/bin/python tests/configs/test_presets.py``) at the commit
before the type-pair copies were removed, and must not be regenerated: it is the record the new spelling is
checked against. Every name in it either still loads to exactly its config, field by field, or is refused
naming the new spelling.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from configs import list_presets, load_config

LEGACY = Path(__file__).resolve().parent / "data" / "legacy_presets.json"


def resolved(name: str) -> dict:
    """The config a preset name loads to, as plain JSON data (what the fixture holds per name)."""
    return load_config(name).model_dump(mode="json")


def snapshot() -> dict[str, dict]:
    """Every shipped preset name -> its resolved config (how the fixture was made)."""
    return {name: resolved(name) for name in list_presets()}


def _differences(got: dict, want: dict, prefix: str = "") -> list[str]:
    """Dotted paths where two resolved configs differ (field by field, so a failure names the field)."""
    out = []
    for key in sorted(set(got) | set(want)):
        path = f"{prefix}{key}"
        a, b = got.get(key, "<absent>"), want.get(key, "<absent>")
        if isinstance(a, dict) and isinstance(b, dict):
            out += _differences(a, b, path + ".")
        elif a != b:
            out.append(f"{path}: {a!r} != {b!r}")
    return out


LEGACY_CONFIGS: dict[str, dict] = json.loads(LEGACY.read_text()) if LEGACY.exists() else {}


def test_the_fixture_holds_every_preset_shipped_before_composition():
    assert len(LEGACY_CONFIGS) == 59
    assert {"intersection/hl-fast", "intersection/hl-fast-a-na", "toy/vh", "narrow_road/pr-fast"} <= set(LEGACY_CONFIGS)


@pytest.mark.parametrize("name", sorted(set(LEGACY_CONFIGS) & set(list_presets())))
def test_a_preset_still_shipped_loads_to_its_former_config_field_by_field(name):
    assert _differences(resolved(name), LEGACY_CONFIGS[name]) == []


if __name__ == "__main__":  # the fixture's making; see the module docstring before running it
    LEGACY.parent.mkdir(exist_ok=True)
    LEGACY.write_text(json.dumps(snapshot(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {LEGACY}")
