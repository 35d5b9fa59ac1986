"""`nashlab evaluate --nash-gap`: the Nash gap metrics in summary.json, trajectories.csv, the model's MLflow run
(a real sqlite store) and Table I of `nashlab report`; evaluations without it have no such metric or column."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pandas as pd
import pytest
from eval_helpers import identity, save_model, tiny_model, write_dataset

from evaluation.pipeline import NashGapSettings
from evaluation.records import Record
from evaluation.tables import table1
from games.registry import make_game
from service.cli import main

STATS = ("mean", "median", "max", "rel_mean", "rel_median", "rel_max")
#: a short closed loop and few iterations keep the test quick; the gap is still that of the real pipeline
FAST = ("--rollout-steps", "20", "--no-figure", "--threads", "1")


def _run(client, exp_id, tmp_path, method, seed):
    folder = tmp_path / f"{method}-{seed}"
    folder.mkdir()
    path = save_model(tiny_model(make_game("intersection"), seed=seed), folder / "value_model.pt")
    run = client.create_run(exp_id, tags=identity(method=method, seed=seed).to_tags(), run_name=method)
    client.log_artifact(run.info.run_id, str(path))
    client.set_terminated(run.info.run_id)
    return run.info.run_id


def _rows(md: str) -> list[list[str]]:
    lines = [line for line in md.splitlines() if line.startswith("| ") and "---" not in line]
    return [[c.strip() for c in re.split(r"(?<!\\)\|", line.strip().removeprefix("|").removesuffix("|"))]
            for line in lines]  # a cell's own "|" is escaped


@pytest.mark.slow
def test_nash_gap_is_logged_written_and_tabulated(tracking_uri, real_test_set, tmp_path, capsys):
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=tracking_uri)
    exp_id = client.create_experiment("case1", artifact_location=(tmp_path / "artifacts").as_uri())
    runs = {"SL": _run(client, exp_id, tmp_path, "supervised", 1), "HL": _run(client, exp_id, tmp_path, "hybrid", 0)}
    workdir = tmp_path / "wd"
    key = "gt-" + json.loads((real_test_set / "manifest.json").read_text())["content_hash"][:12]
    common = ["--test", str(real_test_set), "--tracking-uri", tracking_uri, "--workdir", str(workdir), *FAST]

    # SL without the flag: no metric anywhere, and a report of it has no Nash gap column
    assert main(["evaluate", "--model", runs["SL"], *common]) == 0, capsys.readouterr().err
    assert "Nash gap" not in capsys.readouterr().out
    sl_dir = workdir / "evaluations" / f"{runs['SL']}-{key}"
    assert "nash_gap" not in json.loads((sl_dir / "summary.json").read_text())
    assert not [c for c in pd.read_csv(sl_dir / "trajectories.csv").columns if c.startswith("nash_gap")]
    assert not [k for k in client.get_run(runs["SL"]).data.metrics if "nash_gap" in k]
    old = tmp_path / "report-old"
    assert main(["report", "--tracking-uri", tracking_uri, "--out", str(old), "--workdir", str(workdir),
                 "--no-figures", "--no-log", "--no-belief"]) == 0, capsys.readouterr().err
    capsys.readouterr()
    assert "Nash gap" not in (old / "table1.md").read_text() and "Nash gap" not in (old / "table1.tex").read_text()
    assert not [c for c in pd.read_csv(old / "table1.csv").columns if c.startswith("nash_gap")]

    # HL with the flag: 2 of the 3 starts, drawn with the seed
    assert main(["evaluate", "--model", runs["HL"], *common, "--nash-gap", "--nash-gap-n", "2",
                 "--nash-gap-iterations", "6"]) == 0, capsys.readouterr().err
    assert "Nash gap on 2 starts" in capsys.readouterr().out
    hl_dir = workdir / "evaluations" / f"{runs['HL']}-{key}"
    summary = json.loads((hl_dir / "summary.json").read_text())
    metrics = summary["metrics"]
    chosen = np.sort(np.random.default_rng(0).choice(3, 2, replace=False))
    table = pd.read_csv(hl_dir / "trajectories.csv")
    assert summary["nash_gap"]["traj_id"] == [int(t) for t in table["traj_id"].to_numpy()[chosen]]
    assert summary["nash_gap"]["iterations"] == 6 and metrics["nash_gap_n_starts"] == 2
    for p in (1, 2):
        for stat in STATS:
            value = metrics[f"nash_gap_{p}_{stat}"]
            assert math.isfinite(value) and value >= 0, (p, stat, value)
        assert metrics[f"nash_gap_{p}_median"] <= metrics[f"nash_gap_{p}_max"]
        assert metrics[f"nash_gap_{p}_raw_min"] >= -1e-6  # the best response never costs more than the closed loop
        assert metrics[f"nash_gap_{p}_iterations_mean"] <= 6
        column = table[f"nash_gap_{p}"]
        assert column.notna().sum() == 2 and column.iloc[chosen].notna().all()
        assert column.max() == pytest.approx(metrics[f"nash_gap_{p}_max"], rel=1e-12)
    assert max(metrics["nash_gap_1_max"], metrics["nash_gap_2_max"]) > 0  # a random network is no equilibrium
    assert metrics["nash_gap_seconds"] > 0 and summary["seconds"]["nash_gap"] > 0

    logged = client.get_run(runs["HL"]).data.metrics
    for p in (1, 2):
        for stat in STATS:
            assert logged[f"eval/{key}/nash_gap_{p}_{stat}"] == pytest.approx(metrics[f"nash_gap_{p}_{stat}"])
    assert logged[f"eval/{key}/nash_gap_n_starts"] == 2
    artifacts = {f.path for f in client.list_artifacts(runs["HL"], f"evaluation/{key}")}
    assert f"evaluation/{key}/summary.json" in artifacts

    # the report: both runs in Table I, the Nash gap columns filled for HL, n/a for SL (evaluated without)
    out = tmp_path / "report"
    assert main(["report", "--tracking-uri", tracking_uri, "--out", str(out), "--workdir", str(workdir),
                 "--no-figures", "--no-log", "--no-belief"]) == 0, capsys.readouterr().err
    capsys.readouterr()
    header, *rows = _rows((out / "table1.md").read_text())
    gap, pct = header.index("Nash gap P1 / P2"), header.index("Nash gap % of \\|V\\| P1 / P2")
    by_method = {row[header.index("Method")]: row for row in rows}
    assert by_method["SL"][gap] == "n/a" and by_method["SL"][pct] == "n/a"
    assert by_method["HL"][gap] == f"{metrics['nash_gap_1_mean']:.3g} / {metrics['nash_gap_2_mean']:.3g}"
    assert by_method["HL"][pct] == f"{100 * metrics['nash_gap_1_rel_mean']:.2f} / " \
                                   f"{100 * metrics['nash_gap_2_rel_mean']:.2f}"
    assert "Nash gap \\% of $|$V$|$" in (out / "table1.tex").read_text()
    numbers = pd.read_csv(out / "table1.csv").set_index("method")
    for p in (1, 2):
        for stat in STATS:
            assert numbers.loc["HL", f"nash_gap_{p}_{stat}"] == pytest.approx(metrics[f"nash_gap_{p}_{stat}"])
            assert math.isnan(numbers.loc["SL", f"nash_gap_{p}_{stat}"])
    assert numbers.loc["HL", "nash_gap_n_starts"] == 2


def test_evaluate_models_uses_every_start_when_the_test_set_has_fewer(real_test_set, tmp_path):
    from evaluation.models import load_model
    from evaluation.pipeline import EvalSettings
    from evaluation.run import evaluate_models
    from evaluation.testset import load_test_set

    model = load_model(str(save_model(tiny_model(make_game("intersection")), tmp_path / "m.pt", identity())))
    (result,) = evaluate_models([model], [load_test_set(real_test_set)], EvalSettings(steps=10), workdir=tmp_path,
                                log_runs=False, figure=False, nash_gap=NashGapSettings(n=100, iterations=3))
    s = result.evaluation.summary
    assert s["metrics"]["nash_gap_n_starts"] == 3 and s["nash_gap"]["traj_id"] == sorted(s["nash_gap"]["traj_id"])
    assert result.evaluation.table["nash_gap_1"].notna().all() and result.evaluation.table["nash_gap_2"].notna().all()


def test_the_subset_is_drawn_by_the_seed():
    picked = NashGapSettings(n=5, seed=3).pick(40)
    assert list(picked) == sorted(set(picked)) and len(picked) == 5 and picked.max() < 40
    assert list(NashGapSettings(n=5, seed=3).pick(40)) == list(picked)
    assert list(NashGapSettings(n=5, seed=4).pick(40)) != list(picked)
    assert list(NashGapSettings(n=5).pick(5)) == [0, 1, 2, 3, 4]


@pytest.mark.parametrize(("flags", "field"), [
    (["--nash-gap", "--nash-gap-n", "-3"], "--nash-gap-n: '-3' must be a positive integer"),
    (["--nash-gap", "--nash-gap-n", "0"], "--nash-gap-n: '0' must be a positive integer"),
    (["--nash-gap", "--nash-gap-n", "ten"], "--nash-gap-n: 'ten' must be a positive integer"),
    (["--nash-gap", "--nash-gap-seed", "-1"], "--nash-gap-seed: '-1' must be a non-negative integer"),
    (["--nash-gap", "--nash-gap-iterations", "2.5"], "--nash-gap-iterations: '2.5' must be a positive integer"),
    (["--nash-gap-n", "10"], "--nash-gap-n: applies only with --nash-gap"),
    (["--nash-gap", "--integrator", "rk4", "--rk4-feedback"], "--nash-gap: the best response holds"),
])
def test_bad_nash_gap_options_give_one_line_naming_the_flag(flags, field, real_test_set, tmp_path, capsys):
    model = save_model(tiny_model(make_game("intersection")), tmp_path / "m.pt", identity())
    rc = main(["evaluate", "--model", str(model), "--test", str(real_test_set), "--workdir", str(tmp_path / "wd"),
               "--no-log", *flags])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith(f"nashlab evaluate: error: {field}"), err
    assert not (tmp_path / "wd" / "evaluations").exists()  # refused before anything is written


def test_a_hard_penalty_test_set_is_refused_before_any_rollout(real_test_set, tmp_path, capsys):
    from evaluation.testset import load_test_set

    gt = load_test_set(real_test_set).gt
    hard = make_game("intersection", types=("a", "a"), gamma=math.inf)
    write_dataset(tmp_path / "hard", hard, gt["t"], gt["x"], gt["value"], gt["controls"])
    model = save_model(tiny_model(hard), tmp_path / "m.pt", identity())
    rc = main(["evaluate", "--model", str(model), "--test", str(tmp_path / "hard"), "--workdir", str(tmp_path / "wd"),
               "--no-log", "--nash-gap"])
    assert rc == 2
    assert "--nash-gap: the test set's intersection game has the hard collision penalty" in capsys.readouterr().err
    assert not (tmp_path / "wd" / "evaluations").exists()


def _record(types: tuple[str, str], gaps: tuple[float, float], run_id: str) -> Record:
    metrics = {"n_starts": 10, "avoidable_collisions": 1, "nash_gap_n_starts": 10}
    for p, g in zip((1, 2), gaps):
        metrics.update({f"nash_gap_{p}_{s}": g * (1.0 if "rel" not in s else 0.01) for s in STATS})
    return Record(run_id=run_id, label="gt", game="intersection", types=types, method="HL", activation="tanh",
                  boundary_norm=None, seed="0", metrics=metrics)


def test_table1_pools_a_na_with_player_1_the_aggressive_one():
    """(a,na) and (na,a) runs share a cell; an (na,a) run's players are swapped, so P1 is the aggressive one."""
    t = table1([_record(("a", "na"), (1.0, 3.0), "r1"), _record(("na", "a"), (5.0, 2.0), "r2")])
    row = t.numbers.iloc[0]
    assert row["types"] == "a,na" and row["nash_gap_n_starts"] == 20
    assert row["nash_gap_1_mean"] == pytest.approx((1.0 + 2.0) / 2) and row["nash_gap_2_mean"] == pytest.approx(4.0)
    assert row["nash_gap_1_max"] == pytest.approx(2.0) and row["nash_gap_2_max"] == pytest.approx(5.0)
    assert t.display.iloc[0]["Nash gap P1 / P2"] == "1.5 / 4"
    assert t.display.iloc[0]["Nash gap % of |V| P1 / P2"] == "1.50 / 4.00"
