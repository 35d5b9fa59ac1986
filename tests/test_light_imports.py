"""Help, argument parsing and config validation stay light: no torch, Lightning, MLflow, pandas or scipy.

``nashlab --help`` took 2 s because building the parser imported torch; the HTTP API will validate specs
with ``configs/`` and must never load the trainer. Each check runs a fresh interpreter (this test process
has long imported torch) and reads what it imported.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from service.cli import COMMANDS

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "pytorch_lightning", "lightning", "mlflow", "pandas", "scipy")
SUBCOMMANDS = [name.rsplit(".", 1)[1].removesuffix("_cmd") for name in COMMANDS]

# prints which heavy packages are loaded after the code given as argv[1] ran
PROBE = f"""
import json, sys
exec(sys.argv[1])
print(json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)))
"""


def _heavy_after(code: str) -> list[str]:
    proc = subprocess.run([sys.executable, "-c", PROBE, code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.splitlines()[-1])


@pytest.mark.parametrize("argv", [["--help"], *([name, "--help"] for name in SUBCOMMANDS)], ids=" ".join)
def test_help_imports_no_heavy_package(argv):
    """The real command, ``python -X importtime -m service.cli ... --help``: every module it imported."""
    proc = subprocess.run([sys.executable, "-X", "importtime", "-m", "service.cli", *argv], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.startswith("usage: nashlab"), proc.stderr[-2000:]
    imported = {line.rsplit("|", 1)[1].strip().split(".")[0] for line in proc.stderr.splitlines()
                if line.startswith("import time:") and "|" in line}
    assert "service" in imported and "argparse" in imported  # the import log was read
    assert not imported & set(HEAVY), sorted(imported & set(HEAVY))


def test_building_every_parser_and_parsing_a_command_line_imports_no_heavy_package():
    code = ("from service.cli import build_parser\n"
            "args = build_parser().parse_args(['train', 'intersection/hl-fast', '--steps', '500', '--set', "
            "'network.activation=gelu'])\n"
            "assert args.steps == 500 and callable(args.func)\n"
            "build_parser().parse_args(['evaluate', '--model', 'm.pt', '--test', 'd', '--integrator', 'rk4'])\n"
            "build_parser().parse_args(['generate', 'intersection', '--out', 'o', '--strategies', 'reference'])")
    assert _heavy_after(code) == []


def test_configs_validate_and_rescale_every_preset_without_torch():
    """Importing configs and every module under it, loading every shipped preset (which builds its game) and
    rescaling it: the HTTP API's path."""
    code = ("import importlib, pkgutil, configs\n"
            "for module in pkgutil.walk_packages(configs.__path__, 'configs.'):\n"
            "    importlib.import_module(module.name)\n"
            "from configs import Budget, list_presets, load_config, scale_to_steps\n"
            "from configs.budget import smallest_budget\n"
            "for name in list_presets():\n"
            "    config = load_config(name)\n"
            "    config.game.build()\n"
            "    scale_to_steps(config, max(smallest_budget(config), 200))\n"
            "Budget(points=10**6).to_steps(load_config('intersection/hl-fast'))")
    assert _heavy_after(code) == []


@pytest.mark.parametrize("argv", [["sweep", "vh-hardening"], ["sweep", "table2-activation"],
                                  ["compare", "compare-default"]], ids=" ".join)
def test_spec_validation_answers_without_the_trainer(argv):
    """``--validate-only`` checks a spec against its presets (search space, budget) in a fresh interpreter
    without loading torch, MLflow, pandas or Optuna: what the HTTP API will do with every request."""
    code = (f"from service.cli import main\nassert main({[*argv, '--validate-only']!r}) == 0\n"
            "assert 'optuna' not in sys.modules")
    assert _heavy_after(code) == []
