"""Imports follow games <- configs <- datamodules, modules <- evaluation <- training <- sweeps <- service."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {
    "games": {"configs", "datamodules", "modules", "evaluation", "training", "sweeps", "service"},
    "configs": {"datamodules", "modules", "evaluation", "training", "sweeps", "service"},
    "datamodules": {"modules", "evaluation", "training", "sweeps", "service"},
    "modules": {"datamodules", "evaluation", "training", "sweeps", "service"},
    "evaluation": {"training", "sweeps", "service"},
    "training": {"sweeps", "service"},
    "sweeps": {"service"},
}


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_does_not_import_upward(package):
    for path in (ROOT / package).rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else []
            for name in names:
                assert name.split(".")[0] not in FORBIDDEN[package], f"{path.relative_to(ROOT)} imports {name}"


PACKAGES = sorted(FORBIDDEN) + ["service"]


def _imports(path: Path) -> set[str]:
    """Every module ``path`` imports (at module level or inside a function), as dotted names."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def _module_graph() -> dict[str, set[str]]:
    """Module -> the project's modules it imports (``a.b`` for ``a/b.py`` or ``a/b/__init__.py``)."""
    modules = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return {name: {m for m in _imports(path) if m in modules and m != name} for name, path in modules.items()}


def find_circle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of ``graph`` (module -> modules it imports) as a path back to its start, or None."""
    state: dict[str, int] = {}  # 1 on the current path, 2 done

    def visit(node, path):
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt, [*path, nxt])):
                return found
        state[node] = 2
        return None

    for name in sorted(graph):
        if name not in state and (found := visit(name, [name])):
            return found
    return None


def test_no_import_circle():
    """Every import points one way: no module reaches itself through the modules it imports."""
    circle = find_circle(_module_graph())
    assert circle is None, "import circle: " + " -> ".join(circle or [])


def test_import_circle_is_seen(tmp_path):
    """The check finds a circle made of a function-level import (as service/compare_cmd <-> sweep_cmd was)."""
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("def f():\n    from pkg.b import g\n")
    b.write_text("from pkg.a import f\n")
    graph = {"pkg.a": {m for m in _imports(a) if m in ("pkg.a", "pkg.b")},
             "pkg.b": {m for m in _imports(b) if m in ("pkg.a", "pkg.b")}, "pkg.c": {"pkg.a"}}
    assert find_circle(graph) == ["pkg.a", "pkg.b", "pkg.a"]
    assert find_circle({"x": {"y"}, "y": set()}) is None


@pytest.mark.parametrize("package", PACKAGES)
def test_tests_mirror_the_packages(package):
    """Each package has its tests folder, named as the package."""
    assert (ROOT / "tests" / package).is_dir(), f"tests/{package}/ is missing: the tests mirror the packages"
