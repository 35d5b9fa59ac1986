"""Benchmark: the 600-start Case 1 closed-loop evaluation, batched, against a per-trajectory loop.

    python bench/evaluate.py [--n 600] [--loop-n 20] [--repeats 5] [--threads N] [--model FILE.pt] [--device cpu]

The model is the reference's network size (input -> 64, three 64 -> 64 layers, tanh, linear output; one
network for both players by swapping the blocks, inputs normalised to X_HJ) with random weights, scripted
to the interchange TorchScript format, unless ``--model`` names a trained one. Both loops do the same work:
151 samples (150 steps of 0.02 s, semi-implicit Euler), the controls of both players from the network
gradient at every sample, the actual-value bookkeeping and the collision test. The per-trajectory loop is
the reference's structure (one start, one step, one player at a time, a 1-row network call and one autograd
call per player); it is timed on ``--loop-n`` starts and scaled to ``--n``. Also timed: the value and
control errors on 600 x 151 ground-truth-sized states, and their sum per model, times 32 models (a full
Table I: four methods, four type configurations, two domains).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from evaluation import metrics as M
from evaluation.closed_loop import actual_values, autograd_costates, model_dtype, prepare_model, rollout
from evaluation.models import load_torchscript
from games.registry import make_game


class ReferenceNet(torch.nn.Module):
    def __init__(self, game, width: int = 64, hidden: int = 3):
        super().__init__()
        box = game.domain("hj")
        n1 = game.player_dims[0]
        lo = torch.tensor([0.0, *box.lower[:n1], *box.lower[n1:]])
        hi = torch.tensor([game.horizon, *box.upper[:n1], *box.upper[n1:]])
        self.register_buffer("lo", lo)
        self.register_buffer("hi", hi)
        self.n1 = n1
        layers = [torch.nn.Linear(game.state_dim + 1, width), torch.nn.Tanh()]
        for _ in range(hidden):
            layers += [torch.nn.Linear(width, width), torch.nn.Tanh()]
        self.net = torch.nn.Sequential(*layers, torch.nn.Linear(width, 1))

    def forward(self, t: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        tau = (self.lo[0] + self.hi[0]) - t  # time to go, as the reference feeds it
        own = torch.cat([tau[:, None], x], dim=1)
        other = torch.cat([tau[:, None], x[:, self.n1:], x[:, :self.n1]], dim=1)
        both = torch.cat([own, other], dim=0)
        z = 2 * (both - self.lo) / (self.hi - self.lo) - 1
        v = self.net(z)[:, 0]
        n = x.shape[0]
        return torch.stack([v[:n], v[n:]], dim=1) * 10.0


def per_trajectory_loop(game, model, starts, dt=0.02, steps=150):
    """The reference's structure: one trajectory, one step, one player at a time."""
    dtype = model_dtype(model)
    out = []
    for x0 in starts:
        x = torch.as_tensor(x0, dtype=torch.float64)[None]
        xs, us = [x], []
        for k in range(steps + 1):
            t = torch.full((1,), k * dt, dtype=dtype)
            p = []
            for i in range(2):
                xi = x.to(dtype).requires_grad_(True)
                (g,) = torch.autograd.grad(model(t, xi)[0, i], xi)
                p.append(g[0].to(torch.float64))
            u = game.controls(torch.stack(p)[None])
            us.append(u)
            if k < steps:
                half = x.clone()
                half[:, 1] += u[0][:, 0] * dt
                half[:, 3] += u[1][:, 0] * dt
                half[:, 0] += half[:, 1] * dt
                half[:, 2] += half[:, 3] * dt
                x = half
                xs.append(x)
        traj = torch.stack(xs, 1)
        controls = [torch.stack([u[i] for u in us], 1) for i in range(2)]
        actual_values(game, traj, controls, dt)
        out.append(M.collided_sampled(game, traj.numpy())[0])
    return np.array(out)


def timed(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return result, min(times), statistics.median(times)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=600)
    parser.add_argument("--loop-n", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, help="torch intra-op threads (default: torch's)")
    parser.add_argument("--model", help="an interchange TorchScript value model (default: random reference-size)")
    parser.add_argument("--types", default="a,a")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--json", help="also write the numbers to this JSON file")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    game = make_game("intersection", types=tuple(args.types.split(",")))
    torch.manual_seed(0)
    if args.model:
        model = prepare_model(load_torchscript(args.model, args.device)[0])
    else:
        model = prepare_model(torch.jit.script(ReferenceNet(game).to(args.device)))
    starts = game.sample("gt", args.n, np.random.default_rng(0))
    oracle = autograd_costates(model)

    def batched():
        roll = rollout(game, oracle, starts, device=args.device)
        x = roll.x.cpu().numpy()
        return M.collided_sampled(game, x), M.collided_continuous(game, x)

    batched()  # warm-up (TorchScript profiling runs)
    (flags, _), best, median = timed(batched, args.repeats)
    roll = rollout(game, oracle, starts, device=args.device).numpy()
    gt = {"t": roll["t"], "x": roll["x"], "value": roll["value"], "controls": roll["controls"]}
    _, err_best, err_median = timed(lambda: M.ground_truth_errors(game, oracle, gt), max(2, args.repeats // 2))

    loop_starts = starts[:args.loop_n]
    per_trajectory_loop(game, model, loop_starts[:2])  # warm-up
    loop_flags, loop_time, _ = timed(lambda: per_trajectory_loop(game, model, loop_starts), 1)
    assert np.array_equal(loop_flags, flags[:args.loop_n]), "the per-trajectory loop disagrees with the batch"
    loop_full = loop_time / len(loop_starts) * args.n
    result = {
        "device": args.device, "threads": torch.get_num_threads(), "n": args.n, "steps": 150,
        "batched_rollout_and_collisions_s": {"min": best, "median": median},
        "per_trajectory_loop_s_per_trajectory": loop_time / len(loop_starts),
        "per_trajectory_loop_s_scaled_to_n": loop_full,
        "speedup_min": loop_full / best, "speedup_median": loop_full / median,
        "ground_truth_errors_600x151_s": {"min": err_best, "median": err_median},
        "table1_32_models_s_estimate": 32 * (median + err_median),
        "collision_rate_random_model": float(flags.mean()),
    }
    print(f"Case 1 closed loop, {args.n} starts x 150 steps, {args.device}, {result['threads']} thread(s):")
    print(f"  batched rollout + collision checks: {best:.3f} s (median {median:.3f} s)")
    print(f"  per-trajectory loop: {loop_time / len(loop_starts) * 1e3:.1f} ms per trajectory, "
          f"{loop_full:.1f} s for {args.n} (measured on {len(loop_starts)})")
    print(f"  ratio: {loop_full / best:.0f}x (median {loop_full / median:.0f}x)")
    print(f"  value/control errors on {args.n} x 151 states: {err_best:.3f} s (median {err_median:.3f} s)")
    print(f"  full Table I estimate (32 models): {result['table1_32_models_s_estimate']:.1f} s")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
