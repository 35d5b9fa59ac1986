"""Ground-truth throughput: trajectories per second per core, against baselines measured in this run.

For Case 1 (a,a) and Case 2 it solves the same starts (a) with nashlab's solver as shipped (the starts side
by side, as ``generate`` solves a shard; also timed one by one, "1-by-1") and (b) with the same solver but
scipy's finite-difference Jacobians (the reference's way), and prints the ratio;
then it times `generate` with --jobs 1 and --jobs 2 on the same configuration and prints the speed-up.
Machines here are noisy: only the ratios within one run are meaningful. ``--against REV`` also times the
solver of another commit (an export of it, in a worker subprocess beside one of this tree's, the two fed the same
chunks of 24 starts in turn, about a shard) and prints new/old per case; ``--skip-jobs`` leaves out the --jobs test.

    python bench/ground_truth.py [--n 96] [--n-fd 6] [--against 9341e4c [--rounds 2] [--all-types]] [--skip-jobs]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from cli_steps import export_commit

from games.pmp.generate import GenerationConfig, generate
from games.pmp.solve import Solver, SolverSettings


def _solve_all(config: GenerationConfig, starts: np.ndarray, settings: SolverSettings,
               width: int | None = None) -> tuple[float, float]:
    """Seconds per start and the converged fraction: the starts solved as ``generate`` solves a shard (side by
    side, ``Solver.solve_many``; ``width`` 1: one by one); a tree without ``solve_many`` solves one by one."""
    solver = Solver(config.build_game(), settings)
    many = getattr(solver, "solve_many", None)
    t0 = time.perf_counter()
    if many is None:
        ok = sum(solver.solve(x).converged for x in starts)
    else:
        ok = sum(r.converged for r in (many(starts) if width is None else many(starts, width=width)))
    return (time.perf_counter() - t0) / len(starts), ok / len(starts)


def _cases(n: int, all_types: bool = False) -> list[GenerationConfig]:
    """Case 1 (a,a) and Case 2; with ``all_types`` also Case 1 (a,na), (na,a) and (na,na)."""
    cases = [GenerationConfig(game="intersection", game_params={"types": ("a", "a")}, n=n, seed=101),
             GenerationConfig(game="narrow_road", n=n, seed=101)]
    return cases + ([GenerationConfig(game="intersection", game_params={"types": t}, n=n, seed=101)
                     for t in (("a", "na"), ("na", "a"), ("na", "na"))] if all_types else [])


class _Worker:
    """A subprocess that solves chunks of one case's starts with the code in ``tree`` (one thread) and reports
    each chunk's seconds: two of them, fed chunks in turn, see the same machine within seconds of each other."""

    def __init__(self, tree: str, case: int, n: int):
        env = dict(os.environ, PYTHONPATH=tree, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
        self.proc = subprocess.Popen([sys.executable, __file__, "--worker", str(case), "--n", str(n)], env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

    def solve(self, first: int, last: int) -> float:
        self.proc.stdin.write(f"{first} {last}\n")
        self.proc.stdin.flush()
        return json.loads(self.proc.stdout.readline())["seconds"]

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(timeout=60)


def _serve(case: int, n: int) -> None:
    """The worker's side: read ``first last`` lines, solve those starts, print their seconds."""
    config = _cases(n, all_types=True)[case]
    starts = config.starts()
    _solve_all(config, starts[:2], config.solver)  # imports and caches, outside the timings
    for line in sys.stdin:
        first, last = map(int, line.split())
        seconds = _solve_all(config, starts[first:last], config.solver)[0] * (last - first)
        print(json.dumps({"seconds": seconds}), flush=True)


def _against(rev: str, n: int, rounds: int = 2, all_types: bool = False, chunk: int = 24) -> None:
    """Per case: this tree's solver and ``rev``'s in two worker processes, given the same chunks of ``chunk``
    starts in turn (which goes first alternates), ``rounds`` passes over the ``n`` starts; prints new/old."""
    root = Path(__file__).resolve().parent.parent
    with tempfile.TemporaryDirectory() as old:
        export_commit(root, rev, Path(old))
        for case, config in enumerate(_cases(n, all_types)):
            workers = {"old": _Worker(old, case, n), "new": _Worker(str(root), case, n)}
            times = {"old": 0.0, "new": 0.0}
            k = 0
            for _ in range(rounds):
                for first in range(0, n, chunk):
                    for name in (("old", "new") if k % 2 else ("new", "old")):
                        times[name] += workers[name].solve(first, min(n, first + chunk))
                    k += 1
            for w in workers.values():
                w.close()
            t_old, t_new = (times[k] / (rounds * n) for k in ("old", "new"))
            name = f"{config.game} {','.join(config.game_params.get('types', ()))}"
            print(f"{name:24s} {rev}: {t_old:.3f} s/traj, this tree: {t_new:.3f} s/traj, new/old {t_new / t_old:.3f} "
                  f"({n} starts, {rounds} rounds, the two alternating every {chunk} starts)", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=96, help="starts per case for the shipped solver and --against (per-start "
                    "times vary 5x: 24 starts hold two of the slowest Case 2 starts and read about 25%% slow)")
    ap.add_argument("--n-fd", type=int, default=6, help="starts per case for the finite-difference baseline")
    ap.add_argument("--n-jobs", type=int, default=64, help="starts per case for the --jobs scaling test "
                    "(worker start-up costs about 2 s, so small runs do not scale)")
    ap.add_argument("--against", metavar="REV",
                    help="also time the solver of this commit, alternating with this tree's")
    ap.add_argument("--rounds", type=int, default=2, help="--against: passes over the starts per case (the two "
                    "solvers alternate every 24 starts: the machines here drift by 10-20%% over minutes)")
    ap.add_argument("--all-types", action="store_true",
                    help="--against also times Case 1 with types (a,na), (na,a) and (na,na)")
    ap.add_argument("--skip-jobs", action="store_true", help="leave out the generate --jobs 1/2 test")
    ap.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    cases = _cases(args.n)
    if args.worker is not None:
        _serve(args.worker, args.n)
        return
    print(f"{'case':24s} {'s/traj':>8s} {'conv':>6s} {'1-by-1':>8s} {'FD s/traj':>10s} {'FD conv':>8s} "
          f"{'speed-up':>9s}")
    for config in cases:
        starts = config.starts()
        shipped, conv = _solve_all(config, starts, config.solver)
        alone, _ = _solve_all(config, starts, config.solver, width=1)  # the same solutions, one start at a time
        fd_settings = dataclasses.replace(config.solver, analytic_jacobians=False)
        fd, fd_conv = _solve_all(config, starts[:args.n_fd], fd_settings)
        name = f"{config.game} {','.join(config.game_params.get('types', ()))}"
        print(f"{name:24s} {shipped:8.3f} {conv:6.0%} {alone:8.3f} {fd:10.3f} {fd_conv:8.0%} {fd / shipped:8.1f}x",
              flush=True)
    if args.against:
        _against(args.against, args.n, rounds=args.rounds, all_types=args.all_types)
    for config in ([] if args.skip_jobs else cases):
        config = dataclasses.replace(config, n=args.n_jobs, shard_size=max(1, args.n_jobs // 16))
        times = {}
        for jobs in (1, 2):
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                generate(config, tmp, jobs=jobs, progress=False)
                times[jobs] = time.perf_counter() - t0
        print(f"{config.game:24s} generate --jobs 1: {times[1]:.1f} s, --jobs 2: {times[2]:.1f} s, "
              f"speed-up {times[1] / times[2]:.2f}x ({args.n_jobs / times[2]:.2f} traj/s on 2 cores)")


if __name__ == "__main__":
    main()
