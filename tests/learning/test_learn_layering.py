"""Imports follow games <- configs <- datamodules, modules <- evaluation <- sweeps <- service."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FORBIDDEN = {
    "games": {"configs", "datamodules", "modules", "evaluation", "sweeps", "service"},
    "configs": {"datamodules", "modules", "evaluation", "sweeps", "service"},
    "datamodules": {"modules", "evaluation", "sweeps", "service"},
    "modules": {"datamodules", "evaluation", "sweeps", "service"},
    "evaluation": {"sweeps", "service"},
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
