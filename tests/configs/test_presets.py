"""Presets compose with type configurations, checked against ``data/legacy_presets.json``: the fully resolved
config of every preset name shipped before they composed (issue 28).

A preset is one method and schedule; ``types`` (``--types a,na``, a spec's ``types``) applies a type
configuration from the game's type table ``configs/presets/<game>/types.yaml``. The fixture was written by
:func:`snapshot` (``.venv/bin/python tests/configs/test_presets.py``) at the commit before the 27 type-pair
copies (``intersection/<method>-<schedule>-<types>``) were removed, and must not be regenerated: it is the
record the new spelling is checked against. Every name in it either still loads to exactly its config, field
by field, or is refused naming the new spelling, which loads to that config field by field but for ``name``
(the preset's) and ``description`` (which names the types).
"""

from __future__ import annotations

import json
import typing
from pathlib import Path

import pytest

from configs import list_presets, load_config
from configs.experiment import Method
from configs.loader import PRESET_DIR, read_preset, type_table

LEGACY = Path(__file__).resolve().parent / "data" / "legacy_presets.json"


def resolved(name: str) -> dict:
    """The config a preset name loads to, as plain JSON data (what the fixture holds per name)."""
    return load_config(name).model_dump(mode="json")


def snapshot() -> dict[str, dict]:
    """Every shipped preset name -> its resolved config (how the fixture was made)."""
    return {name: resolved(name) for name in list_presets()}


#: config fields added after the fixture was written, with their defaults: at its default, such a field is what
#: every config had before it existed, so the fixture's lack of it is no difference
ADDED_LATER = {"trainer.reproducible": False, "trainer.schedule_clock": [],
               # Pontryagin rollouts' further ingredients (modules/pontryagin.py), off
               "method.normalisers.hji": None, "method.normalisers.boundary": None,
               "method.normalisers.boundary_costate": None, "method.boundary_norm": "l1",
               "method.residual_resample": False, "method.target_refresh_steps": 1, "method.pretrain_steps": 0,
               "method.costate_head": False, "method.normalisers.costate_consistency": None,
               # learnable activation slopes (modules/networks.py), off
               "network.slope_scale": None}


def _differences(got: dict, want: dict, prefix: str = "") -> list[str]:
    """Dotted paths where two resolved configs differ (field by field, so a failure names the field)."""
    out = []
    for key in sorted(set(got) | set(want)):
        path = f"{prefix}{key}"
        a, b = got.get(key, "<absent>"), want.get(key, "<absent>")
        if isinstance(a, dict) and isinstance(b, dict):
            out += _differences(a, b, path + ".")
        elif b == "<absent>" and path in ADDED_LATER and a == ADDED_LATER[path]:
            continue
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


RETIRED = sorted(set(LEGACY_CONFIGS) - set(list_presets()))
INTERSECTION = [name for name in list_presets() if read_preset(name)["game"]["name"] == "intersection"]
PAIRS = ("a,a", "a,na", "na,a", "na,na")


def _new_spelling(name: str) -> tuple[str, str]:
    """``intersection/hl-fast-na-a`` -> ``("intersection/hl-fast", "na,a")``."""
    for pair in PAIRS:
        suffix = "-" + pair.replace(",", "-")
        if name.endswith(suffix):
            return name.removesuffix(suffix), pair
    raise AssertionError(f"{name} is not a type-pair copy")


def test_the_type_pair_copies_are_gone_and_nothing_else():
    assert len(RETIRED) == 27
    # the 32 that stayed, plus the presets added since (each a method, not a type pair's copy)
    assert set(list_presets()) - set(LEGACY_CONFIGS) == {"intersection/pr-pno-fast", "narrow_road/pr-pno-fast",
                                                         "intersection_types/pr-pno-fast", "intersection/hl-450s",
                                                         "intersection/vh-450s", "intersection/sl-450s",
                                                         "intersection/pr-450s"}
    assert {_new_spelling(name)[1] for name in RETIRED} == {"a,na", "na,a", "na,na"}
    assert all(_new_spelling(name)[0] in LEGACY_CONFIGS for name in RETIRED)


@pytest.mark.parametrize("name", RETIRED)
def test_a_retired_name_is_refused_naming_the_new_spelling_which_loads_to_its_former_config(name):
    preset, pair = _new_spelling(name)
    with pytest.raises(ValueError) as err:
        load_config(name)
    assert str(err.value) == (f"preset: {name!r} is no longer a preset of its own; write {preset} with types {pair} "
                              f"(nashlab train {preset} --types {pair}; a spec names {preset} and lists {pair} in its "
                              f"types)")
    now = resolved_at(preset, pair)
    assert _differences(now, LEGACY_CONFIGS[name]) == [f"description: {now['description']!r} != "
                                                       f"{LEGACY_CONFIGS[name]['description']!r}",
                                                       f"name: {preset!r} != {name!r}"]
    assert f"({pair})" in now["description"] and "(a,a)" not in now["description"]


