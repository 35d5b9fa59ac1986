"""The README's main job (scripts/main_job.sh) end to end, shrunk: ground truth, HL training, evaluation."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_main_job_runs_end_to_end(tmp_path):
    env = {**os.environ, "NASHLAB_WORKDIR": str(tmp_path / "work"), "N_TRAIN": "6", "N_TEST": "3",
           "MAX_TIME": "20s", "THREADS": "1"}
    proc = subprocess.run(["bash", str(ROOT / "scripts" / "main_job.sh")], capture_output=True, text=True, env=env,
                          timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "avoidable collisions:" in proc.stdout
    summaries = list((tmp_path / "work" / "evaluations").glob("*/summary.json"))
    assert len(summaries) == 1
    metrics = json.loads(summaries[0].read_text())["metrics"]
    assert metrics["n_starts"] == 3
    assert 0 <= metrics["avoidable_collisions"] <= metrics["collisions"] <= 3
    assert "collisions_continuous" in metrics and 0.0 <= metrics["avoidable_collision_rate_lo"] <= 1.0
    assert (tmp_path / "work" / "mlflow.db").exists()
