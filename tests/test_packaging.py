"""The package metadata and the lock agree: pyproject.toml states compatible ranges, requirements.lock (made by
scripts/lock.sh with uv) pins every package exactly with its sha256 hashes, every range admits its locked version,
and the lock's top-level requirements are pyproject's. Parsing only: nothing is installed or resolved."""

from __future__ import annotations

import platform
import re
import shlex
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.specifiers import SpecifierSet
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
LOCK_TEXT = (ROOT / "requirements.lock").read_text()
#: how uv's annotations name the project among the packages that require a locked one
PROJECT_VIA = f"{PROJECT['name']} (pyproject.toml)"
SHA256 = re.compile(r"sha256:[0-9a-f]{64}")


def lock_entries(text: str) -> list[dict]:
    """requirements.lock as pip reads it (backslash continuations joined, comments dropped), each entry with the
    requirement, its ``--hash`` values and the ``# via`` names uv annotated it with."""
    entries: list[dict] = []
    logical = ""
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("#"):
            if entries and not logical:  # an annotation of the entry above
                via = re.sub(r"^via\b", "", stripped.lstrip("#").strip()).strip()
                if via:
                    entries[-1]["via"].append(via)
            continue
        logical += " " + line.split(" #", 1)[0].rstrip().removesuffix("\\")
        if line.rstrip().endswith("\\"):
            continue
        if logical.strip():
            tokens = shlex.split(logical)
            assert not tokens[0].startswith("-"), f"requirements.lock: an option line {logical.strip()!r}"
            hashes = [t.removeprefix("--hash=") for t in tokens[1:] if t.startswith("--hash=")]
            others = [t for t in tokens[1:] if not t.startswith("--hash=")]
            assert not others, f"requirements.lock: {tokens[0]} has options other than --hash: {others}"
            entries.append({"requirement": Requirement(tokens[0]), "hashes": hashes, "via": []})
        logical = ""
    assert not logical.strip(), "requirements.lock ends in a continuation"
    return entries


ENTRIES = lock_entries(LOCK_TEXT)
LOCKED = {canonicalize_name(e["requirement"].name): e for e in ENTRIES}


def locked_version(entry: dict) -> Version:
    (spec,) = entry["requirement"].specifier
    return Version(spec.version)


def project_requirements() -> list[Requirement]:
    reqs = [Requirement(r) for r in PROJECT["dependencies"]]
    for extra in PROJECT.get("optional-dependencies", {}).values():
        reqs += [Requirement(r) for r in extra]
    return reqs


def test_the_lock_is_a_nonempty_list_of_distinct_packages():
    assert len(ENTRIES) >= len(project_requirements())
    assert len(LOCKED) == len(ENTRIES), "a package locked twice"


@pytest.mark.parametrize("entry", ENTRIES, ids=lambda e: e["requirement"].name)
def test_every_lock_entry_is_pinned_exactly_and_hashed(entry):
    req = entry["requirement"]
    specs = list(req.specifier)
    assert len(specs) == 1 and specs[0].operator == "==" and "*" not in specs[0].version, f"{req} is not exact"
    assert req.marker is None and not req.url, f"{req}: the lock is for one interpreter, plain pins only"
    assert entry["hashes"] and all(SHA256.fullmatch(h) for h in entry["hashes"]), f"{req}: no sha256 hashes"


@pytest.mark.parametrize("req", project_requirements(), ids=str)
def test_every_project_range_admits_its_locked_version(req):
    name = canonicalize_name(req.name)
    assert name in LOCKED, f"{req} (pyproject.toml) is not in requirements.lock"
    version = locked_version(LOCKED[name])
    assert req.specifier.contains(version, prereleases=True), f"{req} does not admit the locked {version}"
    assert not req.marker, f"{req}: markers would need a lock per environment"


def test_the_project_states_ranges_not_pins():
    pinned = [str(r) for r in project_requirements() if any(s.operator in ("==", "===") for s in r.specifier)]
    assert pinned == [], "pyproject.toml pins; requirements.lock is what pins"
    unbounded = [str(r) for r in project_requirements() if not any(s.operator == ">=" for s in r.specifier)]
    assert unbounded == [], "every range has a lower bound (the locked, tested version)"


def test_the_locks_top_level_requirements_are_pyprojects():
    top = {name for name, e in LOCKED.items() if PROJECT_VIA in e["via"]}
    assert top == {canonicalize_name(r.name) for r in project_requirements()}


def test_requires_python_admits_this_interpreter_and_the_locks_python():
    requires = SpecifierSet(PROJECT["requires-python"])
    assert requires.contains(platform.python_version()), (PROJECT["requires-python"], platform.python_version())
    lock_sh = (ROOT / "scripts" / "lock.sh").read_text()
    locked_for = re.search(r"--python-version (\S+)", lock_sh).group(1)
    assert requires.contains(locked_for), f"scripts/lock.sh locks for Python {locked_for}"


def test_the_lock_says_how_it_is_made_and_setup_installs_it_with_hashes():
    header = LOCK_TEXT.split("\n", 2)[:2]
    assert "bash scripts/lock.sh" in header[1], header
    lock_sh = (ROOT / "scripts" / "lock.sh").read_text()
    assert "--generate-hashes" in lock_sh and "-o requirements.lock" in lock_sh
    setup = (ROOT / "scripts" / "setup.sh").read_text()
    assert "--require-hashes -r requirements.lock" in setup
    assert re.search(r"pip install .*--no-deps.* -e \.", setup), "the project itself: nothing beyond the lock"
