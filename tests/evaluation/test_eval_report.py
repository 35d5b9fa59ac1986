"""`nashlab evaluate` on MLflow runs and `nashlab report` from two tiny runs in a real sqlite store."""

from __future__ import annotations

import json
import math
import re

import pandas as pd
import pytest
from eval_helpers import identity, save_model, tiny_model

from games.registry import make_game
from service.cli import main


def _make_run(client, exp_id, tmp_path, method, seed, params):
    game = make_game("intersection")
    folder = tmp_path / f"{method}-{seed}"
    folder.mkdir()
    path = save_model(tiny_model(game, seed=seed), folder / "value_model.pt")
    run = client.create_run(exp_id, tags=identity(method=method, seed=seed, **params).to_tags(),
                            run_name=f"{method}-{seed}")
    client.log_artifact(run.info.run_id, str(path))
    client.set_terminated(run.info.run_id)
    return run.info.run_id


@pytest.fixture
def two_runs(tracking_uri, tmp_path):
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=tracking_uri)
    exp_id = client.create_experiment("case1", artifact_location=(tmp_path / "artifacts").as_uri())
    return client, {"HL": _make_run(client, exp_id, tmp_path, "hybrid", 0, {"boundary_norm": "l1"}),
                    "SL": _make_run(client, exp_id, tmp_path, "supervised", 1, {})}


@pytest.mark.slow
def test_evaluate_runs_then_report_fills_every_cell(two_runs, tracking_uri, real_test_set, tmp_path, capsys):
    client, runs = two_runs
    workdir = tmp_path / "wd"
    key = "gt-" + json.loads((real_test_set / "manifest.json").read_text())["content_hash"][:12]
    for method, run_id in runs.items():
        rc = main(["evaluate", "--model", run_id, "--test", str(real_test_set), "--tracking-uri", tracking_uri,
                   "--workdir", str(workdir)])
        assert rc == 0, capsys.readouterr().err
        out = capsys.readouterr().out
        assert re.search(r"avoidable collisions: \d+/3 = [\d.]+% \[95% CI [\d.]+, [\d.]+\]", out)
        run = client.get_run(run_id)
        assert run.data.metrics[f"eval/{key}/n_starts"] == 3 and run.data.tags[f"eval/{key}/label"] == "gt"
        for name in ("avoidable_collision_rate", "avoidable_collision_rate_hi", "value_mae", "control_mae",
                    "control_abs_error_variance", "collision_continuous_rate"):
            assert f"eval/{key}/{name}" in run.data.metrics
        names = {f.path for f in client.list_artifacts(run_id, f"evaluation/{key}")}
        assert {f"evaluation/{key}/{n}" for n in ("trajectories.csv", "summary.json", "rollout.npz",
                                                "trajectories.png")} <= names
        summary = json.loads((workdir / "evaluations" / f"{run_id}-{key}" / "summary.json").read_text())
        assert summary["model"]["method"] == method and summary["test"]["types"] == ["a", "a"]
        table = pd.read_csv(workdir / "evaluations" / f"{run_id}-{key}" / "trajectories.csv")
        assert len(table) == 3 and {"collided", "avoidable", "min_separation", "value_mae"} <= set(table.columns)

    out = tmp_path / "report"
    assert main(["report", "--tracking-uri", tracking_uri, "--out", str(out), "--workdir", str(workdir)]) == 0
    printed = capsys.readouterr().out
    assert "Col.% (avoidable)" in printed and "Hybrid" in printed
    for name in ("table1", "table2"):
        for ext in ("md", "tex", "csv"):
            assert (out / f"{name}.{ext}").stat().st_size > 0
        md = (out / f"{name}.md").read_text()
        rows = [line for line in md.splitlines() if line.startswith("| ") and "---" not in line][1:]
        assert rows, name
        for row in rows:
            cells = [c.strip() for c in row.strip("|").split("|")]
            assert all(c and c != "n/a" and c.lower() != "nan" for c in cells), (name, row)
    t1 = pd.read_csv(out / "table1.csv")
    assert list(t1["method"]) == ["SL", "HL"] and set(t1["domain"]) == {"gt"} and set(t1["types"]) == {"a,a"}
    assert t1[["value_mae", "control_mae", "avoidable_rate", "avoidable_lo", "avoidable_hi"]].notna().all().all()
    assert list(t1["seeds"].astype(str)) == ["1", "0"] and list(t1["runs"]) == [1, 1]
    assert "\\toprule" in (out / "table1.tex").read_text()
    assert not (out / "table3.md").exists()  # Table III needs models of all four type pairs
    figures = {p.name for p in out.glob("*.png")}
    assert {"trajectories_a_a_gt.png", "value_curves_intersection_a_a.png"} <= figures

    report_exp = client.get_experiment_by_name("nashlab-reports")
    assert report_exp.artifact_location.startswith(workdir.as_uri())  # nothing written under the cwd
    report_runs = client.search_runs([report_exp.experiment_id])
    logged = {f.path for f in client.list_artifacts(report_runs[0].info.run_id)}
    assert json.loads(report_runs[0].data.tags["nashlab.runs"]) == sorted(runs.values())  # the runs it tabulates
    assert "runs.json" in logged
    assert {"table1.md", "table2.tex", "trajectories_a_a_gt.png", "report.md"} <= logged

    # --run keeps the named runs only; an unknown id is refused, naming it
    only = tmp_path / "report-hl"
    assert main(["report", "--tracking-uri", tracking_uri, "--out", str(only), "--workdir", str(workdir),
                 "--run", runs["HL"], "--no-figures", "--no-log"]) == 0
    capsys.readouterr()
    assert list(pd.read_csv(only / "table1.csv")["method"]) == ["HL"]
    assert main(["report", "--tracking-uri", tracking_uri, "--out", str(only), "--workdir", str(workdir),
                 "--run", "f" * 32, "--no-log"]) == 2
    assert "f" * 32 in capsys.readouterr().err


