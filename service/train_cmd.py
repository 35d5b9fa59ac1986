"""``nashlab train PRESET [--types T1,T2] [--set key=value ...] [--steps N] [--max-time 1h30m] [--threads N]
[--device cpu|cuda] [--workdir DIR] [--data DIR]``.

Trains one value network with :func:`training.fit.fit` and tracks it in MLflow (:mod:`training.tracking` says
what is logged). This module only parses the arguments, prints the result and sets the exit code. The preset,
the overrides and ``--max-time`` are checked before torch and Lightning are imported (seconds and hundreds of
MB on a loaded machine), so a typo costs nothing; with ``--set trainer.reproducible=true`` the process's CPU numerics
are pinned then too (:func:`training.reproducible.pin_environment`: torch and MKL read them once).
"""

from __future__ import annotations

import logging
import signal
import sys
from datetime import timedelta

from service.args import Parser, add_preset_and_overrides, add_threads, positive_int

log = logging.getLogger(__name__)

#: ``--device`` -> ``trainer.accelerator`` (Lightning trains on one device: ``cuda:N`` is CUDA_VISIBLE_DEVICES=N)
ACCELERATORS = {"cpu": "cpu", "cuda": "gpu", "gpu": "gpu", "auto": "auto"}


def parse_duration(text: str, flag: str = "--max-time") -> timedelta:
    """``"20m"``, ``"1h30m"``, ``"450s"``, ``"2d"`` or ``"HH:MM:SS"`` -> timedelta: the grammar of
    :func:`configs.budget.parse_duration`, which ``--budget`` shares."""
    from configs.budget import parse_duration as seconds

    return timedelta(seconds=seconds(text, flag))


def device_overrides(device: str | None, threads: int | None) -> list[str]:
    """``--device`` and ``--threads`` as the config fields they set (``trainer.accelerator``, ``cpu_threads``)."""
    out = []
    if device is not None:
        accelerator = ACCELERATORS.get(str(device).strip().lower())
        if accelerator is None:
            hint = (f"; Lightning trains on one device here: run with CUDA_VISIBLE_DEVICES={device.split(':', 1)[1]} "
                    f"and --device cuda" if str(device).startswith("cuda:") else "")
            raise ValueError(f"--device: {device!r} is not a training device; choose one of "
                             f"{', '.join(ACCELERATORS)}{hint}")
        out.append(f"trainer.accelerator={accelerator}")
    if threads is not None:
        out.append(f"trainer.cpu_threads={threads}")
    return out


def run(args) -> int:
    """Exit codes: 0 trained (or nothing left to train), 2 bad input (service.cli), 128 + signal number when
    SIGTERM (143) or SIGINT (130) stopped it, with the checkpoint to resume from on stderr."""
    try:
        return _run(args)
    except KeyboardInterrupt:  # Ctrl-C before training set up its own handling (loading the config, imports)
        print("nashlab train: interrupted (SIGINT) before training started; nothing to resume", file=sys.stderr)
        return 128 + signal.SIGINT


