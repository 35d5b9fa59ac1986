"""Same equilibria as a recorded solver: per start, the chosen strategy, its (V1, V2) and every distinct
equilibrium found, for Case 1 (a,a), (a,na), (na,a), (na,na) and Case 2.

    python bench/ground_truth_equal.py --record FILE [--n 200]   # solve and write what was chosen
    python bench/ground_truth_equal.py --check FILE [--n 200]    # solve again and compare

Record with the old solver by running this script from an export of the old commit
(``git archive 9341e4c | tar -x -C OLD; PYTHONPATH=OLD python bench/ground_truth_equal.py --record FILE``),
then ``--check FILE`` in this tree. tests/data/pmp_equilibria.json keeps the first 20 starts per configuration
of such a record of 9341e4c (``--check`` it with ``--n 20``; tests/test_pmp.py checks 6). Values must agree within
``--rtol`` of ``1 + |V|`` (the solver's tolerance is 5e-3; the recorded and the new solutions agree to
rounding). Prints seconds per trajectory per configuration (one core; compare only within one machine's run).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from games.pmp.generate import GenerationConfig
from games.pmp.solve import Solver

CONFIGS = {"intersection-a-a": ("intersection", {"types": ("a", "a")}),
           "intersection-a-na": ("intersection", {"types": ("a", "na")}),
           "intersection-na-a": ("intersection", {"types": ("na", "a")}),
           "intersection-na-na": ("intersection", {"types": ("na", "na")}),
           "narrow_road": ("narrow_road", {})}
SEED = 7


def solve_sample(name: str, n: int, progress: int = 0, sample: int | None = None) -> tuple[list[dict], float]:
    """Solve the first ``n`` starts of ``name``'s sample of ``sample`` starts (default ``n``: the starts drawn
    depend on the sample's size); every ``progress`` starts (0: never) print how many converged so far."""
    game, params = CONFIGS[name]
    config = GenerationConfig(game=game, game_params=params, n=sample or n, seed=SEED)
    solver = Solver(config.build_game(), config.solver)
    rows, t0 = [], time.perf_counter()
    starts = config.starts()[:n]
    many = getattr(solver, "solve_many", None)  # as generate solves a shard; an older tree: one by one
    results = (r for k in range(0, n, config.shard_size) for r in
               (many(starts[k:k + config.shard_size]) if many else map(solver.solve, starts[k:k + config.shard_size])))
    for r in results:
        rows.append({"x0": r.x0.tolist(), "chosen": r.chosen.strategy if r.chosen else None,
                     "values": r.chosen.values.tolist() if r.chosen else None,
                     "equilibria": sorted([e.strategy, *e.values.tolist()] for e in r.equilibria)})
        if progress and len(rows) % progress == 0 and len(rows) < n:
            print(f"{name:20s} {sum(r['chosen'] is not None for r in rows)} of {len(rows)} converged so far",
                  flush=True)
    return rows, (time.perf_counter() - t0) / n


def _same(a, b, rtol: float) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return bool(np.all(np.abs(a - b) <= rtol * (1 + np.abs(a))))


def compare(recorded: list[dict], rows: list[dict], rtol: float) -> list[str]:
    """Differences between two samples' outcomes, one line each (empty: the same equilibria). Equilibria are
    compared by their values: which plan found one is a label, and two plans that reach the same solution
    tie (see :func:`ties`)."""
    problems = []
    for k, (a, b) in enumerate(zip(recorded, rows)):
        if not np.allclose(a["x0"], b["x0"], rtol=0, atol=1e-12):
            problems.append(f"start {k}: a different initial state")
            continue
        if (a["chosen"] is None) != (b["chosen"] is None):
            problems.append(f"start {k}: chosen {b['chosen']}, recorded {a['chosen']}")
            continue
        if a["chosen"] is None:
            continue
        if not _same(a["values"], b["values"], rtol):
            problems.append(f"start {k}: chosen values {b['values']} ({b['chosen']}), recorded {a['values']} "
                            f"({a['chosen']})")
        found, left = [e[1:] for e in a["equilibria"]], [e[1:] for e in b["equilibria"]]
        for v in found:
            match = next((w for w in left if _same(v, w, rtol)), None)
            if match is not None:
                left.remove(match)
        if len(found) != len(b["equilibria"]) or left:
            problems.append(f"start {k}: equilibria {[e[1:] for e in b['equilibria']]}, recorded {found}")
    return problems


def ties(recorded: list[dict], rows: list[dict]) -> list[str]:
    """Starts whose chosen equilibrium or whose equilibria carry another finder's label than recorded (the
    same values: two plans reached one solution, and which of them is named depends on rounding)."""
    return [f"start {k}: chosen {b['chosen']}, recorded {a['chosen']}; found by "
            f"{[e[0] for e in b['equilibria']]}, recorded {[e[0] for e in a['equilibria']]}"
            for k, (a, b) in enumerate(zip(recorded, rows))
            if a["chosen"] != b["chosen"] or [e[0] for e in a["equilibria"]] != [e[0] for e in b["equilibria"]]]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--record", metavar="FILE")
    mode.add_argument("--check", metavar="FILE")
    ap.add_argument("--n", type=int, default=200, help="starts per configuration (the first N of the record)")
    ap.add_argument("--rtol", type=float, default=1e-6)
    ap.add_argument("--configs", nargs="*", default=list(CONFIGS), choices=list(CONFIGS))
    ap.add_argument("--progress", type=int, default=0, metavar="K", help="print convergence every K starts")
    ap.add_argument("--out", metavar="FILE", help="with --check: also write this run's outcomes (a record)")
    args = ap.parse_args()
    record = {} if args.record else json.load(open(args.check))
    out, failed = {}, 0
    for name in args.configs:
        sample = record[name].get("sample", 200) if args.check else args.n  # records before this field: 200
        rows, seconds = solve_sample(name, args.n, args.progress, sample)
        converged = sum(r["chosen"] is not None for r in rows)
        line = f"{name:20s} {args.n} starts, {converged} converged, {seconds:.3f} s/traj"
        if args.check:
            if len(record[name]["rows"]) < args.n:
                raise SystemExit(f"{args.check} holds {len(record[name]['rows'])} starts of {name}, fewer than "
                                 f"--n {args.n}")
            problems = compare(record[name]["rows"][:args.n], rows, args.rtol)
            labels = ties(record[name]["rows"][:args.n], rows)
            failed += len(problems)
            line += f", {args.n - len({p.split(':')[0] for p in problems})}/{args.n} the same equilibria as " \
                    f"recorded, {len(labels)} of them found by another plan of equal welfare " \
                    f"(recorded at {record[name]['seconds_per_trajectory']:.3f} s/traj)"
            for p in problems[:10]:
                line += f"\n    {p}"
            for p in labels[:5]:
                line += f"\n    tie: {p}"
        print(line, flush=True)
        out[name] = {"seed": SEED, "sample": sample, "seconds_per_trajectory": seconds, "rows": rows}
        if args.record or args.out:  # after every configuration, so that a stopped run keeps what it finished
            target = args.record or args.out
            with open(f"{target}.partial", "w") as f:  # renamed whole: a stopped run never leaves half a file
                json.dump(out, f)
            os.replace(f"{target}.partial", target)
    raise SystemExit(1 if failed else 0)


if __name__ == "__main__":
    main()
