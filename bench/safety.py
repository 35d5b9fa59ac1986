"""Benchmark: issue 3's target end to end -- ground truth, training and closed-loop safety on a wall clock.

    python bench/safety.py --test TEST_DIR [--train TRAIN_DIR | --generate 1000] \
        [--presets intersection/hl-quick,intersection/hl-fast] [--parallel 2] [--set KEY=VALUE ...]

``--generate N`` times ``nashlab generate intersection --types a,a --n N --domain gt --seed 0 --jobs 2``
into a fresh directory (the ground-truth share of the 20-minute budget); ``--train DIR`` reuses a set and
reports no generation time. Each preset is then trained by ``nashlab train`` in its own process with the
preset's ``trainer.cpu_threads`` (one in the shipped presets; ``--set trainer.cpu_threads=2`` with
``--parallel 1`` on an idle machine), ``--parallel`` of them at a time, and evaluated by ``nashlab evaluate``
on ``TEST_DIR`` (600 X_GT trajectories, dt 0.02 s). Printed per preset: training wall time, ground truth +
training (the budget the target counts), value MAE and median, control MAE, and
avoidable collisions with their Wilson interval; the first preset is the baseline and the others' avoidable
rates are printed as a ratio of it. Results go to ``bench/results/safety-*.json``.

The runs use a throw-away work directory (its own MLflow store) unless ``--workdir`` is given.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from cli_steps import CLI, run_step

from evaluation.testset import sanitise_label

RESULTS = Path(__file__).resolve().parent / "results"



def generate(n: int, out: Path, env: dict, logs: Path) -> float:
    seconds, _ = run_step([*CLI, "generate", "intersection", "--types", "a,a", "--n", str(n), "--domain", "gt",
                       "--seed", "0", "--jobs", "2", "--out", str(out), "--no-progress"], env, logs / "generate.log")
    return seconds


def train_and_evaluate(preset: str, overrides: list[str], data: Path, test: Path, env: dict, logs: Path) -> dict:
    stem = sanitise_label(preset)
    cmd = [*CLI, "train", preset, "--data", str(data)] + (["--set", *overrides] if overrides else [])
    train_s, stdout = run_step(cmd, env, logs / f"train-{stem}.log")
    run_id = re.findall(r"^mlflow_run_id=(\S+)$", stdout, flags=re.M)[-1]
    out = logs / f"eval-{stem}"
    run_step([*CLI, "evaluate", "--model", run_id, "--test", str(test), "--threads", "1", "--no-figure",
          "--out", str(out)], env, logs / f"eval-{stem}.log")
    summary = json.loads((out / "summary.json").read_text())
    return {"preset": preset, "overrides": overrides, "run_id": run_id, "train_seconds": train_s,
            "metrics": summary["metrics"]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--train", help="an existing training set (no generation time is counted)")
    src.add_argument("--generate", type=int, help="generate this many Case 1 (a,a) training trajectories first")
    p.add_argument("--test", required=True, help="X_GT test set (nashlab generate ... --seed 1000 --dt 0.02)")
    p.add_argument("--presets", default="intersection/hl-quick,intersection/hl-fast",
                   help="comma-separated; the first is the baseline")
    p.add_argument("--set", nargs="*", default=[], help="overrides for every preset")
    p.add_argument("--parallel", type=int, default=2, help="trainings at a time (default 2: one per core)")
    p.add_argument("--workdir", help="work directory (default: a temporary one)")
    args = p.parse_args(argv)

    work = Path(args.workdir or tempfile.mkdtemp(prefix="nashlab-bench-safety-"))
    logs = work / "bench-logs"
    logs.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "NASHLAB_WORKDIR": str(work), "OMP_NUM_THREADS": "1"}
    env.pop("MLFLOW_TRACKING_URI", None)
    generation_s = 0.0
    data = Path(args.train) if args.train else work / "train"
    if args.generate:
        generation_s = generate(args.generate, data, env, logs)
        print(f"ground truth: {args.generate} trajectories in {generation_s:.0f} s", flush=True)
    presets = [s.strip() for s in args.presets.split(",") if s.strip()]
    with ThreadPoolExecutor(max_workers=max(1, args.parallel)) as pool:
        results = list(pool.map(lambda pr: train_and_evaluate(pr, args.set, data, Path(args.test), env, logs),
                                presets))
    base = results[0]["metrics"].get("avoidable_collision_rate")
    print(f"{'preset':34s} {'train s':>8s} {'GT+train':>9s} {'MAE':>6s} {'median':>7s} {'u MAE':>6s} "
          f"{'avoidable [95% CI]':>26s} {'vs base':>8s}")
    for r in results:
        m = r["metrics"]
        rate = m.get("avoidable_collision_rate")
        ratio = f"{rate / base:.2f}x" if base else "-"
        r["budget_seconds"] = generation_s + r["train_seconds"]
        print(f"{r['preset']:34s} {r['train_seconds']:8.0f} {r['budget_seconds']:9.0f} {m['value_mae']:6.2f} "
              f"{m['value_median_ae']:7.3f} {m['control_mae']:6.3f} "
              f"{100 * rate:7.2f}% [{100 * m['avoidable_collision_rate_lo']:5.2f}, "
              f"{100 * m['avoidable_collision_rate_hi']:5.2f}] {ratio:>8s}")
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"safety-{time.strftime('%Y%m%d-%H%M%S')}.json"
    path.write_text(json.dumps({"generation_seconds": generation_s, "results": results}, indent=2))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

