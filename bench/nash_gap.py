"""Benchmark: the Nash gap (exploitability) of a value model on a ground-truth test set, and its wall time.

    python bench/nash_gap.py [--model MODEL] --test TEST_DIR [--limit 100] [--iterations 200] [--dt 0.02]
        [--integrator semi_implicit] [--gamma G] [--device cpu] [--threads N] [--tracking-uri URI]
        [--collision-free] [--pmp] [--json FILE]

``--model`` (needed unless ``--pmp``) is what ``nashlab evaluate --model`` takes (a TorchScript file, a
checkpoint or an MLflow run id, through :func:`evaluation.models.load_model`), ``--test`` a dataset directory
written by ``nashlab generate`` (through :func:`evaluation.testset.load_test_set`; ``--collision-free`` and
``--limit`` select its starts as ``nashlab evaluate`` does). The model's recorded game and types must be the
test set's.

Printed: per player the gap ``nash_gap_<p>`` (mean, median, max in cost units and relative to ``|V_p|``), the
most negative raw gap, the share of starts whose best response converged, the mean iterations, the share of
best responses that collide, and the seconds the two best responses took (see :mod:`evaluation.nash_gap`).
With ``--pmp`` also the open-loop gap of the test set's ground truth itself (each player best-responding to the
other's PMP control sequence, held fixed), which is ~0 up to the discretisation of the 0.02 s grid for an
open-loop equilibrium; without ``--model`` only that is measured. The feedback gap of the ground truth would
need a PMP solve from every state a deviation reaches and is not measured. The starts are one batch: the time
grows with iterations x steps, and with the number of starts only through the batch's arithmetic (a GPU,
``--device cuda``, absorbs large batches).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import torch

from evaluation.models import check_state_dimension, load_model
from evaluation.nash_gap import nash_gap_metrics, open_loop_gap, summarise
from evaluation.testset import check_compatible, load_test_set, select

STATS = ("mean", "median", "max", "rel_mean", "rel_median", "rel_max", "raw_min", "converged_fraction",
         "iterations_mean", "br_collision_rate")


def _print(title: str, metrics: dict, prefix: str) -> None:
    print(title)
    for p in (1, 2):
        cells = [f"{s} {metrics[f'{prefix}_{p}_{s}']:.4g}" for s in STATS if f"{prefix}_{p}_{s}" in metrics]
        print(f"  player {p}: " + ", ".join(cells))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", help="TorchScript file, checkpoint or MLflow run id (needed unless --pmp)")
    parser.add_argument("--test", required=True, help="a ground-truth dataset directory (nashlab generate)")
    parser.add_argument("--limit", type=int, help="only the first N starts (default: all)")
    parser.add_argument("--collision-free", action="store_true", help="only starts whose ground truth does not collide")
    parser.add_argument("--iterations", type=int, default=200, help="Adam iterations per best response (default 200)")
    parser.add_argument("--dt", type=float, default=0.02)
    parser.add_argument("--rollout-steps", type=int, help="closed-loop steps (default: horizon / dt)")
    parser.add_argument("--integrator", default="semi_implicit")
    parser.add_argument("--gamma", type=float, help="soft-penalty shape (default: the game's)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, help="torch intra-op threads (default: torch's)")
    parser.add_argument("--tracking-uri", help="MLflow store of a run-id --model")
    parser.add_argument("--pmp", action="store_true", help="also the open-loop gap of the ground truth itself")
    parser.add_argument("--json", help="also write the numbers to this JSON file")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.model is None and not args.pmp:
        raise ValueError("--model: give a value model, or --pmp for the ground truth's open-loop gap alone")

    test = select(load_test_set(args.test), args.collision_free, args.limit)
    game = test.game
    print(f"test {args.test}: {len(test.starts)} starts of {game.name} {','.join(getattr(game, 'types', ()) or ())}, "
          f"{args.iterations} iterations")
    out = {"model": args.model, "test": args.test, "n": len(test.starts), "iterations": args.iterations}
    if args.model is not None:
        model = load_model(args.model, tracking_uri=args.tracking_uri, device=args.device)
        check_compatible(test, model.info)
        check_state_dimension(model.module, test.game, device=args.device)
        print(f"model {args.model} ({model.info.method or 'method unknown'})")
        metrics = nash_gap_metrics(game, model.module, test.starts, horizon_steps=args.rollout_steps, dt=args.dt,
                                   iterations=args.iterations, gamma=args.gamma, integrator=args.integrator,
                                   device=args.device)
        _print("feedback Nash gap of the model:", metrics, "nash_gap")
        print(f"  {metrics['nash_gap_seconds']:.1f} s for both players "
              f"({metrics['nash_gap_seconds'] / len(test.starts):.3f} s per start)")
        out.update(metrics)
    if args.pmp:
        t0 = time.perf_counter()
        gt = test.gt
        pmp = summarise(open_loop_gap(game, gt["t"], test.starts, gt["controls"], iterations=args.iterations,
                                      gamma=args.gamma, integrator=args.integrator), game, prefix="pmp_open_loop_gap")
        pmp["pmp_open_loop_gap_seconds"] = time.perf_counter() - t0
        _print(f"open-loop Nash gap of the PMP ground truth (its own {gt['t'][1] - gt['t'][0]:.3g} s grid):", pmp,
               "pmp_open_loop_gap")
        print(f"  {pmp['pmp_open_loop_gap_seconds']:.1f} s for both players")
        out.update(pmp)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2, sort_keys=True)
    return 0


if __name__ == "__main__":
    try:
        raise SystemExit(main())
    except (ValueError, FileNotFoundError) as exc:  # bad input: one line naming the field, as the CLI does
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
