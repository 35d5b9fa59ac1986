"""Cost of one Pontryagin-rollout (PR) training step, against another commit's in the same run.

One step of ``intersection/pr-fast`` and ``narrow_road/pr-fast`` as their learner takes it (the batch's rollouts
under the network's feedback, the backward costates and values, the fit, Adam), timed apart from Lightning:
``--steps`` steps after two warm-up steps, one torch thread, process CPU seconds per step (on a shared machine
wall-clock is not stable; the worker's JSON has both). With ``--against REV`` the same is timed in a subprocess
on an export of that commit, alternating with this tree's, and new/old is printed per preset.

    python bench/pr_step.py [--steps 20] [--rounds 2] [--against REV]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from cli_steps import export_commit

PRESETS = ("intersection/pr-fast", "narrow_road/pr-fast")


def _time_steps(preset: str, steps: int) -> dict:
    """Seconds per step (process CPU and wall) of ``preset``'s learner."""
    import numpy as np
    import torch

    from configs import load_config
    from modules.learners import build_learner

    torch.set_num_threads(1)
    torch.manual_seed(0)
    config = load_config(preset)
    game = config.game.build()
    learner = build_learner(config, game)
    starts = torch.tensor(game.sample(config.method.start_domain, config.method.rollout_starts,
                                      np.random.default_rng(0)), dtype=torch.float32)
    optimiser = torch.optim.Adam(learner.parameters(), 1e-3)

    def one(step):
        optimiser.zero_grad()
        sum(learner.loss_terms({"starts": starts}, step).values()).backward()
        optimiser.step()

    for k in range(2):
        one(k)
    cpu, wall = time.process_time(), time.perf_counter()
    for k in range(steps):
        one(k + 2)
    return {"cpu": (time.process_time() - cpu) / steps, "wall": (time.perf_counter() - wall) / steps}


def _timed_in(tree: str, preset: str, steps: int) -> dict:
    env = dict(os.environ, PYTHONPATH=tree, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    out = subprocess.run([sys.executable, __file__, "--worker", preset, "--steps", str(steps)], env=env, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20, help="timed steps per measurement (after 2 warm-up steps)")
    ap.add_argument("--rounds", type=int, default=2, help="alternating rounds per preset with --against")
    ap.add_argument("--against", metavar="REV", help="also time the PR step of this commit, alternating")
    ap.add_argument("--worker", metavar="PRESET", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(_time_steps(args.worker, args.steps)))
        return
    root = Path(__file__).resolve().parent.parent
    with tempfile.TemporaryDirectory() as old:
        if args.against:
            export_commit(root, args.against, Path(old))
        for preset in PRESETS:
            times = {"new": [], "old": []}
            for _ in range(args.rounds if args.against else 1):
                if args.against:
                    times["old"].append(_timed_in(old, preset, args.steps)["cpu"])
                times["new"].append(_timed_in(str(root), preset, args.steps)["cpu"])
            new = sum(times["new"]) / len(times["new"])
            line = f"{preset:24s} this tree: {new:.4f} CPU s/step"
            if args.against:
                t_old = sum(times["old"]) / len(times["old"])
                line += f", {args.against}: {t_old:.4f} CPU s/step, new/old {new / t_old:.3f}"
            print(line + f" ({args.steps} steps, {len(times['new'])} rounds)", flush=True)


if __name__ == "__main__":
    main()
