"""Ground-truth throughput: trajectories per second per core, against baselines measured in this run.

For Case 1 (a,a) and Case 2 it solves the same starts (a) with nashlab's solver as shipped and (b) with
the same solver but scipy's finite-difference Jacobians (the reference's way), and prints the ratio;
then it times `generate` with --jobs 1 and --jobs 2 on the same configuration and prints the speed-up.
Machines here are noisy: only the ratios within one run are meaningful.

    python bench/ground_truth.py [--n 24] [--n-fd 6]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time

import numpy as np

from games.pmp.generate import GenerationConfig, generate
from games.pmp.solve import Solver, SolverSettings


def _solve_all(config: GenerationConfig, starts: np.ndarray, settings: SolverSettings) -> tuple[float, float]:
    solver = Solver(config.build_game(), settings)
    t0 = time.perf_counter()
    ok = sum(solver.solve(x).converged for x in starts)
    return (time.perf_counter() - t0) / len(starts), ok / len(starts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=24, help="starts per case for the shipped solver and the jobs test")
    ap.add_argument("--n-fd", type=int, default=6, help="starts per case for the finite-difference baseline")
    ap.add_argument("--n-jobs", type=int, default=64, help="starts per case for the --jobs scaling test "
                    "(worker start-up costs about 2 s, so small runs do not scale)")
    args = ap.parse_args()
    cases = [GenerationConfig(game="intersection", game_params={"types": ("a", "a")}, n=args.n, seed=101),
             GenerationConfig(game="narrow_road", n=args.n, seed=101)]
    print(f"{'case':24s} {'s/traj':>8s} {'conv':>6s} {'FD s/traj':>10s} {'FD conv':>8s} {'speed-up':>9s}")
    for config in cases:
        starts = config.starts()
        shipped, conv = _solve_all(config, starts, config.solver)
        fd_settings = dataclasses.replace(config.solver, analytic_jacobians=False)
        fd, fd_conv = _solve_all(config, starts[:args.n_fd], fd_settings)
        name = f"{config.game} {','.join(config.game_params.get('types', ()))}"
        print(f"{name:24s} {shipped:8.3f} {conv:6.0%} {fd:10.3f} {fd_conv:8.0%} {fd / shipped:8.1f}x")
    for config in cases:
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
