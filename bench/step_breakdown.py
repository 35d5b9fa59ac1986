"""Where a training step's time goes, per method at its fast preset's batch sizes, against a plain PyTorch loop.

    python bench/step_breakdown.py [--methods sl,ssl,hl-sup,hl-hyb,vh,pr] [--threads 1,2] [--steps 60]
                                   [--warmup 5] [--rounds 2] [--events-every 10] [--no-events] [--mlflow]
                                   [--busy 0] [--against REV]

Each case is a fast preset (``intersection/*-fast``, Case 1 (a,a)) at its own batch sizes; HL twice, its
supervised phase (``hl-sup``) and its hybrid phase (``hl-hyb``: ``method.supervised_steps=0``); the methods
with an HJI term (SSL, HL's hybrid phase, VH) are timed with the full time window, as a wall-clock budget's
step rate is (``sweeps/compare.py``). The supervised methods train on synthetic ground truth of the main job's
shape (1 000 trajectories at dt 0.1, 31 000 points; values do not matter for speed). Measured, per step:

* **plain loop**, the learner's own code without Lightning, each phase timed apart (exclusive time: a phase
  nested in another is charged to itself only): (a) ``sampling`` = the datamodule's ``training_batch`` (ground
  truth rows, collocation points, rollout starts) with its generator; (b) ``forward`` = the MLP's forward
  passes; (c) ``input grads`` = the costate autograd around them (``value_and_gradients`` less the forward);
  (d) ``loss terms`` = the rest of ``loss_terms`` and ``total_loss`` (targets, HJI residual, sums; PR: the
  rollout's integration and the backward Pontryagin targets); (e) ``backward`` = ``loss.backward()``
  (second order through the input gradients); (f) ``optimiser`` = ``zero_grad``, clipping when configured,
  ``step`` and the LR scheduler's ``step`` (the optimiser and schedule of ``configure_optimizers``);
  (g) ``plain`` = the whole plain step;
* (h) **pipeline**: :func:`training.fit.fit` for ``--warmup + --steps`` steps, untracked, logging at the
  preset's ``log_every_steps``, no validation or checkpoint inside; (h) - (g) is Lightning's loop and logging;
* (i) **validation and checkpoint**: a second pipeline run validating and checkpointing every
  ``--events-every`` steps; the cost of one validation (Lightning's validation loop, timed from its hooks) and
  of one checkpoint (the rest of an event step's excess over a plain one), and both amortised per step at the
  preset's cadences. A budget's rescaling (``configs/budget.py``) scales the cadences with the run, so a run of
  any length validates ``max_steps / validate_every_steps`` times: the per-run seconds are printed too;
* with ``--mlflow``, the pipeline once more logged to an MLflow SQLite store (a comparison's cells are): the
  difference is MLflow's share of logging.

Means per step after ``--warmup`` steps (logging every 50 steps is in the mean, not in a median), wall clock
(``time.perf_counter``) and process CPU (``time.process_time``, all threads). Configurations alternate within
each of ``--rounds`` rounds (plain, pipeline, events; the order reversed on odd rounds) so that the machine's
drift lands on all of them; the printed numbers are means over rounds, and the ratio pipeline / plain is of
the same run. ``--busy N`` runs N one-thread training loops (SL's) in other processes meanwhile: the main job's
second worker. ``--against REV`` measures commit ``REV``'s library beside this tree's (this file's code on
either), each measurement a fresh process, the trees alternating, and prints this tree / REV per case.
Results go to ``bench/results/step-breakdown-*.json``.
"""

from __future__ import annotations

import argparse
import json
import logging
import multiprocessing
import os
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from collections import defaultdict
from pathlib import Path

import pytorch_lightning as pl
import torch
from cli_steps import export_commit
from train import RESULTS, StepClock

from configs import load_config
from datamodules import build_datamodule
from datamodules.synthetic import write_synthetic_dataset
from modules.learners import build_learner
from training.fit import Tracking, fit

log = logging.getLogger("bench.step_breakdown")
HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

FULL_WINDOW = "data.time_window={start_step: 0, growth_steps: 1}"
#: case -> (preset, overrides that put its timed steps in the phase measured)
CASES = {
    "sl": ("intersection/sl-fast", []),
    "ssl": ("intersection/ssl-fast", [FULL_WINDOW]),
    "hl-sup": ("intersection/hl-fast", []),
    "hl-hyb": ("intersection/hl-fast", ["method.supervised_steps=0", FULL_WINDOW]),
    "vh": ("intersection/vh-fast", [FULL_WINDOW]),
    "pr": ("intersection/pr-fast", []),
}
PHASES = ("sampling", "forward", "input grads", "loss terms", "backward", "optimiser")
NEVER = 10 ** 9  # a cadence no measured run reaches


