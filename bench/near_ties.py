"""Avoidable collisions on the near-tie starts of Case 1, from `nashlab evaluate` outputs.

    python bench/near_ties.py EVAL_DIR [EVAL_DIR ...] [--tie 0.01] [--json OUT] [--pool CKPT [CKPT ...]]

A start ``(d1, v1, d2, v2)`` of the intersection game is a **near tie** when the two cars, each keeping its
initial speed, would reach the near edge of the collision box within ``--tie`` seconds of each other:
``|t1 - t2| < tie`` with ``t_i = (lo_i - d_i) / v_i`` and ``lo_i`` the box's lower edge on car i's road
(34.25 m for the reference box, ``game.box()``). Who passes first is then decided by a few centimetres, and
the value jumps across exactly these starts (docs/learning.md, "Residual-adaptive collocation").

For each evaluation directory (its ``trajectories.csv`` and ``summary.json``) this prints the avoidable
collisions on all starts, on the near ties and on the rest, each with its Wilson 95% interval, the share of
the avoidable collisions that fall on near ties, and the median ``|t1 - t2|`` over all starts. The first
directory is the baseline: the others' near-tie rates are also printed as a ratio of its.

``--pool CKPT`` (a training checkpoint of a config with ``data.adaptive``, e.g. ``final.ckpt``) says where
that network's adaptive draws land: one batch of its last step is drawn with the checkpoint's own weights,
and the uniform rows and the pool's rows are each counted as states that are near ties (both cars still
before the box, ``|t1 - t2| < tie`` from their current positions and speeds) and states inside the
collision box.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from evaluation.metrics import wilson_interval
from games.registry import make_game


def arrival_gap(game, starts: np.ndarray) -> np.ndarray:
    """``|t1 - t2|`` in seconds for ``starts[N, 4]`` = ``(d1, v1, d2, v2)`` at constant initial speeds."""
    (lo1, _), (lo2, _) = game.box()
    t1 = (lo1 - starts[:, 0]) / starts[:, 1]
    t2 = (lo2 - starts[:, 2]) / starts[:, 3]
    return np.abs(t1 - t2)


def _rate(flags: np.ndarray) -> dict:
    k, n = int(flags.sum()), int(flags.size)
    lo, hi = wilson_interval(k, n)
    return {"count": k, "n": n, "rate": k / n if n else float("nan"), "lo": lo, "hi": hi}


def near_tie_summary(directory: Path, tie: float) -> dict:
    summary = json.loads((directory / "summary.json").read_text())
    table = pd.read_csv(directory / "trajectories.csv")
    test = summary["test"]
    if test.get("game") != "intersection":
        raise ValueError(f"{directory}: an evaluation on {test.get('game')!r}; near ties are defined for the "
                         f"intersection game (Case 1)")
    game = make_game("intersection", types=tuple(test["types"]))
    missing = [c for c in (*game.state_names, "avoidable") if c not in table.columns]
    if missing:
        raise ValueError(f"{directory}: trajectories.csv lacks {missing}; is it a Case-1 evaluation with ground truth?")
    gap = arrival_gap(game, table[list(game.state_names)].to_numpy(float))
    avoidable = table["avoidable"].to_numpy(bool)
    near = gap < tie
    return {"evaluation": str(directory), "tie_seconds": tie, "median_gap_seconds": float(np.median(gap)),
            "all": _rate(avoidable), "near_ties": _rate(avoidable[near]), "others": _rate(avoidable[~near]),
            "share_of_avoidable_on_near_ties": float(avoidable[near].sum() / avoidable.sum()) if avoidable.any()
            else float("nan")}


def pool_landing(checkpoint: Path, tie: float) -> dict:
    """Where the adaptive rows of one batch of ``checkpoint``'s last step land, against its uniform rows."""
    import math

    import torch

    from datamodules import build_datamodule
    from datamodules.adaptive import adaptive_rows
    from modules.learners import learner_class

    state = torch.load(checkpoint, map_location="cpu", weights_only=False)
    raw = state["hyper_parameters"]["config"]
    learner = learner_class(raw)(raw)
    learner.load_state_dict(state["state_dict"])
    config = learner.config
    if config.data.adaptive is None:
        raise ValueError(f"--pool: {checkpoint} was trained without data.adaptive")
    datamodule, cpu = build_datamodule(config), torch.device("cpu")
    step = config.trainer.max_steps - 1
    generator = torch.Generator().manual_seed(config.trainer.seed)
    batch = datamodule.training_batch(learner.batch_keys(step), step, generator, cpu,
                                      scorer=learner.collocation_scores)["collocation"]
    data = config.data
    n_pool = adaptive_rows(data.adaptive, data.collocation_points, data.terminal_points)
    n_uniform = data.collocation_points - data.terminal_points - n_pool
    game = learner.problem.game
    (lo1, hi1), (lo2, hi2) = game.box()

    def counts(x: np.ndarray) -> dict:
        before = (x[:, 0] < lo1) & (x[:, 2] < lo2)
        gap = np.where(before, arrival_gap(game, x), math.inf)
        inside = (x[:, 0] >= lo1) & (x[:, 0] <= hi1) & (x[:, 2] >= lo2) & (x[:, 2] <= hi2)
        return {"n": int(x.shape[0]), "near_tie": float((gap < tie).mean()), "in_box": float(inside.mean())}

    x = batch["x"].numpy()
    return {"checkpoint": str(checkpoint), "step": step, "uniform_rows": counts(x[:n_uniform]),
            "pool_rows": counts(x[n_uniform:n_uniform + n_pool])}