def _run(args) -> int:
    import os

    from configs.budget import scale_to_steps
    from configs.loader import load_config
    from configs.tracking_store import check_tracking_uri

    # before torch and Lightning are imported (seconds on a loaded machine): a mistyped preset, field or
    # duration, or a server that is not there, fails now
    overrides = list(args.set or [])
    if args.data:
        overrides.append(f"data.dataset={args.data}")
    overrides += device_overrides(args.device, args.threads)  # after --set: the flags win
    config = load_config(args.preset, overrides, types=args.types)
    if args.steps is not None:  # after the overrides: --set edits the preset, --steps rescales the result
        config = scale_to_steps(config, args.steps)
    if config.trainer.reproducible:  # torch and MKL read these once: before torch is imported (fit() checks)
        from training.reproducible import pin_environment

        pin_environment()
    max_time = parse_duration(args.max_time) if args.max_time else None
    check_tracking_uri(args.tracking_uri or os.environ.get("MLFLOW_TRACKING_URI", ""))
    from training.fit import Tracking, fit
    from training.interrupt import TrainingInterrupted

    try:
        result = fit(config, args.workdir, tracking=Tracking(uri=args.tracking_uri, experiment=args.experiment),
                     max_time=max_time, resume_from=args.resume)
    except TrainingInterrupted as stop:
        then = f"resume with the same arguments plus --resume {stop.checkpoint}" if stop.checkpoint else \
            "no checkpoint yet: rerun the command"
        print(f"nashlab train: interrupted by {stop}; {then}", file=sys.stderr)
        return stop.exit_code
    if result.already_done:
        print(f"nashlab train: {result.checkpoint} already reached step {result.steps} of {config.trainer.max_steps}"
              f" (MLflow run {result.run_id}); nothing to do", file=sys.stderr)
        return 0
    if result.stopped_early:
        print(f"nashlab train: warning: stopped early: {result.stopped_early}; the schedule did not finish "
              f"(--resume {result.checkpoint} continues it)", file=sys.stderr)
    summary = ", ".join(f"{k} {v:.4g}" for k, v in result.metrics.items())
    log.info("run %s: %d steps; %s; model %s", result.run_id, result.steps, summary, result.value_model)
    if result.run_id:
        print(f"mlflow_run_id={result.run_id}")  # for scripts: the run this command trained
    return 0


def methods() -> list[str]:
    """The methods a preset may name, as the config's docstrings abbreviate them: ``SL (supervised)``, ..."""
    import typing

    from configs.experiment import Method

    union = typing.get_args(Method)[0]
    return [f"{m.__doc__.split(':', 1)[0].strip()} ({typing.get_args(m.model_fields['name'].annotation)[0]})"
            for m in typing.get_args(union)]


def add_parser(subparsers) -> None:
    from configs.loader import list_presets
    from training.fit import EXPERIMENT

    parser: Parser = subparsers.add_parser(
        "train", help="train a value network (" + ", ".join(m.split(" ")[0] for m in methods()) + ") and track it "
        "in MLflow", usage="%(prog)s PRESET [--types T1,T2] [--set KEY=VALUE ...] [options]",
        description="Train one value network from a preset (any method) and track it in MLflow. The preset, the "
        "overrides and --max-time are checked before torch loads.",
        epilog="methods: " + ", ".join(methods()) + ". Presets: " + ", ".join(list_presets()) + ". Other type "
        "configurations of an intersection preset: --types a,na (na,a, na,na; their output scale and normalisers: "
        "configs/presets/intersection/types.yaml). nashlab config PRESET prints the config a preset resolves to.")
    add_preset_and_overrides(parser, "a shipped preset name (see below) or a YAML file")
    parser.add_argument("--types", metavar="T1,T2",
                        help="the type configuration (e.g. a,na) of a game that has them: sets game.params.types and "
                             "that configuration's output scale and normalisers (before --set)")
    parser.add_argument("--steps", type=positive_int("--steps"), metavar="N",
                        help="train N steps with every step-indexed schedule of the preset (phases, time window, "
                             "gamma levels, lr, validation and checkpoint cadence) rescaled in proportion")
    parser.add_argument("--max-time", metavar="DURATION",
                        help="wall-clock budget, e.g. 1h30m, 20m, 450s or 01:30:00 (units d, h, m, s; the grammar "
                             "of --budget); the run stops and exports")
    add_threads(parser, "torch intra-op CPU threads of the run (sets trainer.cpu_threads)")
    parser.add_argument("--device", metavar="DEVICE",
                        help="training device: cpu, cuda (or gpu) or auto (sets trainer.accelerator; default the "
                             "preset's, auto)")
    parser.add_argument("--tracking-uri", help="MLflow tracking URI (default: sqlite:///<workdir>/mlflow.db)")
    parser.add_argument("--workdir", help="work directory (default ./nashlab-work or $NASHLAB_WORKDIR)")
    parser.add_argument("--data", help="ground-truth dataset directory (sets data.dataset)")
    parser.add_argument("--resume", metavar="CKPT", help="continue from a checkpoint of an earlier run")
    parser.add_argument("--experiment", default=EXPERIMENT, help=f"MLflow experiment name (default {EXPERIMENT})")
    parser.set_defaults(func=run)