class Phases:
    """Exclusive wall and CPU seconds per named phase: time is charged to the innermost open phase."""

    def __init__(self):
        self.wall, self.cpu, self.stack = defaultdict(float), defaultdict(float), ["other"]
        self.marks = (time.perf_counter(), time.process_time())

    def _charge(self):
        now = (time.perf_counter(), time.process_time())
        top = self.stack[-1]
        self.wall[top] += now[0] - self.marks[0]
        self.cpu[top] += now[1] - self.marks[1]
        self.marks = now

    def enter(self, name: str) -> None:
        self._charge()
        self.stack.append(name)

    def exit(self) -> None:
        self._charge()
        self.stack.pop()

    def timed(self, name: str, fn):
        def wrapper(*args, **kwargs):
            self.enter(name)
            try:
                return fn(*args, **kwargs)
            finally:
                self.exit()
        return wrapper

    def reset(self) -> None:
        self.wall.clear()
        self.cpu.clear()
        self.marks = (time.perf_counter(), time.process_time())


def case_config(case: str, data: Path, threads: int, extra: list[str] = ()):
    preset, overrides = CASES[case]
    # every method gets the ground truth, as in a comparison: the unsupervised ones validate on it
    return load_config(preset, [f"data.dataset={data}", f"trainer.cpu_threads={threads}", *overrides, *extra])


def plain_loop(config, steps: int, warmup: int) -> dict:
    """The learner's training step without Lightning, each phase timed; means per step after ``warmup``."""
    torch.set_num_threads(config.trainer.cpu_threads)
    pl.seed_everything(config.trainer.seed, verbose=False)
    game = config.game.build()
    learner, datamodule = build_learner(config, game), build_datamodule(config, game)
    learner.train()
    configured = learner.configure_optimizers()
    optimiser, schedule = configured["optimizer"], configured["lr_scheduler"]["scheduler"]
    clip = config.optimiser.gradient_clip_norm
    cpu = torch.device("cpu")
    generator = datamodule.generator(cpu)
    phases = Phases()
    network = learner.problem.network
    # exclusive timing: the MLP's forward inside value_and_gradients is "forward", the rest "input grads"
    network.mlp.forward = phases.timed("forward", network.mlp.forward)
    network.value_and_gradients = phases.timed("input grads", network.value_and_gradients)
    wall, process = [], []
    for k in range(warmup + steps):
        if k == warmup:
            phases.reset()
        t0, c0 = time.perf_counter(), time.process_time()
        phases.enter("sampling")
        batch = datamodule.training_batch(learner.batch_keys(k), k, generator, cpu, scorer=learner.collocation_scores)
        phases.exit()
        phases.enter("loss terms")
        loss = learner.total_loss(learner.loss_terms(batch, k), k)
        phases.exit()
        phases.enter("optimiser")
        optimiser.zero_grad(set_to_none=True)
        phases.exit()
        phases.enter("backward")
        loss.backward()
        phases.exit()
        phases.enter("optimiser")
        if clip is not None:
            torch.nn.utils.clip_grad_norm_(learner.parameters(), clip)
        optimiser.step()
        schedule.step()
        phases.exit()
        if k >= warmup:
            wall.append(time.perf_counter() - t0)
            process.append(time.process_time() - c0)
    out = {"wall": {p: phases.wall[p] / steps for p in PHASES}, "cpu": {p: phases.cpu[p] / steps for p in PHASES}}
    out["wall"]["plain"], out["cpu"]["plain"] = statistics.fmean(wall), statistics.fmean(process)
    return out


class EventClock(StepClock):
    """:class:`StepClock` plus the wall and CPU span of every validation loop."""

    def __init__(self):
        super().__init__()
        self.validations, self._open = [], None

    def on_validation_start(self, trainer, module):
        self._open = (time.perf_counter(), time.process_time())

    def on_validation_end(self, trainer, module):
        super().on_validation_end(trainer, module)
        self.validations.append((time.perf_counter() - self._open[0], time.process_time() - self._open[1]))


