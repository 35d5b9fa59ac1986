"""Cost of ``trainer.reproducible`` in step speed: the same training with the option on and off, alternating.

Each measurement is one fresh process (the option pins what a process chooses once: torch's CPU kernel level
and MKL's code path), training ``PRESET`` untracked through :func:`training.fit.fit` for ``--steps`` steps after
``--warmup`` steps; its median process CPU and wall seconds per step are read from a callback. Modes run in
turn, ``--rounds`` times, so that the machine's drift lands on all of them; printed per preset: each mode's mean
CPU and wall seconds per step and its ratio to ``off`` measured in the same run. ``--decompose`` adds the two
pins alone, option off: ``ATEN_CPU_CAPABILITY=default`` (torch's baseline kernels) and ``MKL_CBWR=COMPATIBLE``
(MKL's compatible path). The supervised presets train on synthetic ground truth (the right format and size;
values do not matter for speed). Each preset keeps its own thread count (the fast presets: one thread).

    python bench/reproducible.py [--presets intersection/ssl-fast,intersection/hl-fast] [--steps 100]
                                 [--rounds 2] [--decompose]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: mode -> (overrides, environment) of the measured process
MODES = {"off": ([], {}), "on": (["trainer.reproducible=true"], {})}
PARTS = {"aten-default": ([], {"ATEN_CPU_CAPABILITY": "default"}), "mkl-compatible": ([], {"MKL_CBWR": "COMPATIBLE"})}


def _worker(preset: str, data: str, steps: int, warmup: int, overrides: list[str]) -> dict:
    import logging

    import pytorch_lightning as pl
    import torch

    from configs import load_config
    from configs.experiment import uses_supervised
    from training.fit import fit

    logging.disable(logging.WARNING)
    config = load_config(preset)
    extra = [f"data.dataset={data}"] if uses_supervised(config.method) else []
    config = load_config(preset, [*extra, "data.validation_share=0", "data.validation_collocation_points=0",
                                  "trainer.validate_every_steps=100000", "trainer.checkpoint_every_steps=100000",
                                  *overrides])

    class Clock(pl.Callback):
        wall, cpu, threads = [], [], None

        def on_train_start(self, trainer, module):
            self.threads = torch.get_num_threads()

        def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx):
            self.wall.append(time.perf_counter())
            self.cpu.append(time.process_time())

    clock = Clock()
    with tempfile.TemporaryDirectory() as work:
        result = fit(config, work, tracking=None, progress=False, stop_after_steps=warmup + steps, callbacks=[clock],
                     export=False)
    per_step = {kind: statistics.median(b - a for a, b in zip(marks[warmup:], marks[warmup + 1:]))
                for kind, marks in (("wall", clock.wall), ("cpu", clock.cpu))}
    return {**per_step, "steps": result.steps, "cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "threads": clock.threads}


def _measure(preset: str, data: str, mode: tuple[list[str], dict], steps: int, warmup: int) -> dict:
    overrides, env = mode
    command = [sys.executable, __file__, "--worker", preset, "--data", data, "--steps", str(steps), "--warmup",
               str(warmup), "--set", *overrides]
    out = subprocess.run(command, env={**os.environ, "PYTHONPATH": str(ROOT), **env}, check=True, capture_output=True,
                         text=True, cwd=ROOT).stdout
    return json.loads(out.splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="intersection/ssl-fast,intersection/hl-fast")
    ap.add_argument("--steps", type=int, default=100, help="timed steps per measurement")
    ap.add_argument("--warmup", type=int, default=5, help="steps before the timed ones")
    ap.add_argument("--rounds", type=int, default=2, help="alternating rounds of every mode")
    ap.add_argument("--decompose", action="store_true", help="also time each pin alone (option off)")
    ap.add_argument("--worker", metavar="PRESET", help=argparse.SUPPRESS)
    ap.add_argument("--data", help=argparse.SUPPRESS)
    ap.add_argument("--set", nargs="*", default=[], help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(_worker(args.worker, args.data, args.steps, args.warmup, args.set)))
        return
    sys.path.insert(0, str(ROOT))
    from configs import load_config
    from datamodules.synthetic import write_synthetic_dataset

    modes = {**MODES, **(PARTS if args.decompose else {})}
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "synthetic-1000"
        write_synthetic_dataset(data, load_config("intersection/hl-fast").game.build(), 1000)
        for preset in args.presets.split(","):
            times: dict[str, list[dict]] = {name: [] for name in modes}
            for _ in range(args.rounds):
                for name, mode in modes.items():
                    times[name].append(_measure(preset, str(data), mode, args.steps, args.warmup))
            base = {kind: statistics.mean(t[kind] for t in times["off"]) for kind in ("cpu", "wall")}
            for name, rows in times.items():
                cpu, wall = (statistics.mean(t[kind] for t in rows) for kind in ("cpu", "wall"))
                print(f"{preset:26s} {name:15s} {cpu * 1e3:7.2f} CPU ms/step ({cpu / base['cpu']:.3f} of off), "
                      f"{wall * 1e3:7.2f} wall ms/step ({wall / base['wall']:.3f}); kernels "
                      f"{rows[0]['cpu_capability']}, {rows[0]['threads']} thread(s), {args.steps} steps x "
                      f"{len(rows)} rounds", flush=True)


if __name__ == "__main__":
    main()
