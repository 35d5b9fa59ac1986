"""Training benchmarks: per-iteration cost at the reference's point counts, and time to quality.

    python bench/train.py speed [--steps 5] [--threads 2]
    python bench/train.py quality --data TRAIN_DIR --test TEST_DIR [--minutes 5] \
        [--presets intersection/hl-quick,intersection/hl-reference]

``speed``: Case 1 (a,a) at the reference's sizes (docs/reference-protocol.md#data-sets and #timings): SL on 1 000
trajectories (31 000 points, 62 k network rows), HL's phase 2 (the same plus 30 000 collocation points: 122 k
rows) and SSL (61 000 collocation points: 122 k rows). Each is timed twice in the same process: through
``nashlab train``'s pipeline (Lightning Trainer, step-driven datamodule, logging) and as a plain full-batch loop
(the same learner's loss terms and Adam on a batch built once, nothing else); the ratio is the pipeline's overhead.
Ground truth is synthetic (the right format and size; values do not matter for speed). Wall-clock and
process CPU seconds per iteration are both printed: on a shared machine only the latter is stable.

``quality``: trains each preset for ``--minutes`` of wall clock with ``TEST_DIR`` as the validation set,
validating every ``--every`` seconds-ish (in steps, estimated from the first steps), and prints value MAE and
median absolute error against elapsed time: the time-to-quality curve. Results go to
``bench/results/train-*.json``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import statistics
import sys
import tempfile
import time
from datetime import timedelta
from pathlib import Path

import pytorch_lightning as pl
import torch

from configs import load_config
from datamodules import build_datamodule
from datamodules.synthetic import write_synthetic_dataset
from modules.learners import build_learner
from training.fit import fit

log = logging.getLogger("bench.train")
RESULTS = Path(__file__).resolve().parent / "results"


class StepClock(pl.Callback):
    """Wall and process time at the end of every training step, and the validation metrics with their time."""

    def __init__(self):
        self.wall, self.cpu, self.curve, self.start = [], [], [], None

    def on_train_start(self, trainer, module):
        self.start = time.perf_counter()

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx):
        self.wall.append(time.perf_counter())
        self.cpu.append(time.process_time())

    def on_validation_end(self, trainer, module):
        metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("val/")}
        if metrics:
            self.curve.append({"seconds": time.perf_counter() - self.start, "step": trainer.global_step, **metrics})

    def per_step(self, skip: int = 1) -> tuple[float, float]:
        """Median wall and CPU seconds per step after ``skip`` warm-up steps."""
        wall = [b - a for a, b in zip(self.wall[skip:], self.wall[skip + 1:])]
        cpu = [b - a for a, b in zip(self.cpu[skip:], self.cpu[skip + 1:])]
        return statistics.median(wall), statistics.median(cpu)


def plain_loop(config, step: int, steps: int) -> tuple[float, float]:
    """The same learner's loss and Adam on one batch built up front, in a bare Python loop."""
    learner, datamodule = build_learner(config), build_datamodule(config)
    cpu = torch.device("cpu")
    batch = datamodule.training_batch(learner.batch_keys(step), step, datamodule.generator(cpu), cpu)
    optimiser = torch.optim.Adam(learner.parameters(), lr=config.optimiser.learning_rate.value_at(step))
    wall, process = [], []
    for _ in range(steps + 1):
        wall.append(time.perf_counter())
        process.append(time.process_time())
        terms = learner.loss_terms(batch, step)
        loss = learner.total_loss(terms, step)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    wall.append(time.perf_counter())
    process.append(time.process_time())
    return (statistics.median(b - a for a, b in zip(wall[1:], wall[2:])),
            statistics.median(b - a for a, b in zip(process[1:], process[2:])))


