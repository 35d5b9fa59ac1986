"""``nashlab train PRESET [--types T1,T2] [--set key=value ...] [--max-time 20m] [--workdir DIR] [--data DIR]``.

Trains one value network with :func:`training.fit.fit` and tracks it in MLflow (:mod:`training.tracking` says
what is logged). This module only parses the arguments, prints the result and sets the exit code.
"""

from __future__ import annotations

import logging
import re
import signal
import sys
from datetime import timedelta

log = logging.getLogger(__name__)

_NUMBER = r"(\d+(?:\.\d+)?)"
_DURATION = re.compile(rf"^(?:{_NUMBER}d)?\s*(?:{_NUMBER}h)?\s*(?:{_NUMBER}m)?\s*(?:{_NUMBER}s)?$")


def parse_duration(text: str) -> timedelta:
    """``"20m"``, ``"1h30m"``, ``"90s"``, ``"2d"`` or ``"HH:MM:SS"`` -> timedelta."""
    text = str(text).strip()
    if ":" in text:
        parts = text.split(":")
        if len(parts) == 3 and all(p.isdigit() for p in parts):
            h, m, s = map(int, parts)
            return timedelta(hours=h, minutes=m, seconds=s)
    match = _DURATION.match(text)
    if text and match and any(match.groups()):
        d, h, m, s = (float(g) if g else 0.0 for g in match.groups())
        duration = timedelta(days=d, hours=h, minutes=m, seconds=s)
        if duration.total_seconds() > 0:
            return duration
    raise ValueError(f"--max-time: {text!r} is not a duration; write e.g. 20m, 1h30m, 90s or 01:30:00")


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

    from configs.tracking_store import check_tracking_uri

    # before torch and Lightning are imported (seconds on a loaded machine): a server that is not there fails now
    check_tracking_uri(args.tracking_uri or os.environ.get("MLFLOW_TRACKING_URI", ""))
    from configs.budget import scale_to_steps
    from configs.loader import load_config
    from training.fit import Tracking, fit
    from training.interrupt import TrainingInterrupted

    overrides = list(args.set or [])
    if args.data:
        overrides.append(f"data.dataset={args.data}")
    config = load_config(args.preset, overrides, types=args.types)
    if args.steps is not None:  # after the overrides: --set edits the preset, --steps rescales the result
        config = scale_to_steps(config, args.steps)
    max_time = parse_duration(args.max_time) if args.max_time else None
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


def add_parser(subparsers) -> None:
    from configs.loader import list_presets
    from training.fit import EXPERIMENT

    parser = subparsers.add_parser(
        "train", help="train a value network (SL, SSL, HL, VH) and track it in MLflow",
        description=__doc__.splitlines()[0], epilog="presets: " + ", ".join(list_presets()) + ". Other type "
        "configurations of an intersection preset: --types a,na (na,a, na,na; their output scale and normalisers: "
        "configs/presets/intersection/types.yaml).")
    parser.add_argument("preset", help="a shipped preset name (see below) or a YAML file")
    parser.add_argument("--types", metavar="T1,T2",
                        help="the type configuration (e.g. a,na) of a game that has them: sets game.params.types and "
                             "that configuration's output scale and normalisers (before --set)")
    parser.add_argument("--set", action="extend", nargs="+", metavar="KEY=VALUE",
                        help="override config fields, e.g. --set network.activation=gelu data.supervised_batch=512")
    parser.add_argument("--steps", type=int, metavar="N",
                        help="train N steps with every step-indexed schedule of the preset (phases, time window, "
                             "gamma levels, lr, validation and checkpoint cadence) rescaled in proportion")
    parser.add_argument("--max-time", help="wall-clock budget, e.g. 20m or 1h30m (the run stops and exports)")
    parser.add_argument("--tracking-uri", help="MLflow tracking URI (default: sqlite:///<workdir>/mlflow.db)")
    parser.add_argument("--workdir", help="work directory (default ./nashlab-work or $NASHLAB_WORKDIR)")
    parser.add_argument("--data", help="ground-truth dataset directory (sets data.dataset)")
    parser.add_argument("--resume", metavar="CKPT", help="continue from a checkpoint of an earlier run")
    parser.add_argument("--experiment", default=EXPERIMENT, help=f"MLflow experiment name (default {EXPERIMENT})")
    parser.set_defaults(func=run)
