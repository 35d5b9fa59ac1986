"""Which guess strategies find the best-welfare equilibrium, and at what cost?

Solves every start with every strategy separately (the ``neighbour`` strategy warm-started from the
previous start's best solution) and prints, per strategy, the share of starts on which it found the best
equilibrium known for that start and its mean seconds, then the share reached by candidate portfolios.

    python bench/ground_truth_portfolio.py --game intersection --types a,a --n 100
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np

from games.pmp.solve import Solver, SolverSettings
from games.registry import make_game


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--game", default="intersection")
    ap.add_argument("--types", default="a,a")
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--seed", type=int, default=123)
    ap.add_argument("--domain", default="gt")
    args = ap.parse_args()
    params = {"types": tuple(args.types.split(","))} if args.game == "intersection" else {}
    game = make_game(args.game, **params)
    starts = game.sample(args.domain, args.n, np.random.default_rng(args.seed))
    names = ["neighbour", "consistent", "reference", "planned", "homotopy"]
    solvers = {s: Solver(game, SolverSettings(strategies=(s,), fallback=())) for s in names}
    found = {s: [] for s in names}  # per start: best welfare found by s (or -inf)
    seconds = {s: 0.0 for s in names}
    best_sol = None
    for x0 in starts:
        results = {}
        for s in names:
            if s == "neighbour":
                solvers[s]._previous = best_sol
            t0 = time.perf_counter()
            results[s] = solvers[s].solve(x0)
            seconds[s] += time.perf_counter() - t0
            found[s].append(results[s].chosen.welfare if results[s].chosen else -np.inf)
        winners = [r.chosen for r in results.values() if r.chosen]
        best_sol = (x0, max(winners, key=lambda e: e.welfare).sol) if winners else best_sol
    table = {s: np.array(v) for s, v in found.items()}
    best = np.max(np.stack(list(table.values())), axis=0)
    ok = np.isfinite(best)
    tol = 1e-2 * (1 + np.abs(best))
    print(f"{args.game} {args.types}: {ok.sum()}/{len(best)} starts solved by some strategy")
    for s in names:
        hit = (table[s] >= best - tol) & ok
        print(f"  {s:13s} best on {hit.mean():6.1%}  converged on {np.isfinite(table[s]).mean():6.1%}  "
              f"{seconds[s] / len(best) * 1000:7.1f} ms/start")
    for r in range(1, len(names) + 1):
        for combo in itertools.combinations(names, r):
            got = np.max(np.stack([table[s] for s in combo]), axis=0)
            hit = ((got >= best - tol) & ok).mean()
            cost = sum(seconds[s] for s in combo) / len(best)
            print(f"  portfolio {'+'.join(combo):48s} best on {hit:6.1%}  {cost * 1000:7.1f} ms/start")


if __name__ == "__main__":
    main()