def speed(args) -> dict:
    torch.set_num_threads(args.threads)
    results = {"threads": args.threads, "cases": []}
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "synthetic-1000"
        config = load_config("intersection/hl-reference")
        write_synthetic_dataset(data, config.game.build(), 1000)
        cases = [
            ("SL, 1 000 trajectories (62 k rows)", "intersection/sl-reference", 0, []),
            ("HL phase 2 (62 k + 60 k rows)", "intersection/hl-reference", 150_000,
             ["method.supervised_steps=0", "data.time_window={start_step: 0, growth_steps: 1}"]),
            ("SSL, 61 000 points (122 k rows)", "intersection/ssl-reference", 280_000,
             ["data.time_window={start_step: 0, growth_steps: 1}"]),
        ]
        for name, preset, plain_step, extra in cases:
            config = load_config(preset, [f"data.dataset={data}", "data.validation_share=0",
                                          "data.validation_collocation_points=0", "trainer.validate_every_steps=100000",
                                          "trainer.checkpoint_every_steps=100000", *extra])
            clock = StepClock()
            fit(config, workdir=Path(tmp) / "work", tracking=None, progress=False, stop_after_steps=args.steps + 2,
                  callbacks=[clock])
            pipeline = clock.per_step()
            plain = plain_loop(config, plain_step, args.steps)
            row = {"case": name, "pipeline_wall_s": pipeline[0], "pipeline_cpu_s": pipeline[1],
                   "plain_wall_s": plain[0], "plain_cpu_s": plain[1]}
            results["cases"].append(row)
            log.info("%-36s pipeline %.3f s/it (cpu %.3f), plain loop %.3f s/it (cpu %.3f): ratio %.2f (cpu %.2f); "
                     "%.2f it/s", name, pipeline[0], pipeline[1], plain[0], plain[1], pipeline[0] / plain[0],
                     pipeline[1] / plain[1], 1 / pipeline[0])
    return results


def quality(args) -> dict:
    torch.set_num_threads(args.threads)
    results = {"minutes": args.minutes, "threads": args.threads, "runs": []}
    with tempfile.TemporaryDirectory() as tmp:
        for preset in args.presets.split(","):
            overrides = [f"data.dataset={args.data}", f"data.validation_dataset={args.test}",
                         f"trainer.validate_every_steps={args.validate_every}", *args.set]
            config = load_config(preset, overrides)
            clock = StepClock()
            result = fit(config, workdir=Path(tmp) / "work", tracking=None, progress=False,
                           max_time=timedelta(minutes=args.minutes), callbacks=[clock])
            curve = clock.curve + [{"seconds": time.perf_counter() - clock.start, "step": result.steps,
                                    **result.metrics}]
            results["runs"].append({"preset": preset, "overrides": overrides, "curve": curve})
            for point in curve:
                log.info("%-28s %7.1f s  step %7d  value MAE %8.3f  median %7.3f  costate MAE %8.3f", preset,
                         point["seconds"], point["step"], point["val/value_mae"], point["val/value_median_abs_error"],
                         point["val/costate_mae"])
    return results


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="bench", required=True)
    fast = sub.add_parser("speed", help="seconds per iteration at the reference's point counts")
    fast.add_argument("--steps", type=int, default=5)
    fast.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    curve = sub.add_parser("quality", help="value error against wall-clock time")
    curve.add_argument("--data", required=True, help="training ground truth (nashlab generate, dt 0.1)")
    curve.add_argument("--test", required=True, help="test ground truth (X_GT, dt 0.02)")
    curve.add_argument("--presets", default="intersection/hl-quick,intersection/hl-reference")
    curve.add_argument("--minutes", type=float, default=5.0)
    curve.add_argument("--validate-every", type=int, default=500, help="steps between validations")
    curve.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    curve.add_argument("--set", nargs="*", default=[], help="extra overrides for every preset")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    for noisy in ("pytorch_lightning", "lightning", "lightning.pytorch"):
        logging.getLogger(noisy).setLevel(logging.WARNING)
    results = speed(args) if args.bench == "speed" else quality(args)
    RESULTS.mkdir(exist_ok=True)
    out = RESULTS / f"train-{args.bench}-{time.strftime('%Y%m%d-%H%M%S')}.json"
    out.write_text(json.dumps(results, indent=2))
    log.info("results: %s", out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