def test_report_without_evaluations_fails_clearly(tracking_uri, tmp_path, capsys):
    rc = main(["report", "--tracking-uri", tracking_uri, "--out", str(tmp_path / "r"), "--workdir", str(tmp_path)])
    assert rc == 2
    assert "no run" in capsys.readouterr().err


def test_evaluate_unknown_run_id_fails(tracking_uri, real_test_set, tmp_path, capsys):
    rc = main(["evaluate", "--model", "0" * 32, "--test", str(real_test_set), "--tracking-uri", tracking_uri,
               "--workdir", str(tmp_path)])
    assert rc == 2
    assert "model: no MLflow run" in capsys.readouterr().err


def test_table4_and_distance_figure(tmp_path):
    import numpy as np

    from evaluation.closed_loop import autograd_costates, rollout
    from evaluation.figures import distance_panels
    from evaluation.records import Record
    from evaluation.tables import table4

    def record(method, collisions, norm=None):
        return Record(run_id=method, label="gt", game="narrow_road", types=None, method=method, activation="tanh",
                      boundary_norm=norm, seed="0",
                      metrics={"n_starts": 600, "collisions": collisions, "avoidable_collisions": collisions})

    l2 = table4([record("HL", 0, norm="L2")])  # the paper's HL beside ours whatever the norm (hl-fast uses L2)
    assert l2.display.iloc[1].tolist() == ["Col.% (paper, X_GT)", "1.67%"]
    table = table4([record("HL", 10), record("SL", 13), record("VH", 574)])
    assert list(table.display.columns) == ["", "HL", "SL", "VH"]
    assert table.display.iloc[0].tolist()[1:] == ["1.67% [0.91, 3.04]", "2.17% [1.27, 3.67]",
                                                  "95.67% [93.73, 97.03]"]
    assert table.display.iloc[1].tolist() == ["Col.% (paper, X_GT)", "1.67%", "2.17%", "95.70%"]
    assert table.numbers.set_index("method")["paper_pct"].to_dict() == {"HL": 1.67, "SL": 2.17, "VH": 95.7}
    game = make_game("narrow_road")
    roll = rollout(game, autograd_costates(tiny_model(game)), game.sample("gt", 2, np.random.default_rng(0)))
    path = distance_panels(game, [("tiny", roll.numpy())], tmp_path / "distance_gt.png")
    assert path.stat().st_size > 1000


