"""Every table of the report shows, beside a rate pooled over seeds, the range of the seeds' own rates (issue 29:
tables that do not hang on one seed); built from constructed records, no training."""

from __future__ import annotations

import pandas as pd

from evaluation.records import Record


def _case1(method, seed, avoidable, *, activation="tanh", norm="L1", types="a,a"):
    return Record(run_id=f"{method}-{activation}-{norm}-{types}-{seed}", label="gt", game="intersection",
                  types=tuple(types.split(",")), method=method, activation=activation, boundary_norm=norm,
                  seed=str(seed), metrics={"n_starts": 600, "collisions": avoidable, "avoidable_collisions": avoidable,
                                           "value_mae": 1.0, "value_median_ae": 0.5, "control_mae": 0.1,
                                           "control_abs_error_variance": 0.2})


def _case2(method, seed, collisions):
    return Record(run_id=f"{method}-{seed}", label="gt", game="narrow_road", types=None, method=method,
                  activation="tanh", boundary_norm=None, seed=str(seed),
                  metrics={"n_starts": 600, "collisions": collisions, "avoidable_collisions": collisions})


def test_table1_shows_the_per_seed_range_beside_the_pooled_rate():
    from evaluation.tables import table1

    table = table1([_case1("SSL", s, n) for s, n in ((0, 1), (1, 5), (2, 3))] + [_case1("HL", 0, 2)])
    shown = table.display.set_index("Method")
    assert shown.loc["SSL", "Col.% (avoidable) [95% CI]"].startswith("0.50% [")  # 9 of 1800, pooled
    assert shown.loc["SSL", "per-run Col.% (min-max)"] == "0.17-0.83%"  # 1 and 5 of 600
    assert shown.loc["SSL", "seeds"] == "0,1,2" and shown.loc["SSL", "runs"] == 3
    assert shown.loc["HL", "per-run Col.% (min-max)"] == "-"  # one seed: no range
    numbers = table.numbers.set_index("method")
    assert numbers.loc["SSL", ["avoidable_min", "avoidable_rate", "avoidable_max"]].tolist() == \
        [1 / 600, 9 / 1800, 5 / 600]


def test_table2_has_a_per_seed_range_row_under_each_method():
    from evaluation.tables import table2

    records = [_case1("HL", s, n, activation="relu") for s, n in ((0, 6), (1, 12), (2, 0))]
    records += [_case1("HL", s, n, norm="L2") for s, n in ((0, 3), (1, 1), (2, 2))]
    records += [_case1("SL", 0, 4, activation="relu")]
    table = table2(records)
    assert table.display["Method"].tolist() == ["Supervised", "Supervised (per-run min-max)", "Supervised (paper)",
                                                "Hybrid", "Hybrid (per-run min-max)", "Hybrid (paper)"]
    shown = table.display.set_index("Method")
    assert shown.loc["Hybrid", "Activation relu"].startswith("1.00% [")  # 18 of 1800
    assert shown.loc["Hybrid (per-run min-max)", "Activation relu"] == "0.00-2.00%"
    assert shown.loc["Hybrid (per-run min-max)", "Boundary norm L2"] == "0.17-0.50%"
    assert shown.loc["Supervised (per-run min-max)"].tolist()[:2] == ["-", "-"]  # no tanh cell; one seed of relu
    numbers = table.numbers.set_index("method")
    assert numbers.loc["HL", ["activation_relu_min", "activation_relu_max"]].tolist() == [0.0, 12 / 600]
    assert numbers.loc["HL", ["norm_L2_min", "norm_L2_max"]].tolist() == [1 / 600, 3 / 600]
    assert pd.isna(numbers.loc["SL", "norm_L2_min"])


def test_table2_of_one_seed_a_cell_has_no_range_rows():
    from evaluation.tables import table2

    table = table2([_case1("HL", 0, 3), _case1("SL", 0, 4)])
    assert table.display["Method"].tolist() == ["Supervised", "Supervised (paper)", "Hybrid", "Hybrid (paper)"]


def test_table4_has_a_per_seed_range_row_and_the_report_writes_it(tmp_path):
    from evaluation.tables import table4

    table = table4([_case2("HL", s, n) for s, n in ((0, 10), (1, 4), (2, 1))] + [_case2("PR", 0, 7)])
    assert table.display[""].tolist() == ["Col.% (X_GT)", "per-run Col.% (min-max, X_GT)", "Col.% (paper, X_GT)"]
    assert table.display.iloc[0]["HL"].startswith("0.83% [")  # 15 of 1800
    assert table.display.iloc[1][["HL", "PR"]].tolist() == ["0.17-1.67%", "-"]
    numbers = table.numbers.set_index("method")
    assert numbers.loc["HL", ["collision_min", "collision_max", "runs"]].tolist() == [1 / 600, 10 / 600, 3]
    files = table.write(tmp_path)
    assert "| per-run Col.% (min-max, X_GT) | 0.17-1.67% |" in files[0].read_text()
    assert r"0.17-1.67\%" in files[1].read_text()
    assert pd.read_csv(files[2]).set_index("method").loc["HL", "collision_max"] == 10 / 600


