"""Benchmark: one parametric model against one model per type configuration (Case 1, Pontryagin rollouts).

    python bench/parametric.py --workdir DIR [--preset pr-pno-fast] [--steps 12000] [--parametric-steps STEPS]
                               [--n 600] [--parallel 2]

Trains ``intersection_types/PRESET`` once (the player types in the state, drawn anywhere in [1, 5]) and
``intersection/PRESET`` once at each fixed type pair (``--types a,a`` ... ``--types na,na``: the same network,
normalisers and schedule at fixed types), every one with ``nashlab train --steps STEPS`` (the schedule
rescaled, never cut), ``--parallel`` at a time, one torch thread each. Then it evaluates the parametric model
on an X_GT test set of each fixed type pair (``intersection_types`` domain ``gt-T1-T2``) and each
per-configuration model on the X_GT test set of its own pair (``intersection --types T1,T2``), both ``--n``
starts of seed 1000 at dt 0.02, and prints per pair the avoidable collisions with their Wilson intervals and
the ratio parametric / per-configuration (the target: at most 1.5), with the training wall-clock of each.
``--parametric-steps`` trains the parametric model longer than each per-configuration one: ``4 x --steps`` is
equal total compute (one model for the four pairs against four models).

Resumable: rerun the same command. Test sets resume like ``nashlab generate``; a finished training or
evaluation is recorded in ``DIR/bench-parametric/*.json`` (written to a ``.partial`` file and renamed) and never
redone; a training that was killed starts again. Results: ``DIR/bench-parametric/results-PRESET.json`` and a
Markdown table on stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from cli_steps import CLI, run_step, write_json

PAIRS = ("a-a", "a-na", "na-a", "na-na")
#: the PR presets that exist for both intersection and intersection_types
PRESETS = ("pr-pno-fast", "pr-fast")


def parametric(preset: str) -> str:
    return f"intersection_types/{preset}"


def per_config(preset: str, pair: str) -> str:
    """The per-configuration model of ``pair`` (``a-na``) as ``nashlab train`` arguments."""
    return f"intersection/{preset} --types {pair.replace('-', ',')}"





def test_sets(work: Path, n: int, env: dict, logs: Path) -> dict[tuple[str, str], Path]:
    """``(game, pair) -> directory`` of the X_GT test sets (``nashlab generate`` resumes an unfinished one)."""
    out = {}
    for pair in PAIRS:
        for game, args in (("intersection", ["--types", pair.replace("-", ","), "--domain", "gt"]),
                           ("intersection_types", ["--domain", f"gt-{pair}"])):
            target = work / "data" / f"test-{game}-{pair}-n{n}"
            if not (target / "manifest.json").exists():
                run_step([*CLI, "generate", game, *args, "--n", str(n), "--seed", "1000", "--dt", "0.02", "--jobs", "2",
                      "--out", str(target), "--no-progress"], env, logs / f"generate-{game}-{pair}.log")
            out[game, pair] = target
    return out


def train(model: str, steps: int, env: dict, logs: Path, suffix: str = "") -> dict:
    """Train ``model`` (``nashlab train`` arguments: a preset, perhaps with ``--types``) once; ``suffix`` tells
    its record from one of the same model at another length."""
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", model) + suffix
    record = logs / f"train-{stem}.json"
    if record.exists():
        return json.loads(record.read_text())
    seconds, stdout = run_step([*CLI, "train", *model.split(), "--steps", str(steps)], env,
                               logs / f"train-{stem}.log")
    result = {"model": model, "steps": steps, "train_seconds": seconds,
              "run_id": re.findall(r"^mlflow_run_id=(\S+)$", stdout, flags=re.M)[-1]}
    write_json(record, result)
    return result


def evaluate(run_id: str, test: Path, name: str, env: dict, logs: Path) -> dict:
    record = logs / f"eval-{name}.json"
    if record.exists():
        return json.loads(record.read_text())
    out = logs / f"eval-{name}"
    run_step([*CLI, "evaluate", "--model", run_id, "--test", str(test), "--threads", "1", "--no-figure", "--force",
          "--out", str(out)], env, logs / f"eval-{name}.log")
    metrics = json.loads((out / "summary.json").read_text())["metrics"]
    write_json(record, metrics)
    return metrics


def _cell(m: dict) -> str:
    return (f"{100 * m['avoidable_collision_rate']:.2f}% [{100 * m['avoidable_collision_rate_lo']:.2f}, "
            f"{100 * m['avoidable_collision_rate_hi']:.2f}]")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--workdir", required=True, help="work directory (its own MLflow store); rerun to resume")
    p.add_argument("--preset", choices=PRESETS, default=PRESETS[0],
                   help="the PR preset of both kinds of model (default pr-pno-fast, PR with the PNO ingredients)")
    p.add_argument("--steps", type=int, default=12000, help="training steps of every model (default 12000)")
    p.add_argument("--parametric-steps", type=int, default=None,
                   help="training steps of the parametric model (default --steps; 4 x --steps: equal total compute)")
    p.add_argument("--n", type=int, default=600, help="X_GT test starts per type pair (default 600)")
    p.add_argument("--parallel", type=int, default=2, help="trainings at a time (default 2: one per core)")
    args = p.parse_args(argv)
    work = Path(args.workdir).resolve()
    logs = work / "bench-parametric"
    logs.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "NASHLAB_WORKDIR": str(work), "OMP_NUM_THREADS": "1"}
    env.pop("MLFLOW_TRACKING_URI", None)

    tests = test_sets(work, args.n, env, logs)
    one = parametric(args.preset)
    models = [one] + [per_config(args.preset, pair) for pair in PAIRS]
    longer = args.parametric_steps not in (None, args.steps)
    one_steps = args.parametric_steps if longer else args.steps
    suffix = f"-{one_steps}steps" if longer else ""  # the records of a default run keep their names

    def train_one(model):
        if model == one:
            return train(model, one_steps, env, logs, suffix)
        return train(model, args.steps, env, logs)

    with ThreadPoolExecutor(max_workers=max(1, args.parallel)) as pool:
        trained = dict(zip(models, pool.map(train_one, models)))
    rows = []
    for pair in PAIRS:
        single = trained[per_config(args.preset, pair)]
        tag = "" if args.preset == "pr-fast" else f"{args.preset}-"  # pr-fast's records keep their first names
        m_par = evaluate(trained[one]["run_id"], tests["intersection_types", pair],
                         f"parametric-{tag}{pair}{suffix}", env, logs)
        m_one = evaluate(single["run_id"], tests["intersection", pair], f"per-config-{tag}{pair}", env, logs)
        base = m_one["avoidable_collision_rate"]
        ratio = m_par["avoidable_collision_rate"] / base if base else float("nan")
        rows.append({"pair": pair, "parametric": m_par, "per_config": m_one, "ratio": ratio})
    write_json(logs / f"results-{args.preset}{suffix}.json",
               {"preset": args.preset, "steps": args.steps, "parametric_steps": one_steps, "n": args.n,
                "trained": trained, "rows": rows})

    total = sum(t["train_seconds"] for t in trained.values())
    print("| types | parametric (one model): avoidable [95% Wilson] | value MAE | per-configuration model | "
          "value MAE | parametric / per-config |\n|---|---|---|---|---|---|")
    for r in rows:
        print(f"| ({r['pair'].replace('-', ',')}) | {_cell(r['parametric'])} | {r['parametric']['value_mae']:.2f} | "
              f"{_cell(r['per_config'])} | {r['per_config']['value_mae']:.2f} | {r['ratio']:.2f} |")
    print(f"training wall-clock: parametric {trained[one]['train_seconds']:.0f} s (one training); "
          f"per-configuration {total - trained[one]['train_seconds']:.0f} s (four); {one_steps} parametric steps, "
          f"{args.steps} per-configuration, preset {args.preset}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