def test_hardening_and_training_curves(tracking_uri, tmp_path):
    from mlflow.entities import Metric
    from mlflow.tracking import MlflowClient

    from evaluation.figures import history_figures

    client = MlflowClient(tracking_uri=tracking_uri)
    exp = client.create_experiment("vh", artifact_location=(tmp_path / "a").as_uri())
    run = client.create_run(exp, tags=identity(method="value_hardening", boundary_norm="l1").to_tags())
    metrics = [Metric("train/hardening_gamma", 0.001 + 0.1 * k, 0, k) for k in range(6)]
    metrics += [Metric("val/value_mae", 10.0 / (k + 1), 0, k) for k in range(6)]
    client.log_batch(run.info.run_id, metrics=metrics)
    paths = history_figures(client, [client.get_run(run.info.run_id)], tmp_path)
    assert [p.name for p in paths] == ["training_value_mae.png", "hardening.png"]
    assert all(p.stat().st_size > 1000 for p in paths)


@pytest.mark.slow
def test_report_builds_table3_from_runs_of_all_four_type_pairs(tracking_uri, tmp_path):
    from mlflow.tracking import MlflowClient

    from evaluation.records import Record
    from evaluation.report import ReportSettings, _belief_table

    client = MlflowClient(tracking_uri=tracking_uri)
    exp = client.create_experiment("pairs", artifact_location=(tmp_path / "a").as_uri())
    game = make_game("intersection")
    records = []
    for k, types in enumerate((("a", "a"), ("a", "na"), ("na", "a"), ("na", "na"))):
        run = client.create_run(exp, tags=identity(types=",".join(types), method="hybrid").to_tags())
        folder = tmp_path / f"m{k}" / "model"
        folder.mkdir(parents=True)
        save_model(tiny_model(game, seed=k), folder / "value_model.pt")
        client.log_artifact(run.info.run_id, str(folder / "value_model.pt"), artifact_path="model")
        records.append(Record(run_id=run.info.run_id, label="gt", game="intersection", types=types, method="HL",
                              activation="tanh", boundary_norm="L1", seed="0", metrics={}))
    table = _belief_table(client, records, ReportSettings(belief_n=4), tmp_path / "scratch")
    assert list(table.display.columns) == ["True types", "Initial common belief (p1, p2)", "Hybrid", "Hybrid (NE)",
                                           "Hybrid (paper)"]
    assert table.display["Initial common belief (p1, p2)"].tolist() == ["(0.8, 0.8)", "(0.2, 0.2)"] * 2
    assert table.display["Hybrid (paper)"].tolist() == ["0.00%", "2.00%", "2.00%", "0.67%"]
    assert not table.display.isin(["n/a", ""]).any().any()
    assert set(table.numbers["n"]) == {4}
    assert _belief_table(client, records[:3], ReportSettings(belief_n=4), tmp_path / "scratch2") is None


def test_tables_one_and_two_print_the_published_number_beside_each_measured_cell():
    from evaluation.records import Record
    from evaluation.tables import table1, table2

    def record(method, types, label="gt", activation="tanh", norm="L1", avoidable=3, seed="0"):
        return Record(run_id=f"{method}-{types}-{label}-{activation}-{norm}-{seed}", label=label, game="intersection",
                      types=tuple(types.split(",")), method=method, activation=activation, boundary_norm=norm,
                      seed=seed, metrics={"n_starts": 600, "collisions": avoidable, "avoidable_collisions": avoidable,
                                          "value_mae": 1.0, "value_median_ae": 0.5, "control_mae": 0.1,
                                          "control_abs_error_variance": 0.2})

    records = [record("HL", "a,a"), record("VH", "na,a", label="xp"), record("PR", "a,a"),
               record("HL", "a,a", norm="L2"), record("SL", "a,a", activation="relu"),
               record("HL", "a,a", activation="sine")]
    t1 = table1(records).display.set_index(["Test domain", "Player types", "Method"])
    assert t1.loc[("X_GT", "(a,a)", "HL"), ["paper |V - V̂|", "paper |u - û| ± variance", "paper Col.%"]].tolist() \
        == ["0.46", "0.09 ± 0.10", "0.00%"]
    # (na,a) is pooled into the paper's (a,na) row; a method the paper did not run has no paper cell
    assert t1.loc[("X_XP", "(a,na)", "VH"), "paper Col.%"] == "0.20%"
    assert t1.loc[("X_GT", "(a,a)", "PR"), "paper Col.%"] == "-"
    assert t1.loc[("X_GT", "(a,a)", "HL (L2)"), "paper |V - V̂|"] == "0.46"  # the paper's HL, whatever the norm
    numbers = table1(records).numbers.set_index(["domain", "types", "method"])
    assert numbers.loc[("gt", "a,a", "HL"), "paper_collisions_pct"] == 0.0
    assert numbers.loc[("xp", "a,na", "VH"), "paper_value_mae"] == 32.64
    assert math.isnan(numbers.loc[("gt", "a,a", "PR"), "paper_value_mae"])

    t2 = table2(records).display.set_index("Method")
    assert list(t2.columns) == ["Activation tanh", "Activation relu", "Activation sine", "Boundary norm L1",
                                "Boundary norm L2"]
    assert t2.loc["Hybrid (paper)"].tolist() == ["0.00%", "19.80%", "28.70%", "0.00%", "0.40%"]
    assert t2.loc["Supervised (paper)"].tolist() == ["1.67%", "2.50%", "19.50%", "-", "-"]
    assert t2.loc["Hybrid", "Activation tanh"].startswith("0.50% [")  # measured: 3 of 600


