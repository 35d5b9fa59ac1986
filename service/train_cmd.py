"""``nashlab train PRESET [--set key=value ...] [--max-time 20m] [--tracking-uri URI] [--workdir DIR] [--data DIR]``.

Trains one value network with :func:`sweeps.fit.fit` and tracks it in MLflow (:mod:`sweeps.tracking` says
what is logged). This module only parses the arguments, prints the result and sets the exit code.
"""

from __future__ import annotations

import logging
import re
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
    from configs.loader import load_config
    from sweeps.fit import fit

    overrides = list(args.set or [])
    if args.data:
        overrides.append(f"data.dataset={args.data}")
    config = load_config(args.preset, overrides)
    max_time = parse_duration(args.max_time) if args.max_time else None
    result = fit(config, workdir=args.workdir, tracking_uri=args.tracking_uri, max_time=max_time,
                 resume_from=args.resume, experiment=args.experiment)
    summary = ", ".join(f"{k} {v:.4g}" for k, v in result.metrics.items())
    log.info("run %s: %d steps; %s; model %s", result.run_id, result.steps, summary, result.value_model)
    if result.run_id:
        print(f"mlflow_run_id={result.run_id}")  # for scripts: the run this command trained
    return 0


def add_parser(subparsers) -> None:
    from configs.loader import list_presets
    from sweeps.fit import EXPERIMENT

    parser = subparsers.add_parser(
        "train", help="train a value network (SL, SSL, HL, VH) and track it in MLflow",
        description=__doc__.splitlines()[0], epilog="presets: " + ", ".join(list_presets()))
    parser.add_argument("preset", help="a shipped preset name (see below) or a YAML file")
    parser.add_argument("--set", action="extend", nargs="+", metavar="KEY=VALUE",
                        help="override config fields, e.g. --set trainer.max_steps=2000 network.activation=gelu")
    parser.add_argument("--max-time", help="wall-clock budget, e.g. 20m or 1h30m (the run stops and exports)")
    parser.add_argument("--tracking-uri", help="MLflow tracking URI (default: sqlite:///<workdir>/mlflow.db)")
    parser.add_argument("--workdir", help="work directory (default ./nashlab-work or $NASHLAB_WORKDIR)")
    parser.add_argument("--data", help="ground-truth dataset directory (sets data.dataset)")
    parser.add_argument("--resume", metavar="CKPT", help="continue from a checkpoint of an earlier run")
    parser.add_argument("--experiment", default=EXPERIMENT, help=f"MLflow experiment name (default {EXPERIMENT})")
    parser.set_defaults(func=run)
