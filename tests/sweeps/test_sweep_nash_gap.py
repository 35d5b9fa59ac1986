"""A sweep scored on the Nash gap: the spec's ``nash_gap`` settings, the worse player's score, and (slow) a real
study whose trials are ranked by their models' measured gap."""

from __future__ import annotations

import math

import pandas as pd
import pytest
from mlflow.tracking import MlflowClient

from configs.sweep_spec import load_spec, parse_spec
from sweeps.evaluate import worse_player
from sweeps.space import check_space
from sweeps.tables import SWEEP_RUN_COLUMNS
from tests.sweeps.conftest import launch_one_trial, shrink


def _spec(**changes):
    raw = load_spec("pr-time-to-quality").model_dump(mode="json")
    raw.update(changes)
    return parse_spec(raw)


def test_the_worse_player_scores_the_pair():
    metrics = {"nash_gap_1_mean": 1.0, "nash_gap_2_mean": 3.0, "nash_gap_1_rel_mean": 0.2, "nash_gap_2_rel_mean": 0.1,
               "nash_gap_1_max": 9.0, "nash_gap_2_max": 8.0, "value_mae": 5.0}
    assert worse_player(metrics) == {"nash_gap_mean": 3.0, "nash_gap_rel_mean": 0.2}  # max is not a sweep score
    assert worse_player({"value_mae": 5.0, "avoidable_collision_rate": 0.01}) == {}


def test_a_nash_gap_objective_needs_the_gap_measured_and_gets_its_defaults():
    with pytest.raises(ValueError, match=r"^objectives\[0\]\.metric: nash_gap_rel_mean needs the Nash gap measured; "
                                         r"add nash_gap: \{n: 50\}"):
        _spec(objectives=[{"metric": "nash_gap_rel_mean"}])
    spec = _spec(objectives=[{"metric": "nash_gap_rel_mean"}], nash_gap={"n": 20})
    assert (spec.nash_gap.n, spec.nash_gap.iterations, spec.nash_gap.seed) == (20, 200, 0)
    assert _spec(nash_gap={"n": 20}).nash_gap.n == 20  # measured beside another objective: allowed
    check_space(spec)


@pytest.mark.parametrize("settings, field", [({"n": 0}, "nash_gap.n"), ({"iterations": 0}, "nash_gap.iterations"),
                                             ({"seed": -1}, "nash_gap.seed"), ({"starts": 5}, "nash_gap.starts")])
def test_bad_nash_gap_settings_are_refused_naming_the_field(settings, field):
    with pytest.raises(ValueError) as err:
        _spec(nash_gap=settings)
    assert str(err.value).startswith(field), str(err.value)


@pytest.mark.slow
def test_a_sweep_ranks_its_trials_by_the_worse_players_gap_on_its_worst_seed(stores):
    raw = shrink("pr-time-to-quality", trials=1, seeds=[0, 1]).model_dump(mode="json")
    raw.update(objectives=[{"metric": "nash_gap_rel_mean"}], nash_gap={"n": 3, "iterations": 4})
    _, _, trial, files = launch_one_trial(parse_spec(raw), stores)
    per_seed = trial.user_attrs["seed_results"]
    for result in per_seed.values():  # the gap was measured on 3 of the 4 validation starts, for both players
        assert result["nash_gap_n_starts"] == 3
        assert result["nash_gap_rel_mean"] == max(result["nash_gap_1_rel_mean"], result["nash_gap_2_rel_mean"]) > 0
        assert math.isfinite(result["avoidable_collision_rate"])  # the usual metrics are still there
    assert trial.value == max(r["nash_gap_rel_mean"] for r in per_seed.values())  # the worst seed
    client = MlflowClient(tracking_uri=stores.tracking_uri)
    for seed, run_id in zip("01", trial.user_attrs["mlflow_run_ids"]):
        metrics = client.get_run(run_id).data.metrics
        assert metrics["validation/nash_gap_rel_mean"] == pytest.approx(per_seed[seed]["nash_gap_rel_mean"])
    table = pd.read_csv(files[0])
    after = list(table.columns).index("validation_value_mae")
    gaps = ["validation_nash_gap_mean", "validation_nash_gap_median", "validation_nash_gap_rel_mean",
            "validation_nash_gap_rel_median"]
    assert list(table.columns)[after + 1:after + 5] == gaps
    assert set(SWEEP_RUN_COLUMNS) <= set(table.columns)
    rel_means = [per_seed[s]["nash_gap_rel_mean"] for s in "01"]
    assert list(table["validation_nash_gap_rel_mean"]) == pytest.approx(rel_means)
