"""Collision rules on hand-made trajectories, avoidable-collision accounting, Wilson intervals, GT errors."""

from __future__ import annotations

import numpy as np
import pytest
from eval_helpers import ZeroValue, scripted, write_dataset

from evaluation import metrics as M
from evaluation.models import LoadedModel, ModelInfo
from evaluation.pipeline import EvalSettings, evaluate
from evaluation.testset import load_test_set, select
from games.registry import make_game


def traj(*points):
    """One Case-1 trajectory through ``(d1, d2)`` points (speeds irrelevant), ``[1, T, 4]``."""
    return np.array([[[d1, 20.0, d2, 20.0] for d1, d2 in points]])


@pytest.fixture
def game():
    return make_game("intersection")


@pytest.mark.parametrize("points, sampled, continuous", [
    (((30, 30), (36, 36), (45, 45)), True, True),              # a sample inside the box
    (((30, 30), (34.25, 38.75), (45, 45)), True, True),        # a sample exactly on the corner: inclusive
    (((34.2499, 36), (34.2499, 37)), False, False),            # just outside the left edge, moving along it
    (((33, 33), (40, 40)), False, True),                       # stepping over the box in one step
    (((33, 40), (40, 47)), False, False),                      # passing above the box
    (((30, 38.5), (38.5, 30)), False, True),                   # a segment touching the corner (34.25, 34.25)
    (((30, 38.4), (38.4, 30)), False, False),                  # ... and one just missing it
])
def test_intersection_collision_rule(game, points, sampled, continuous):
    x = traj(*points)
    assert M.collided_sampled(game, x)[0] == sampled
    assert M.collided_continuous(game, x)[0] == continuous


def test_collision_box_is_the_type_a_box_for_every_configuration():
    x = traj((32, 36), (32, 36))  # inside the na window of player 1, outside the a box
    assert not M.collided_sampled(make_game("intersection", types=("na", "na")), x)[0]
    assert M.collided_sampled(make_game("intersection", types=("na", "na"), collision_box="types"), x)[0]


@pytest.mark.parametrize("params", [{}, {"types": ("na", "a"), "collision_box": "types"}])
def test_separation_sign_agrees_with_the_collision_test(params):
    game = make_game("intersection", **params)
    x = np.random.default_rng(0).uniform(28, 45, size=(5000, 4))
    np.testing.assert_array_equal(M.separation(game, x) <= 0, game.collides(x))
    assert M.separation(game, np.array([30.0, 20, 36, 20])) == pytest.approx(game.window(1.0)[0] - 30.0
                                                                              if not params else 31.25 - 30.0)


def test_narrow_road_collision_rule():
    game = make_game("narrow_road")

    def two_cars(rel_x, rel_y):  # relative position (R - px2 - px1, py2 - py1) at each sample
        rows = [[20.0, 35.0, 0.0, 20.0, game.R - 20.0 - dx, 35.0 + dy, 0.0, 20.0] for dx, dy in zip(rel_x, rel_y)]
        return np.array([rows])

    on_threshold = two_cars([3.0, 1.5, -3.0], [0.0, 0.0, 0.0])
    assert M.collided_sampled(game, on_threshold)[0]
    assert M.separation(game, on_threshold[0, 1]) == pytest.approx(0.0)
    through = two_cars([3.0, -3.0], [0.5, 0.5])  # head-on pass between samples, 0.5 m lateral offset
    assert not M.collided_sampled(game, through)[0]
    assert M.collided_continuous(game, through)[0]
    beside = two_cars([3.0, -3.0], [1.6, 1.6])  # passes at 1.6 m > eta
    assert not M.collided_continuous(game, beside)[0]


def test_wilson_interval_hand_values():
    lo, hi = M.wilson_interval(1, 5)
    assert (lo, hi) == pytest.approx((0.036224, 0.624465), abs=1e-6)
    lo, hi = M.wilson_interval(0, 600)
    assert lo == 0.0 and hi == pytest.approx(1.959964**2 / (600 + 1.959964**2), rel=1e-6)
    assert M.Rate.from_counts(10, 600).percent() == "1.67% [0.91, 3.04]"


def test_avoidable_accounting_on_flags():
    collided = np.array([True, True, False, False, True])
    gt = np.array([True, False, False, True, True])
    s = M.safety(collided, gt)
    assert (s["collision"].count, s["collision"].n) == (3, 5)
    assert (s["avoidable"].count, s["avoidable"].n) == (1, 5)  # only start 1: full denominator
    assert (s["gt_collision"].count, s["gt_collision"].n) == (3, 5)
    np.testing.assert_array_equal(s["avoidable_flags"], [False, True, False, False, False])
    assert M.safety(collided)["avoidable"] is None


def test_avoidable_accounting_and_errors_end_to_end(tmp_path, game):
    """Constructed case: a zero value model makes both cars coast. Starts A and B meet in the box in closed
    loop; C does not. The (hand-made) ground truth of A collides, of B and C does not -> 1 avoidable of 3."""
    t = np.linspace(0.0, 3.0, 151)
    starts = np.array([[15.0, 20.0, 15.0, 20.0], [15.0, 20.0, 15.0, 20.0], [15.0, 25.0, 15.0, 18.0]])
    coast = starts[:, None, :] + np.zeros((3, 151, 4))
    coast[..., 0] += starts[:, None, 1] * t
    coast[..., 2] += starts[:, None, 3] * t
    gt_x = coast.copy()
    gt_x[1, :, 2] = 15.0 + 5.0 * t  # B's ground truth: player 2 waits, no collision
    gt_x[1, 1:, 3] = 5.0
    write_dataset(tmp_path / "gt", game, t, gt_x, np.full((3, 151, 2), -1.5),
                  [np.full((3, 151, 1), 0.5), np.full((3, 151, 1), -0.5)])
    test = load_test_set(tmp_path / "gt")
    model = LoadedModel(scripted(ZeroValue()), ModelInfo(source="zero", kind="torchscript"), tmp_path)
    result = evaluate(model, test, EvalSettings())
    np.testing.assert_array_equal(result.table["collided"], [True, True, False])
    np.testing.assert_array_equal(result.table["gt_collided"], [True, False, False])
    np.testing.assert_array_equal(result.table["avoidable"], [False, True, False])
    m = result.summary["metrics"]
    assert (m["collisions"], m["avoidable_collisions"], m["gt_collisions"], m["n_starts"]) == (2, 1, 1, 3)
    assert m["avoidable_collision_rate"] == pytest.approx(1 / 3)
    np.testing.assert_allclose(result.arrays["x"], coast, atol=1e-4)  # the coasting closed loop
    assert m["value_mae"] == pytest.approx(1.5) and m["value_median_ae"] == pytest.approx(1.5)
    assert m["control_mae"] == pytest.approx(0.5) and m["control_abs_error_variance"] == pytest.approx(0.0)
    assert result.table["min_separation"].iloc[2] > 0 > result.table["min_separation"].iloc[0]
    free = select(test, collision_free=True)
    np.testing.assert_array_equal(free.traj_id, [1, 2])
    np.testing.assert_array_equal(free.gt["x"], test.gt["x"][1:])
    first = select(test, collision_free=True, limit=1)
    assert first.describe()["selection"] == "collision-free ground truth, first 1"
    assert evaluate(model, first).summary["metrics"]["avoidable_collisions"] == 1
    with pytest.raises(ValueError, match="limit"):
        select(test, collision_free=True, limit=3)