def test_table2_from_logged_runs_puts_sine_in_the_papers_column():
    """The run's activation goes through its MLflow identity tags to the records: SIREN runs (``sine``) land in
    the ``sine`` column, ordered as the paper orders it, with the paper's number beside them."""
    from mlflow.entities import Metric, Run, RunData, RunInfo, RunTag

    from configs.identity import RunIdentity
    from configs.loader import load_config
    from evaluation.records import records_from_runs
    from evaluation.tables import table2

    def run(activation, avoidable):
        config = load_config("intersection/ssl-fast", [f"network.activation={activation}"])
        tags = RunIdentity.from_config(config).to_tags()
        info = RunInfo(run_id=f"ssl-{activation}", experiment_id="0", user_id="", status="FINISHED", start_time=0,
                       end_time=1, lifecycle_stage="active", run_name=f"ssl-{activation}")
        metrics = [Metric(f"eval/gt/{k}", v, 0, 0) for k, v in
                   {"n_starts": 600, "collisions": avoidable, "avoidable_collisions": avoidable}.items()]
        return Run(info, RunData(metrics=metrics, tags=[RunTag(k, v) for k, v in
                                                        {**tags, "eval/gt/label": "gt"}.items()]))

    records = records_from_runs([run("gelu", 492), run("sine", 493), run("relu", 490)])
    assert sorted(r.activation for r in records) == ["gelu", "relu", "sine"]
    t2 = table2(records).display.set_index("Method")
    assert list(t2.columns) == ["Activation relu", "Activation sine", "Activation gelu"]
    assert t2.loc["Self-supervised (paper)"].tolist() == ["84.00%", "84.70%", "-"]
    assert t2.loc["Self-supervised", "Activation sine"].startswith("82.17% [")


PAIRS = (("a", "a"), ("a", "na"), ("na", "a"), ("na", "na"))


def _exported(tmp_path, method="hybrid", pairs=PAIRS, seed0=0, sub="exported"):
    """Four exported value_model.pt files (tiny nets, one a type pair) as `nashlab train` writes them."""
    game = make_game("intersection")
    folder = tmp_path / sub
    folder.mkdir(exist_ok=True)
    return [save_model(tiny_model(game, seed=seed0 + k), folder / f"{method}-{'_'.join(p)}.pt",
                       identity(types=",".join(p), method=method, boundary_norm="l1"))
            for k, p in enumerate(pairs)]


