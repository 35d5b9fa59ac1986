"""``nashlab paper --seeds N`` (issue 29, item 3): every spec's seeds become 0..N-1, a bad N is one line and exit 2,
and a study holding more seeds than asked for is refused before any cell runs. No training."""

from __future__ import annotations

import pytest

from service.cli import main
from service.paper_cmd import PAPER_SPECS, paper_specs


def test_the_shipped_paper_specs_have_three_seeds_for_every_cell():
    """Case 1 (a,a), Case 2 and every bimodal method (VH, SSL, PR) included: no table cell rests on one seed."""
    for spec in paper_specs(PAPER_SPECS):
        assert spec.seeds == [0, 1, 2], spec.name
        assert {c["seed"] for c in spec.cells()} == {0, 1, 2}, spec.name


def test_seeds_replaces_every_specs_seeds_and_nothing_else():
    shipped = {s.name: s for s in paper_specs(PAPER_SPECS)}
    for spec in paper_specs(PAPER_SPECS, seeds=5):
        assert spec.seeds == [0, 1, 2, 3, 4]
        assert len(spec.cells()) == len(shipped[spec.name].cells()) * 5 // 3
        assert spec.model_dump(exclude={"seeds"}) == shipped[spec.name].model_dump(exclude={"seeds"})
    one = paper_specs(["paper-table4"], budget="2000steps", seeds=1)[0]
    assert one.seeds == [0] and one.budget.steps == 2000 and len(one.cells()) == 5


def test_validate_only_prints_the_cells_of_the_seeds_given(capsys):
    assert main(["paper", "--validate-only", "--seeds", "4"]) == 0
    out = capsys.readouterr().out
    assert "paper-table1, paper-table2, paper-table4: valid" in out
    assert "paper-table1 64 (seeds 0, 1, 2, 3)" in out and "paper-table4 20 (seeds 0, 1, 2, 3)" in out


@pytest.mark.parametrize("value", ["0", "-2", "2.5", "three"])
def test_a_bad_seeds_is_one_line_and_exit_2(value, tmp_path, capsys):
    workdir = tmp_path / "work"
    with pytest.raises(SystemExit) as stop:
        main(["paper", "--seeds", value, "--workdir", str(workdir)])
    err = capsys.readouterr().err
    assert stop.value.code == 2
    assert err == f"nashlab paper: error: --seeds: {value!r} is not a positive whole number; e.g. --seeds 1\n"
    assert not workdir.exists()


def test_fewer_seeds_than_the_study_holds_is_refused_before_any_cell(tmp_path, capsys):
    from sweeps.study import default_storage, open_storage, open_study

    workdir = tmp_path / "work"
    grown = paper_specs(["paper-table4"], seeds=5)[0]
    open_study(grown, open_storage(default_storage(workdir)))  # an earlier `nashlab paper --seeds 5`
    capsys.readouterr()  # Optuna's line about the study it created
    assert main(["paper", "--specs", "paper-table4", "--workdir", str(workdir), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("nashlab paper: error: --seeds: study 'paper-table4' already holds the cells of seeds "
                          "[0, 1, 2, 3, 4]") and "e.g. --seeds 5" in err and err.count("\n") == 1, err
    assert [p.name for p in workdir.iterdir()] == ["optuna"]  # no tracking store, no data, no report made


def test_compare_takes_the_same_seeds_flag_and_sweep_has_none(tmp_path, capsys):
    """``nashlab compare SPEC --seeds N``: the same flag and rule as ``paper`` (one name for the concept)."""
    import argparse

    from service.compare_cmd import add_parser as add_compare
    from service.sweep_cmd import add_parser as add_sweep
    from service.sweep_cmd import load

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    add_compare(sub)
    add_sweep(sub)
    spec = load(parser.parse_args(["compare", "compare-default", "--seeds", "2"]), "comparison")
    assert spec.seeds == [0, 1] and len(spec.cells()) == 10
    with pytest.raises(SystemExit):
        parser.parse_args(["sweep", "hl-fast-tuning", "--seeds", "2"])  # a sweep's seeds are its search space
    with pytest.raises(SystemExit) as stop:
        main(["compare", "compare-default", "--seeds", "0", "--workdir", str(tmp_path / "work")])
    assert stop.value.code == 2 and not (tmp_path / "work").exists()
    assert "--seeds: '0' is not a positive whole number" in capsys.readouterr().err
