"""``nashlab paper``: the paper's comparisons run in order, one report over all their cells with the published
numbers beside, a rerun that trains nothing, and refusals before any cell runs."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from mlflow.tracking import MlflowClient

from service.cli import main
from tests.sweeps.conftest import shrink


def _spec_file(tmp_path, name, labels, types=None):
    spec = shrink(name, seeds=[0]).model_dump(mode="json")
    spec["methods"] = [m for m in spec["methods"] if m["label"] in labels]
    if types is not None:
        spec["types"] = types
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(spec))
    return str(path)


def _runs(stores):
    client = MlflowClient(tracking_uri=stores.tracking_uri)
    experiment = client.get_experiment_by_name("nashlab")
    return {r.info.run_id for r in client.search_runs([experiment.experiment_id])}


@pytest.mark.slow
def test_paper_runs_its_comparisons_then_one_report_with_the_published_numbers_and_resumes(stores, tmp_path,
                                                                                          capsys):
    # Table I's own spec (tanh presets), at one type pair; compare-default's HL is GELU since 2026-12-24, a
    # Table II (activation) cell when reported beside paper-table2
    table1 = _spec_file(tmp_path, "paper-table1", {"HL"}, types=["a,a"])
    table2 = _spec_file(tmp_path, "paper-table2", {"HL-relu", "HL-L1"})
    out = tmp_path / "paper"
    argv = ["paper", "--specs", table1, table2, "--workdir", str(stores.workdir), "--out", str(out), "--no-belief",
            "--no-figures", "--progress-seconds", "1"]
    assert main(argv) == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    assert "paper Col.%" in printed and "Hybrid (paper)" in printed

    t1 = pd.read_csv(out / "table1.csv").set_index(["domain", "types", "method"])
    # both specs' tanh cells are in one Table I: HL (L2, hl-fast's norm) of the first, HL with L1 of the second
    assert {("gt", "a,a", "HL (L2)"), ("gt", "a,a", "HL"), ("xp", "a,a", "HL (L2)")} <= set(t1.index)
    assert t1.loc[("gt", "a,a", "HL"), "paper_collisions_pct"] == 0.0
    assert t1.loc[("xp", "a,a", "HL (L2)"), "paper_value_mae"] == 0.41
    t2 = pd.read_csv(out / "table2.csv").set_index("method")
    assert t2.loc["HL", "paper_activation_relu_pct"] == 19.8 and t2.loc["HL", "paper_norm_L2_pct"] == 0.4
    assert t2.loc["HL", "activation_relu_n"] == 4 and t2.loc["HL", "norm_L2_n"] == t2.loc["HL", "norm_L1_n"] == 4

    timings = json.loads((stores.workdir / "paper-runs.json").read_text())
    assert [t["spec"] for t in timings] == ["paper-table1", "paper-table2"] and all(t["done"] for t in timings)
    trained = _runs(stores)
    assert len(trained) == 3 + 2  # one run per cell, plus each comparison's parent run

    # rerun: nothing trains again, the report is rebuilt, the timings grow
    assert main(argv) == 0, capsys.readouterr().err
    assert "nothing left to run" in capsys.readouterr().err
    assert _runs(stores) == trained
    assert len(json.loads((stores.workdir / "paper-runs.json").read_text())) == 4


@pytest.mark.parametrize("argv, words", [
    (["--specs", "table2-activation"], "kind: this is a sweep spec, not a comparison"),
    (["--specs", "paper-table4", "paper-table4"], "--specs: "),
    (["--specs", "no-such-spec"], "neither a shipped spec nor a YAML file"),
    (["--workers", "0"], "--workers: 0"),
    (["--budget", "ten minutes"], "--budget: "),
])
def test_paper_refuses_bad_input_before_any_cell(argv, words, tmp_path, capsys):
    workdir = tmp_path / "work"
    assert main(["paper", *argv, "--workdir", str(workdir)]) == 2
    assert words in capsys.readouterr().err
    assert not workdir.exists()


def test_paper_default_specs_are_valid(capsys):
    assert main(["paper", "--validate-only"]) == 0
    assert "paper-table1, paper-table2, paper-table4: valid" in capsys.readouterr().out