@pytest.mark.slow
def test_table3_from_exported_models_equals_table3_from_the_same_models_in_runs(tracking_uri, tmp_path):
    """`--belief-model` files give the very table the store's runs of the same models give."""
    from mlflow.tracking import MlflowClient

    from evaluation.records import Record
    from evaluation.report import ReportSettings, _belief_table, _table3, belief_models

    files = _exported(tmp_path)
    client = MlflowClient(tracking_uri=tracking_uri)
    exp = client.create_experiment("pairs", artifact_location=(tmp_path / "a").as_uri())
    records = []
    for path, pair in zip(files, PAIRS):
        run = client.create_run(exp, tags=identity(types=",".join(pair), method="hybrid").to_tags())
        client.log_artifact(run.info.run_id, str(path), artifact_path="model")  # named hybrid-*.pt: found by walking
        records.append(Record(run_id=run.info.run_id, label="gt", game="intersection", types=pair, method="HL",
                              activation="tanh", boundary_norm="L1", seed="0", metrics={}))
    settings = ReportSettings(belief_n=4)
    game_name, oracles = belief_models([str(p) for p in reversed(files)], None, tmp_path / "s1")
    assert game_name == "intersection" and list(oracles) == ["HL"] and set(oracles["HL"]) == set(PAIRS)
    from_files = _table3(game_name, oracles, settings)
    # the runs hold the files under another name than value_model.pt, so copy them as the runs' artifact
    for path, rec in zip(files, records):
        folder = tmp_path / "as-run" / rec.run_id / "model"
        folder.mkdir(parents=True)
        target = folder / "value_model.pt"
        target.write_bytes(path.read_bytes())
        client.log_artifact(rec.run_id, str(target), artifact_path="model")
    from_runs = _belief_table(client, records, settings, tmp_path / "s2")
    pd.testing.assert_frame_equal(from_files.numbers, from_runs.numbers)
    assert from_files.display.equals(from_runs.display)


@pytest.mark.slow
def test_report_cli_with_belief_models_and_no_store_writes_table3_only(tmp_path, capsys):
    files = _exported(tmp_path) + _exported(tmp_path, method="supervised", seed0=10)
    workdir = tmp_path / "never-trained"
    out = tmp_path / "report"
    rc = main(["report", "--workdir", str(workdir), "--out", str(out), "--belief-n", "3",
               "--belief-model", *map(str, files)])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert sorted(p.name for p in out.iterdir()) == ["report.md", "table3.csv", "table3.md", "table3.tex"]
    assert not (workdir / "mlflow.db").exists()  # nothing created where nothing was trained
    header = next(line for line in (out / "table3.md").read_text().splitlines() if line.startswith("|"))
    assert "Hybrid" in header and "Supervised" in header and header.index("Hybrid") < header.index("Supervised")
    numbers = pd.read_csv(out / "table3.csv")
    assert set(numbers["method"]) == {"HL", "SL"} and set(numbers["n"]) == {3}
    assert "Hybrid (paper)" in captured.out


@pytest.mark.parametrize("case, message", [
    ("missing pair", "HL has no model of type pair na,na"),
    ("duplicate", "are both HL on (a,na)"),
    ("no identity", "carries no nashlab identity"),
    ("unknown method", "--belief-methods: no given model is VH"),
    ("no belief", "--belief-model: given with --no-belief"),
])
def test_report_refuses_belief_models_that_make_no_table(tmp_path, capsys, case, message):
    files = _exported(tmp_path)
    extra = []
    if case == "missing pair":
        files = files[:3]
    elif case == "duplicate":
        extra = _exported(tmp_path, pairs=(("a", "na"),), sub="again")
    elif case == "no identity":
        extra = [save_model(tiny_model(make_game("intersection")), tmp_path / "anonymous.pt")]
    args = ["report", "--workdir", str(tmp_path / "w"), "--out", str(tmp_path / "r"),
            "--belief-model", *map(str, files + extra)]
    if case == "unknown method":
        args += ["--belief-methods", "HL,VH"]
    if case == "no belief":
        args += ["--no-belief"]
    rc = main(args)
    assert rc == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "r").exists()  # refused before anything is written


@pytest.mark.gpu
def test_table3_on_cuda_is_table3_on_the_cpu(tmp_path):
    """``nashlab report --device cuda``: Table III's value models on the GPU give the CPU's table."""
    import torch

    from evaluation.report import ReportSettings, _table3, belief_models

    assert torch.cuda.is_available(), "selected with -m gpu but no CUDA device is present"
    files = [str(p) for p in _exported(tmp_path)]
    tables = {}
    for device in ("cpu", "cuda"):
        game_name, oracles = belief_models(files, None, tmp_path / device, device=device)
        tables[device] = _table3(game_name, oracles, ReportSettings(belief_n=4, device=device))
    pd.testing.assert_frame_equal(tables["cpu"].numbers, tables["cuda"].numbers)
