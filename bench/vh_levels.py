"""Benchmark: value hardening along its gamma staircase -- when does collision-awareness appear, when is it lost?

    python bench/vh_levels.py --workdir DIR [--preset intersection/vh-fast] [--steps N] [--every 5]
        [--set KEY=VALUE ...] [--label NAME] [--n 600]

Trains the VH preset once with ``nashlab train PRESET [--steps N]`` (the schedule rescaled, never cut), keeping
a checkpoint at the end of every ``--every``-th gamma level (``trainer.keep_checkpoints``, the checkpoint
cadence set to that many levels before the rescale, so it stays on level ends after it), then evaluates every
kept checkpoint and the final model with ``nashlab evaluate`` on an X_GT test set of Case 1 (a,a) (``--n``
starts of seed 1000, dt 0.02 s; the game's gamma in evaluation is always the hard collision test). Printed: per
level its gamma, step, avoidable collisions with the Wilson interval, all collisions and the value MAE against
the ground truth (of the gamma = 5 game, so the early levels' MAE also measures how far their softer game is).

``--set`` edits the preset before the rescale (e.g. ``optimiser.learning_rate=2.0e-5`` for the reference's
constant rate, ``data.collocation_points=8192``); ``--label`` names the run's records (default from the other
arguments). Resumable: rerun the same command. The test set resumes like ``nashlab generate``; a finished
training and each evaluation are recorded in ``DIR/bench-vh-levels/LABEL/*.json`` (written to a ``.partial``
file and renamed) and never redone; a killed training starts again. Results:
``DIR/bench-vh-levels/LABEL/results.json`` and a Markdown table on stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from pathlib import Path

from cli_steps import CLI, run_step, write_json


def level_geometry(preset: str, sets: list[str], steps: int | None, every: int) -> tuple[list[str], dict]:
    """The ``--set`` overrides that keep a checkpoint every ``every`` levels, and the staircase after the
    rescale: ``{"levels": [gamma, ...], "steps_per_level": int, "max_steps": int, "every_steps": int}``."""
    from configs.budget import scale_to_steps
    from configs.loader import load_config

    base = load_config(preset, sets)
    if base.method.name != "value_hardening":
        raise SystemExit(f"bench/vh_levels: {preset} is a {base.method.name} preset; give a value_hardening one")
    stair = base.method.hardening_gamma
    if getattr(stair, "steps_per_value", None) is None or stair.start_step != 0:
        raise SystemExit("bench/vh_levels: method.hardening_gamma must be a staircase with steps_per_value and "
                         "start_step 0 (checkpoints are placed on its level ends)")
    extra = [*sets, "trainer.keep_checkpoints=true", f"trainer.checkpoint_every_steps={every * stair.steps_per_value}"]
    config = load_config(preset, extra)
    if steps is not None:
        config = scale_to_steps(config, steps)
    stair, every_steps = config.method.hardening_gamma, config.trainer.checkpoint_every_steps
    if stair.steps_per_value is None or every_steps % stair.steps_per_value:
        raise SystemExit(f"bench/vh_levels: --steps {steps} does not keep whole levels ({stair}); pick a multiple of "
                         f"{len(stair.levels())} levels x {every} that the preset's schedule divides")
    return extra, {"levels": stair.levels(), "steps_per_level": stair.steps_per_value,
                   "max_steps": config.trainer.max_steps, "every_steps": every_steps}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--workdir", required=True, help="work directory (its own MLflow store); rerun to resume")
    p.add_argument("--preset", default="intersection/vh-fast", help="a value_hardening preset (default vh-fast)")
    p.add_argument("--steps", type=int, help="rescale the preset's whole schedule to N steps (default: as is)")
    p.add_argument("--every", type=int, default=5, help="keep the checkpoint of every K-th gamma level (default 5)")
    p.add_argument("--set", dest="sets", action="extend", nargs="+", default=[], metavar="KEY=VALUE",
                   help="preset overrides, applied before the rescale")
    p.add_argument("--label", help="name of this run's records (default: from preset, steps and overrides)")
    p.add_argument("--n", type=int, default=600, help="X_GT test starts (default 600)")
    args = p.parse_args(argv)
    if args.every < 1:
        raise SystemExit("bench/vh_levels: --every must be a positive number of levels, e.g. --every 5")
    work = Path(args.workdir).resolve()
    label = args.label or re.sub(r"[^A-Za-z0-9.=_-]+", "_", "_".join(
        [args.preset.split("/")[-1], f"s{args.steps or 'preset'}", *args.sets]))
    logs = work / "bench-vh-levels" / label
    logs.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "NASHLAB_WORKDIR": str(work), "OMP_NUM_THREADS": "1"}
    env.pop("MLFLOW_TRACKING_URI", None)

    extra, geometry = level_geometry(args.preset, args.sets, args.steps, args.every)
    test = work / "data" / f"test-intersection-a-a-n{args.n}"
    if not (test / "manifest.json").exists():
        run_step([*CLI, "generate", "intersection", "--types", "a,a", "--domain", "gt", "--n", str(args.n), "--seed",
                  "1000", "--dt", "0.02", "--jobs", "1", "--out", str(test), "--no-progress"], env,
                 work / "bench-vh-levels" / "generate.log")

    record = logs / "train.json"
    if record.exists():
        trained = json.loads(record.read_text())
    else:
        cmd = [*CLI, "train", args.preset, "--set", *extra] + (["--steps", str(args.steps)] if args.steps else [])
        seconds, stdout = run_step(cmd, env, logs / "train.log")
        trained = {"preset": args.preset, "sets": args.sets, "steps": geometry["max_steps"], "train_seconds": seconds,
                   "run_id": re.findall(r"^mlflow_run_id=(\S+)$", stdout, flags=re.M)[-1]}
        write_json(record, trained)

    directory = work / "checkpoints" / trained["run_id"]
    kept = {int(m.group(1)): path for path in directory.glob("step-*.ckpt")
            if (m := re.fullmatch(r"step-(\d+)\.ckpt", path.name))}
    kept[geometry["max_steps"]] = directory / "final.ckpt"
    rows = []
    for step in sorted(kept):
        level = min(step // geometry["steps_per_level"], len(geometry["levels"])) - 1  # 0-based, last in force
        out_json = logs / f"eval-step-{step}.json"
        if out_json.exists():
            metrics = json.loads(out_json.read_text())
        else:
            out = logs / f"eval-step-{step}"
            run_step([*CLI, "evaluate", "--model", str(kept[step]), "--test", str(test), "--threads", "1",
                      "--no-figure", "--no-log", "--force", "--out", str(out)], env, logs / f"eval-step-{step}.log")
            metrics = json.loads((out / "summary.json").read_text())["metrics"]
            write_json(out_json, metrics)
        rows.append({"step": step, "level": level + 1, "gamma": geometry["levels"][level], "metrics": metrics})
    write_json(logs / "results.json", {"label": label, "geometry": geometry, "trained": trained, "rows": rows})

    print(f"VH along its staircase: {label}; {geometry['max_steps']} steps, {len(geometry['levels'])} levels of "
          f"{geometry['steps_per_level']} steps; training {trained['train_seconds']:.0f} s; {args.n} X_GT starts")
    print("| level | gamma | step | avoidable [95% Wilson] | all collisions | value MAE |\n|---|---|---|---|---|---|")
    for r in rows:
        m = r["metrics"]
        print(f"| {r['level']} | {r['gamma']:.3f} | {r['step']} | {100 * m['avoidable_collision_rate']:.2f}% "
              f"[{100 * m['avoidable_collision_rate_lo']:.2f}, {100 * m['avoidable_collision_rate_hi']:.2f}] | "
              f"{100 * m['collision_rate']:.2f}% | {m['value_mae']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