def resolved_at(preset: str, types: str) -> dict:
    return load_config(preset, types=types).model_dump(mode="json")


@pytest.mark.parametrize("name", INTERSECTION)
def test_every_intersection_preset_is_tuned_as_the_type_table_says_for_a_a(name):
    """The table's (a,a) sections are what the presets hold, so ``--types a,a`` changes nothing."""
    assert resolved_at(name, "a,a") == resolved(name)


@pytest.mark.parametrize("name", INTERSECTION)
@pytest.mark.parametrize("pair", PAIRS[1:])
def test_every_intersection_preset_loads_at_every_type_configuration(name, pair):
    config = load_config(name, types=pair)
    assert list(config.game.params["types"]) == pair.split(",") and config.name == name
    base = load_config(name)  # the schedule is the preset's: only types, output scale and normalisers change
    assert config.model_dump(exclude={"game", "network", "method", "description"}) == \
        base.model_dump(exclude={"game", "network", "method", "description"})
    assert config.network.model_dump(exclude={"output_scale"}) == base.network.model_dump(exclude={"output_scale"})
    assert config.method.model_dump(exclude={"normalisers"}) == base.method.model_dump(exclude={"normalisers"})


def test_the_type_table_holds_a_section_per_method_with_only_output_scale_and_normalisers():
    table = type_table("intersection")
    methods = {typing.get_args(m.model_fields["name"].annotation)[0]
               for m in typing.get_args(typing.get_args(Method)[0])}
    assert list(table) == list(PAIRS)
    for pair, sections in table.items():
        assert set(sections) == methods - {"pontryagin"}, pair  # PR: only the types change
        for method, section in sections.items():
            assert set(section) <= {"network", "method"} and set(section.get("network", {})) <= {"output_scale"}
            assert set(section["method"]) == {"normalisers"}, (pair, method)
    assert type_table("narrow_road") is None and type_table("intersection_types") is None


def test_types_go_under_the_overrides_and_only_a_game_with_a_type_table_takes_them():
    config = load_config("intersection/ssl-fast", ["method.normalisers.hji=7", "network.output_scale=0.5"],
                         types="na, na")
    assert (config.method.normalisers.boundary.value, config.method.normalisers.hji.value) == (2.5, 7)
    assert config.network.output_scale == 0.5 and config.game.params["types"] == ["na", "na"]
    assert load_config("intersection/pr-fast", types="na,a").model_dump(exclude={"game", "description"}) == \
        load_config("intersection/pr-fast").model_dump(exclude={"game", "description"})
    with pytest.raises(ValueError, match=r"^types: 'a,b' is not a type configuration of intersection; choose one of "
                                         r"a,a, a,na, na,a, na,na$"):
        load_config("intersection/hl-fast", types="a,b")
    for name in ("narrow_road/hl-fast", "intersection_types/hl-fast", "toy/hl"):
        with pytest.raises(ValueError, match=rf"^types: {name} is a \w+ preset, whose game has no type configurations"):
            load_config(name, types="a,na")


def test_the_type_table_is_not_a_preset():
    assert (PRESET_DIR / "intersection" / "types.yaml").is_file() and "intersection/types" not in list_presets()
    with pytest.raises(ValueError, match=r"^preset: 'intersection/types' is the type table of intersection's presets"):
        load_config("intersection/types")


def test_a_preset_file_of_ones_own_takes_types_too(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("extends: intersection/hl-quick\ndescription: mine (a,a)\ntrainer: {seed: 3}\n")
    config = load_config(str(path), types="a,na")
    assert config.description == "mine (a,na)" and config.trainer.seed == 3
    assert config.method.normalisers.boundary.value == 5 and config.network.output_scale == 0.1


def test_nashlab_train_refuses_a_retired_name_with_the_new_spelling_exit_2(tmp_path, capsys):
    from service.cli import main

    workdir = tmp_path / "work"
    assert main(["train", "intersection/vh-reference-na-na", "--workdir", str(workdir)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("nashlab train: error: preset: 'intersection/vh-reference-na-na' is no longer a preset of its own; "
                   "write intersection/vh-reference with types na,na (nashlab train intersection/vh-reference --types "
                   "na,na; a spec names intersection/vh-reference and lists na,na in its types)")
    assert main(["train", "narrow_road/hl-fast", "--types", "a,na", "--workdir", str(workdir)]) == 2
    assert capsys.readouterr().err.startswith("nashlab train: error: types: narrow_road/hl-fast is a narrow_road")
    assert not workdir.exists()


if __name__ == "__main__":  # the fixture's making; see the module docstring before running it
    LEGACY.parent.mkdir(exist_ok=True)
    LEGACY.write_text(json.dumps(snapshot(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {LEGACY}")
