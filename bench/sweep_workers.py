"""Sweep throughput: two local workers against one, and what a trial costs beyond its training.

    python bench/sweep_workers.py [--trials 8] [--steps 600] [--workdir DIR]

Runs the same small sweep (the shipped ``table2-boundary-norm`` spec at test size: a few ground-truth
starts, ``--steps`` steps a trial) twice in fresh stores, with ``--workers 1`` and then ``--workers 2``
(one torch thread each), and prints

* the wall-clock of each and the speed-up ratio (issue target: >= 1.8 on a 2-core machine);
* the per-trial overhead: an Optuna trial's duration minus its MLflow training run's duration (process
  start-up is per worker, so it is reported apart), and that overhead as a share of a 2-minute trial
  (issue target: < 5%).

The ground truth is generated once, before either timed run, and shared. Both runs are measured in the same
invocation, so the ratio holds on a busy machine; the absolute seconds do not.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _spec(trials: int, steps: int):
    from configs.sweep_spec import parse_spec
    from tests.sweeps.conftest import shrink

    raw = shrink("table2-boundary-norm", trials=2, steps=steps).model_dump(mode="json")
    raw["search_space"]["trainer.seed"]["values"] = list(range(max(3, trials)))
    raw["trials"] = trials
    raw["name"] = "bench-sweeps"
    return parse_spec(raw)


def _run(spec, workdir: Path, data: Path, workers: int) -> tuple[float, float, list[float]]:
    """Wall seconds of the whole command, seconds from the first trial's start to the last one's end (the
    trials' throughput, without the launcher's one-off set-up and summary), and each trial's overhead (its
    duration minus its training run's)."""
    import optuna
    from mlflow.tracking import MlflowClient

    from configs.workdir import default_tracking_uri
    from sweeps.runner import Stores, launch
    from sweeps.study import default_storage, open_storage

    shutil.copytree(data, workdir / "data")
    stores = Stores(workdir, default_storage(workdir), default_tracking_uri(workdir))
    t0 = time.perf_counter()
    launch(spec, stores, workers=workers, threads=1, poll_seconds=2)
    wall = time.perf_counter() - t0
    client = MlflowClient(tracking_uri=stores.tracking_uri)
    overheads = []
    trials = optuna.load_study(study_name=spec.name, storage=open_storage(stores.storage_url)).get_trials()
    done = [t for t in trials if t.datetime_complete]
    span = (max(t.datetime_complete for t in done) - min(t.datetime_start for t in done)).total_seconds()
    for trial in trials:
        run_id = trial.user_attrs.get("mlflow_run_id")
        if trial.state.name != "COMPLETE" or not run_id:
            continue
        run = client.get_run(run_id).info
        trial_s = (trial.datetime_complete - trial.datetime_start).total_seconds()
        overheads.append(trial_s - (run.end_time - run.start_time) / 1000)
    return wall, span, overheads


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=8)
    parser.add_argument("--steps", type=int, default=600, help="training steps per trial (default 600)")
    parser.add_argument("--workdir", help="keep the stores here (default: a temporary directory)")
    parser.add_argument("--json", help="write the numbers to this file")
    args = parser.parse_args(argv)
    spec = _spec(args.trials, args.steps)
    root = Path(args.workdir or tempfile.mkdtemp(prefix="nashlab-bench-sweeps-"))
    root.mkdir(parents=True, exist_ok=True)
    from sweeps.runner import prepare_datasets

    warm = root / "warm"
    prepare_datasets(spec, warm, jobs=2)  # ground truth once, outside the timed runs
    one, span_one, overhead_one = _run(spec, root / "one", warm / "data", workers=1)
    two, span_two, overhead_two = _run(spec, root / "two", warm / "data", workers=2)
    overheads = overhead_one + overhead_two
    median = statistics.median(overheads) if overheads else float("nan")
    result = {"trials": args.trials, "steps": args.steps, "one_worker_s": round(one, 1),
              "two_workers_s": round(two, 1), "speedup": round(one / two, 2), "trials_span_one_s": round(span_one, 1),
              "trials_span_two_s": round(span_two, 1), "trials_speedup": round(span_one / span_two, 2),
              "overhead_per_trial_s": round(median, 2), "overhead_share_of_2min": round(median / 120, 4)}
    print(f"{args.trials} trials x {args.steps} steps: 1 worker {one:.1f} s, 2 workers {two:.1f} s -> speed-up "
          f"{one / two:.2f}x (target >= 1.8)")
    print(f"trials alone (first start to last end): 1 worker {span_one:.1f} s, 2 workers {span_two:.1f} s -> "
          f"{span_one / span_two:.2f}x")
    print(f"per-trial overhead beyond training: median {median:.2f} s over {len(overheads)} trials = "
          f"{100 * median / 120:.1f}% of a 2-minute trial (target < 5%)")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
