"""bench/near_ties.py: the near-tie subset of Case 1 starts and its avoidable-collision rates."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from bench.near_ties import arrival_gap, main, near_tie_summary
from games.intersection import Intersection


def test_arrival_gap_is_the_difference_of_the_times_to_the_box_at_initial_speeds():
    game = Intersection()
    lo = game.box()[0][0]
    assert lo == pytest.approx(34.25)
    starts = np.array([[lo - 20.0, 20.0, lo - 20.0, 20.0],    # both 1 s away: a tie
                       [lo - 20.0, 20.0, lo - 20.2, 20.0],    # 0.01 s apart
                       [lo - 18.0, 18.0, lo - 25.0, 25.0]])   # 1 s and 1 s
    assert arrival_gap(game, starts) == pytest.approx([0.0, 0.01, 0.0])


def _evaluation(path, rows):
    path.mkdir()
    pd.DataFrame(rows, columns=["traj_id", "d1", "v1", "d2", "v2", "avoidable"]).to_csv(path / "trajectories.csv",
                                                                                         index=False)
    (path / "summary.json").write_text(json.dumps({"test": {"game": "intersection", "types": ["a", "a"]}}))
    return path


def test_the_near_tie_rates_count_only_the_near_tie_starts(tmp_path, capsys):
    lo = 34.25
    rows = [[0, lo - 20, 20, lo - 20, 20, True],      # tie, avoidable
            [1, lo - 20, 20, lo - 20.1, 20, False],   # 0.005 s: tie, safe
            [2, lo - 20, 20, lo - 24, 20, True],      # 0.2 s: not a tie, avoidable
            [3, lo - 20, 20, lo - 30, 20, False]]     # 0.5 s
    out = near_tie_summary(_evaluation(tmp_path / "e", rows), tie=0.01)
    assert (out["near_ties"]["count"], out["near_ties"]["n"]) == (1, 2)
    assert (out["others"]["count"], out["others"]["n"]) == (1, 2)
    assert (out["all"]["count"], out["all"]["n"]) == (2, 4) and out["share_of_avoidable_on_near_ties"] == 0.5
    assert out["median_gap_seconds"] == pytest.approx(0.1025)
    assert near_tie_summary(tmp_path / "e", tie=0.001)["near_ties"]["n"] == 1
    assert main([str(tmp_path / "e"), "--json", str(tmp_path / "n.json")]) == 0
    assert "near ties (<0.01 s): 50.00%" in capsys.readouterr().out
    assert json.loads((tmp_path / "n.json").read_text())["evaluations"][0]["near_ties"]["count"] == 1