def _pct(rate: dict) -> str:
    return f"{100 * rate['rate']:.2f}% [{100 * rate['lo']:.2f}, {100 * rate['hi']:.2f}] ({rate['count']}/{rate['n']})"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("evaluations", nargs="*", type=Path, help="`nashlab evaluate` output directories")
    parser.add_argument("--tie", type=float, default=0.01, help="near-tie threshold on |t1 - t2| in s (0.01)")
    parser.add_argument("--json", type=Path, help="also write the numbers here")
    parser.add_argument("--pool", nargs="+", type=Path, default=[],
                        help="training checkpoints with data.adaptive: where their adaptive draws land")
    args = parser.parse_args(argv)
    if not args.tie > 0:
        parser.error(f"--tie: {args.tie} is not a positive number of seconds; e.g. --tie 0.01")
    if not args.evaluations and not args.pool:
        parser.error("give evaluation directories, --pool checkpoints, or both")
    rows = [near_tie_summary(d, args.tie) for d in args.evaluations]
    pools = [pool_landing(c, args.tie) for c in args.pool]
    for pool in pools:
        u, a = pool["uniform_rows"], pool["pool_rows"]
        print(f"{pool['checkpoint']} (step {pool['step']}): near-tie states {100 * u['near_tie']:.2f}% of "
              f"{u['n']} uniform rows, {100 * a['near_tie']:.2f}% of {a['n']} pool rows; inside the box "
              f"{100 * u['in_box']:.2f}% uniform, {100 * a['in_box']:.2f}% pool")
    base = rows[0]["near_ties"]["rate"] if rows else None
    for row in rows:
        ratio = row["near_ties"]["rate"] / base if base else float("nan")
        print(f"{row['evaluation']}\n  all starts:      {_pct(row['all'])}\n"
              f"  near ties (<{args.tie:g} s): {_pct(row['near_ties'])}  ratio to the first: {ratio:.3g}\n"
              f"  other starts:    {_pct(row['others'])}\n"
              f"  share of the avoidable collisions on near ties: {row['share_of_avoidable_on_near_ties']:.3f}; "
              f"median |t1 - t2| over all starts: {row['median_gap_seconds']:.4f} s")
    if args.json:
        args.json.write_text(json.dumps({"evaluations": rows, "pools": pools}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