def test_the_report_of_logged_runs_shows_the_per_seed_ranges(tracking_uri, tmp_path):
    """``nashlab report`` / ``nashlab paper``'s :func:`build_report` over runs in a real store, three seeds a cell."""
    from eval_helpers import identity
    from mlflow.tracking import MlflowClient

    from evaluation.report import ReportSettings, build_report

    client = MlflowClient(tracking_uri=tracking_uri)
    exp_id = client.create_experiment("paper", artifact_location=(tmp_path / "artifacts").as_uri())
    cells = [("intersection", "a,a", "self_supervised", n) for n in (1, 5, 3)]
    cells += [("narrow_road", None, "hybrid", n) for n in (10, 4, 1)]
    for seed, (game, types, method, avoidable) in enumerate(cells):
        tags = identity(game=game, types=types, method=method, seed=seed % 3).to_tags()
        run = client.create_run(exp_id, tags={**tags, "eval/gt/label": "gt"})
        for key, value in {"n_starts": 600, "collisions": avoidable, "avoidable_collisions": avoidable}.items():
            client.log_metric(run.info.run_id, f"eval/gt/{key}", value)
        client.set_terminated(run.info.run_id)
    out = tmp_path / "report"
    result = build_report(tracking_uri, out, ReportSettings(belief=False, figures=False, log_to_mlflow=False))
    assert {"table1", "table2", "table4"} <= set(result["tables"])
    table1 = pd.read_csv(out / "table1.csv").set_index("method")
    assert table1.loc["SSL", ["avoidable_min", "avoidable_max", "runs"]].tolist() == [1 / 600, 5 / 600, 3]
    assert "| 0.17-0.83% | 0,1,2 | 3 |" in (out / "table1.md").read_text()
    assert "| Self-supervised (per-run min-max) | 0.17-0.83% |" in (out / "table2.md").read_text()
    assert "| per-run Col.% (min-max, X_GT) | 0.17-1.67% |" in (out / "table4.md").read_text()
    assert "per-run" in (out / "report.md").read_text()


def test_table1_gives_each_comparison_method_its_row_where_the_run_identity_names_them_alike():
    """An ablation's variants of one method (pr-ingredients: PR with one ingredient off in turn) share the run
    identity's name; their cells carry the comparison's labels, and Table I keeps them apart."""
    from dataclasses import replace

    from evaluation.tables import table1

    runs = [replace(_case1("PR", s, n), run_id=f"{cell}-{s}", cell=cell)
            for cell, counts in (("PR", (6, 12)), ("PR-all", (1, 2))) for s, n in zip((0, 1), counts)]
    shown = table1(runs).display.set_index("Method")
    assert list(shown.index) == ["PR", "PR-all"]
    assert shown.loc["PR", "Col.% (avoidable) [95% CI]"].startswith("1.50% [")  # 18 of 1200
    assert shown.loc["PR-all", "Col.% (avoidable) [95% CI]"].startswith("0.25% [")  # 3 of 1200
    # one comparison method per name (the default comparison): rows as the identity names them, cells or not
    alike = [replace(_case1("HL", 0, 3, norm="L2"), cell="HL"), replace(_case1("SL", 0, 2), cell="SL")]
    assert sorted(table1(alike).display["Method"]) == ["HL (L2)", "SL"]


def test_a_comparisons_table1_keeps_a_method_with_another_activation_the_papers_does_not():
    """hl-450s-vs-hl-fast (2026-12-24): HL-450s trains a GELU network, and its comparison's Table I showed only
    hl-fast's row (the paper's Table I is tanh's; GELU went to Table II alone)."""
    from dataclasses import replace

    from evaluation.tables import table1

    runs = [replace(_case1("HL", 0, 54, norm="L2"), cell="HL"),
            replace(_case1("HL", 0, 4, norm="L2", activation="gelu"), cell="HL-450s")]
    assert list(table1(runs).display["Method"]) == ["HL (L2)"]  # the paper's layout: tanh only
    shown = table1(runs, every_activation=True).display.set_index("Method")
    assert sorted(shown.index) == ["HL", "HL-450s"]
    assert shown.loc["HL-450s", "Col.% (avoidable) [95% CI]"].startswith("0.67% [")  # 4 of 600
