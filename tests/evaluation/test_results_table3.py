"""The Table III kept in docs/results/table3 comes out of the models kept beside it, exactly.

`docs/results/table3/README.md` shows the tables and the command; this runs that command's report (the
paper's 150 starts, seed 0, no store: Table III alone) on the committed models and compares every cell's
collision count with the committed CSV's rows of those starts.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from evaluation.report import ReportSettings, build_report

RESULTS = Path(__file__).resolve().parents[2] / "docs" / "results" / "table3"
MODELS = RESULTS / "models"


@pytest.mark.slow
def test_committed_table3_is_what_the_committed_models_give(tmp_path):
    models = sorted(MODELS.glob("*.pt"))
    assert len(models) >= 4 and len(models) % 4 == 0  # whole methods: four type pairs each
    settings = ReportSettings(belief_models=tuple(map(str, models)), figures=False, log_to_mlflow=False)
    result = build_report(f"sqlite:///{tmp_path / 'none' / 'mlflow.db'}", tmp_path / "out", settings)
    assert set(result["tables"]) == {"table3"}
    measured = result["tables"]["table3"].numbers
    kept = pd.read_csv(RESULTS / "cells.csv")
    kept = kept[kept["starts_seed"] == 0].drop(columns="starts_seed")  # the paper's 150 starts
    key = ["true_types", "p", "method", "decision"]
    merged = measured.merge(kept, on=key, suffixes=("", "_kept"), how="outer", indicator=True)
    assert (merged["_merge"] == "both").all(), merged[merged["_merge"] != "both"][key]
    assert (merged["collisions"] == merged["collisions_kept"]).all(), merged[key + ["collisions", "collisions_kept"]]
    assert set(merged["n"]) == {150}
    assert not (tmp_path / "none").exists()