def _intervals(marks: list[float], warmup: int) -> list[float]:
    return [b - a for a, b in zip(marks[warmup - 1:], marks[warmup:])]


def pipeline(config, steps: int, warmup: int, workdir: Path, tracking_uri: str | None = None) -> dict:
    """Seconds per step through fit(), no validation or checkpoint inside the timed steps; ``tracking_uri``:
    logged to that MLflow store, as a comparison's cells are."""
    config = config.model_copy(update={"trainer": config.trainer.model_copy(
        update={"validate_every_steps": NEVER, "checkpoint_every_steps": NEVER})})
    clock = StepClock()
    tracking = None if tracking_uri is None else Tracking(uri=tracking_uri, experiment="step-breakdown")
    fit(config, workdir=workdir, tracking=tracking, progress=False, stop_after_steps=warmup + steps,
        callbacks=[clock], export=False)
    return {"wall": statistics.fmean(_intervals(clock.wall, warmup)),
            "cpu": statistics.fmean(_intervals(clock.cpu, warmup))}


def events(config, every: int, warmup: int, workdir: Path) -> dict:
    """Seconds of one validation and one checkpoint: a run validating and checkpointing every ``every`` steps."""
    config = config.model_copy(update={"trainer": config.trainer.model_copy(
        update={"validate_every_steps": every, "checkpoint_every_steps": every})})
    n_events = 4
    clock = EventClock()
    fit(config, workdir=workdir, tracking=None, progress=False, stop_after_steps=every * (n_events + 1),
        callbacks=[clock], export=False)
    out = {}
    for kind, marks in (("wall", clock.wall), ("cpu", clock.cpu)):
        # interval i runs from the end of step i to the end of step i + 1: the events of step i + 1 (0-based
        # index i) where (i + 1) % every == 0 land in it
        steps = [(i, b - a) for i, (a, b) in enumerate(zip(marks, marks[1:]), start=1) if i >= warmup]
        event = [(i, d) for i, d in steps if i % every == 0]
        quiet = [d for i, d in steps if i % every != 0]
        # the k-th validation (from 1) ran in the interval of step k * every
        validation = statistics.fmean(clock.validations[i // every - 1][0 if kind == "wall" else 1] for i, _ in event)
        event = [d for _, d in event]
        extra = statistics.fmean(event) - statistics.fmean(quiet)
        out[kind] = {"validation": validation, "checkpoint": max(extra - validation, 0.0)}
    return out


def _busy_loop(data: str, stop) -> None:
    """One worker's load: SL's plain step at one thread until ``stop`` is set."""
    logging.disable(logging.WARNING)
    config = case_config("sl", Path(data), 1)
    while not stop.is_set():
        plain_loop(config, 50, 0)


def measure(case: str, threads: int, data: Path, args, reverse: bool) -> dict:
    """The plain loop, the pipeline and (unless ``--no-events``) the events run of one case, in turn."""
    config = case_config(case, data, threads)
    modes = ["plain", "pipeline", *([] if args.no_events else ["events"]), *(["tracked"] if args.mlflow else [])]
    out = {}
    for mode in modes[::-1] if reverse else modes:
        with tempfile.TemporaryDirectory() as work:
            if mode == "plain":
                out[mode] = plain_loop(config, args.steps, args.warmup)
            elif mode == "pipeline":
                out[mode] = pipeline(config, args.steps, args.warmup, Path(work))
            elif mode == "tracked":
                out[mode] = pipeline(config, args.steps, args.warmup, Path(work), f"sqlite:///{data.parent}/mlflow.db")
            else:
                out[mode] = events(config, args.events_every, args.warmup, Path(work))
    return out


def measure_in(tree: Path, case: str, threads: int, data: Path, args, reverse: bool) -> dict:
    """:func:`measure` in a fresh process on the library of ``tree`` (this file's code, ``tree``'s modules)."""
    command = [sys.executable, __file__, "--worker", case, "--threads", str(threads), "--data", str(data),
               "--steps", str(args.steps), "--warmup", str(args.warmup), "--events-every", str(args.events_every),
               *(["--no-events"] if args.no_events else []), *(["--mlflow"] if args.mlflow else []),
               *(["--reverse"] if reverse else [])]
    env = {**os.environ, "PYTHONPATH": f"{tree}{os.pathsep}{HERE}"}
    out = subprocess.run(command, env=env, check=True, capture_output=True, text=True, cwd=tree).stdout
    return json.loads(out.splitlines()[-1])


def mean_of(rows: list):
    """Mean over rounds of nested {name: seconds} dicts."""
    if isinstance(rows[0], dict):
        return {k: mean_of([r[k] for r in rows]) for k in rows[0]}
    return statistics.fmean(rows)


def report(results: dict, tree: str) -> None:
    for threads in results["threads"]:
        rows = [(case, row, row[tree][str(threads)]) for case, row in results["cases"].items()
                if str(threads) in row.get(tree, {})]
        print(f"\n{tree}, {threads} thread(s), plain loop: wall ms/step (share of the plain step)")
        print(f"{'case':8s}" + "".join(f"{p:>14s}" for p in (*PHASES, "plain")))
        for case, _, r in rows:
            plain = r["plain"]["wall"]
            print(f"{case:8s}" + "".join(f"{plain[p] * 1e3:7.2f} ({plain[p] / plain['plain']:4.0%})" for p in PHASES)
                  + f"{plain['plain'] * 1e3:14.2f}")
        print(f"{tree}, {threads} thread(s), totals: wall ms/step [CPU ms/step]; Lightning = pipeline - plain")
        heads = ["plain", "pipeline", "pipeline/plain", "Lightning"]
        if any("events" in r for _, _, r in rows):
            heads += ["validation", "checkpoint", "val+ckpt/step", "val+ckpt/run"]
        if any("tracked" in r for _, _, r in rows):
            heads.append("MLflow")
        print(f"{'case':8s}" + "".join(f"{h:>16s}" for h in heads))
        for case, row, r in rows:
            plain, pipe, cad = r["plain"], r["pipeline"], row["cadence"]
            cells = [f"{plain['wall']['plain'] * 1e3:.2f} [{plain['cpu']['plain'] * 1e3:.2f}]",
                     f"{pipe['wall'] * 1e3:.2f} [{pipe['cpu'] * 1e3:.2f}]",
                     f"{pipe['wall'] / plain['wall']['plain']:.3f} [{pipe['cpu'] / plain['cpu']['plain']:.3f}]",
                     f"{(pipe['wall'] - plain['wall']['plain']) * 1e3:.2f} ms"]
            if "events" in r:
                val, ckpt = r["events"]["wall"]["validation"], r["events"]["wall"]["checkpoint"]
                amortised = val / cad["validate_every_steps"] + ckpt / cad["checkpoint_every_steps"]
                per_run = val * cad["validations"] + ckpt * cad["checkpoints"]
                cells += [f"{val * 1e3:.1f} ms", f"{ckpt * 1e3:.1f} ms", f"{amortised * 1e3:.3f} ms",
                          f"{per_run:.2f} s"]
            if "tracked" in r:
                cells.append(f"{(r['tracked']['wall'] - pipe['wall']) * 1e3:+.2f} ms")
            print(f"{case:8s}" + "".join(f"{c:>16s}" for c in cells))


def report_against(results: dict, new: str, old: str) -> None:
    print(f"\n{new} / {old}, wall (CPU) per step, means over rounds")
    print(f"{'case':8s}{'threads':>8s}" + "".join(f"{h:>16s}" for h in ("plain", "pipeline", "optimiser", "Lightning")))
    for case, row in results["cases"].items():
        for t in results["threads"]:
            a, b = row[new][str(t)], row[old][str(t)]
            cells = [f"{a['plain'][k]['plain'] / b['plain'][k]['plain']:.3f}" for k in ("wall", "cpu")]
            cells = [f"{cells[0]} ({cells[1]})",
                     f"{a['pipeline']['wall'] / b['pipeline']['wall']:.3f} "
                     f"({a['pipeline']['cpu'] / b['pipeline']['cpu']:.3f})",
                     f"{a['plain']['wall']['optimiser'] / b['plain']['wall']['optimiser']:.3f}",
                     f"{(a['pipeline']['wall'] - a['plain']['wall']['plain']) * 1e3:.2f} vs "
                     f"{(b['pipeline']['wall'] - b['plain']['wall']['plain']) * 1e3:.2f} ms"]
            print(f"{case:8s}{t:8d}" + "".join(f"{c:>16s}" for c in cells))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default=",".join(CASES), help=f"cases, from {','.join(CASES)}")
    parser.add_argument("--threads", default="1,2", help="torch threads, comma-separated")
    parser.add_argument("--steps", type=int, default=60, help="timed steps per measurement")
    parser.add_argument("--warmup", type=int, default=5, help="steps before the timed ones")
    parser.add_argument("--rounds", type=int, default=2, help="alternating rounds")
    parser.add_argument("--events-every", type=int, default=10, help="steps between validations in the events run")
    parser.add_argument("--no-events", action="store_true", help="skip the validation and checkpoint runs")
    parser.add_argument("--mlflow", action="store_true", help="also the pipeline logged to an MLflow SQLite store")
    parser.add_argument("--busy", type=int, default=0, help="one-thread SL training loops in other processes")
    parser.add_argument("--against", metavar="REV", help="also measure commit REV's library, alternating (fresh "
                                                         "processes for both trees)")
    parser.add_argument("--worker", metavar="CASE", help=argparse.SUPPRESS)
    parser.add_argument("--data", help=argparse.SUPPRESS)
    parser.add_argument("--reverse", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    warnings.filterwarnings("ignore", message=".*LeafSpec.*")  # Lightning's own, once per fit
    for noisy in ("pytorch_lightning", "lightning", "lightning.pytorch", "training.fit"):
        logging.getLogger(noisy).setLevel(logging.WARNING)
    if args.worker:
        print(json.dumps(measure(args.worker, int(args.threads), Path(args.data), args, args.reverse)))
        return 0
    cases = args.methods.split(",")
    unknown = sorted(set(cases) - set(CASES))
    if unknown:
        parser.error(f"--methods: unknown {', '.join(unknown)}; choose from {', '.join(CASES)}")
    threads = [int(t) for t in args.threads.split(",")]
    results = {"threads": threads, "steps": args.steps, "warmup": args.warmup, "rounds": args.rounds,
               "busy": args.busy, "against": args.against, "torch": torch.__version__, "cases": {}}
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "synthetic-1000"
        write_synthetic_dataset(data, load_config("intersection/hl-fast").game.build(), 1000)
        trees = {"this tree": ROOT}
        if args.against:
            trees[args.against] = Path(tmp) / "against"
            trees[args.against].mkdir()
            export_commit(ROOT, args.against, trees[args.against])
        context = multiprocessing.get_context("spawn")  # no fork of a process whose OpenMP pool has started
        stop = context.Event()
        busy = [context.Process(target=_busy_loop, args=(str(data), stop), daemon=True) for _ in range(args.busy)]
        for process in busy:
            process.start()
        raw: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(lambda: defaultdict(list))))
        try:
            for round_ in range(args.rounds):
                for case in cases:
                    for t in threads:
                        order = list(trees.items())
                        for name, tree in order if round_ % 2 == 0 else order[::-1]:
                            reverse = round_ % 2 == 1
                            value = (measure_in(tree, case, t, data, args, reverse) if args.against
                                     else measure(case, t, data, args, reverse))
                            for mode, seconds in value.items():
                                raw[name][case][str(t)][mode].append(seconds)
                        log.info("round %d: %s at %d thread(s) done", round_ + 1, case, t)
        finally:
            stop.set()
            for process in busy:
                process.join(timeout=60)
    for case in cases:
        trainer = load_config(CASES[case][0]).trainer
        row = {"preset": CASES[case][0], "overrides": CASES[case][1],
               "cadence": {"validate_every_steps": trainer.validate_every_steps,
                           "checkpoint_every_steps": trainer.checkpoint_every_steps,
                           "log_every_steps": trainer.log_every_steps,
                           "validations": trainer.max_steps // trainer.validate_every_steps,
                           "checkpoints": trainer.max_steps // trainer.checkpoint_every_steps}}
        for name in trees:
            row[name] = {t: {**{mode: mean_of(values) for mode, values in modes.items()}, "rounds": dict(modes)}
                         for t, modes in raw[name][case].items()}
        results["cases"][case] = row
    for name in trees:
        report(results, name)
    print("\nvalidation, checkpoint: one of each (Lightning's validation loop; a checkpoint with last.ckpt); "
          "val+ckpt/step: both per step at the preset's cadences; val+ckpt/run: their seconds over a whole run of "
          "any length (a budget rescales the cadences with the run)")
    if args.against:
        report_against(results, "this tree", args.against)
    RESULTS.mkdir(exist_ok=True)
    out = RESULTS / f"step-breakdown-{time.strftime('%Y%m%d-%H%M%S')}.json"
    out.write_text(json.dumps(results, indent=2))
    print(f"\nresults: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
