"""The README's main job (scripts/main_job.sh) end to end, shrunk: the default comparison at test size."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

from tests.sweeps.conftest import shrink

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_main_job_runs_the_default_comparison_and_prints_table_1(tmp_path):
    spec = shrink("compare-default", seeds=[0])
    raw = spec.model_dump(mode="json")
    raw["methods"] = [m for m in raw["methods"] if m["label"] in ("SL", "SSL")]  # two cells keep it short
    spec_file = tmp_path / "spec.json"
    spec_file.write_text(json.dumps(raw))
    env = {**os.environ, "NASHLAB_WORKDIR": str(tmp_path / "work"), "SPEC": str(spec_file), "WORKERS": "1"}
    proc = subprocess.run(["bash", str(ROOT / "scripts" / "main_job.sh")], capture_output=True, text=True, env=env,
                          timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout
    assert "Generalization and safety performance" in out  # Table I's caption
    assert out.count("| X_GT | (a,a) |") == 2 and out.count("| X_XP | (a,a) |") == 2
    assert f"browse: nashlab ui --workdir {tmp_path / 'work'}" in out
    assert "/runs?workflowType=machine_learning" in out
    assert (tmp_path / "work" / "mlflow.db").exists()
    assert (tmp_path / "work" / "studies" / spec.name / "report" / "table1.csv").exists()
