"""Incomplete information: the prior, a hand-computed Bayes update, the decisions, Table III."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch
from eval_helpers import LinearSpeedValue, scripted, tiny_model

from evaluation.belief import BeliefSettings, BeliefSimulator, estimate_types, prior_table, table3
from evaluation.closed_loop import autograd_costates
from evaluation.tables import table3_from_long
from games.registry import make_game

PAIRS = list(itertools.product(("na", "a"), repeat=2))


def test_prior_table_is_the_reference_construction():
    p = prior_table(BeliefSettings())  # believed (na, NN) for both, weight 0.8
    per_player = np.array([0.8 * 0.2, 0.8 * 0.8, 0.2 * 0.2, 0.2 * 0.8])  # (na,.1) (na,.5) (a,.1) (a,.5)
    np.testing.assert_allclose(p, np.outer(per_player, per_player))
    assert p.sum() == pytest.approx(1.0)


def _two_type_simulator(game):
    """Type-pair models with constant costates: player 1's speed costate 4 if it is aggressive else 0,
    player 2's 6 if aggressive else -2 (so the true aggressive players accelerate at 2 and 3 m/s^2)."""
    oracles = {}
    for t1, t2 in PAIRS:
        c1, c2 = (4.0 if t1 == "a" else 0.0), (6.0 if t2 == "a" else -2.0)
        oracles[(t1, t2)] = autograd_costates(scripted(LinearSpeedValue(c1, c2)).double())
    return BeliefSimulator(game, oracles)


@pytest.mark.parametrize("mix_target", ["initial", "previous"])
def test_bayes_update_two_types_hand_computed(mix_target):
    game = make_game("intersection")
    settings = BeliefSettings(true_types=("a", "a"), true_rationality=(1.0, 1.0), believed_types=("na", "na"),
                              believed_rationality=(1.0, 1.0), rationalities=(1.0,), steps=2, mix_target=mix_target)
    starts = game.sample("gt", 2, np.random.default_rng(0))
    result = _two_type_simulator(game).run(starts, settings)
    np.testing.assert_array_equal(result.actions[:, :, 0], 2.0)  # argmax of 4u - u^2 on {-5..10}
    np.testing.assert_array_equal(result.actions[:, :, 1], 3.0)  # argmax of 6u - u^2

    grid = range(-5, 11)

    def boltzmann(c, u):  # P(u) = exp(c u - u^2) / sum_g exp(c g - g^2), rationality 1
        return math.exp(c * u - u * u) / sum(math.exp(c * g - g * g) for g in grid)

    like1 = {"na": boltzmann(0.0, 2), "a": boltzmann(4.0, 2)}
    like2 = {"na": boltzmann(-2.0, 3), "a": boltzmann(6.0, 3)}
    types = ("na", "a")
    b0 = np.array([[0.8 * 0.8, 0.8 * 0.2], [0.2 * 0.8, 0.2 * 0.2]])
    beliefs, b = [b0], b0
    for _ in range(2):
        post = np.array([[like1[types[i]] * like2[types[j]] * b[i, j] for j in range(2)] for i in range(2)])
        post /= post.sum()
        b = 0.95 * post + 0.05 * (b0 if mix_target == "initial" else b)
        beliefs.append(b)
    for k in range(3):
        np.testing.assert_allclose(result.belief[:, k], np.broadcast_to(beliefs[k], (2, 2, 2)), rtol=1e-9)
    assert result.belief[0, 2, 1, 1] > 0.9  # the evidence points at (a, a)


def test_mixing_targets_differ_after_the_first_update():
    game = make_game("intersection")
    base = dict(true_types=("a", "a"), true_rationality=(1.0, 1.0), believed_types=("na", "na"),
                believed_rationality=(1.0, 1.0), rationalities=(1.0,), steps=3)
    sim = _two_type_simulator(game)
    starts = game.sample("gt", 1, np.random.default_rng(1))
    a = sim.run(starts, BeliefSettings(**base, mix_target="initial")).belief
    b = sim.run(starts, BeliefSettings(**base, mix_target="previous")).belief
    np.testing.assert_allclose(a[:, 1], b[:, 1])
    assert not np.allclose(a[:, 2], b[:, 2])
    assert a[0, 3, 0, 0] > b[0, 3, 0, 0]  # pulled back toward the prior's favourite (na, na)


def test_empathetic_and_non_empathetic_estimates():
    b = torch.full((1, 4, 4), 0.001, dtype=torch.float64)
    b[0, 3, 2], b[0, 1, 0], b[0, 2, 1] = 0.4, 0.3, 0.25  # joint max at ((a,.5),(a,.1))
    base = dict(true_types=("na", "na"), true_rationality=(0.5, 0.5))
    th1, th2 = estimate_types(b, BeliefSettings(**base, decisions=("empathetic", "empathetic")))
    assert (int(th1), int(th2)) == (1, 1)  # both read the joint arg-max: a, a
    th1, th2 = estimate_types(b, BeliefSettings(**base, decisions=("non_empathetic", "non_empathetic")))
    assert int(th2) == 0  # player 1 reads its own row (na, .5): arg-max column (na, .1)
    assert int(th1) == 1  # player 2 reads its own column (na, .5): arg-max row (a, .1)


def test_missing_type_pair_is_refused():
    game = make_game("intersection")
    sim = BeliefSimulator(game, {("a", "a"): autograd_costates(tiny_model(game))})
    with pytest.raises(ValueError, match="type pair"):
        sim.run(game.sample("gt", 2, np.random.default_rng(0)))


def test_table3_for_two_methods_has_every_cell():
    game = make_game("intersection")
    methods = {name: {pair: autograd_costates(tiny_model(game, seed=s + k)) for k, pair in enumerate(PAIRS)}
               for name, s in (("HL", 0), ("SL", 10))}
    starts = game.sample("gt", 6, np.random.default_rng(2))
    long = table3(game, methods, starts, BeliefSettings(steps=10))
    assert len(long) == 4 * 2 * 2 and set(long["n"]) == {6}
    table = table3_from_long(long)
    assert list(table.display.columns) == ["True types", "Initial common belief (p1, p2)", "Hybrid", "Supervised",
                                           "Hybrid (NE)", "Supervised (NE)", "Hybrid (paper)", "Supervised (paper)"]
    assert len(table.display) == 4
    assert not table.display.isin(["n/a", ""]).any().any() and not table.display.isna().any().any()
    assert table.display["Supervised (paper)"].tolist() == ["0.00%", "8.00%", "2.67%", "6.67%"]
    paper = table.numbers.dropna(subset=["paper_pct"])  # the published numbers are the empathetic decisions'
    assert set(paper["decision"]) == {"empathetic"} and len(paper) == 8
