"""The ``nashlab`` command line: ``nashlab generate|train|evaluate|report|sweep|compare|worker|serve ...``.

Each subcommand lives in its own module exposing ``add_parser(subparsers)`` (which sets
``func`` on its parser) so that commands stay independent. Input errors (``ValueError``,
``FileNotFoundError``, ``FileExistsError``, ``PermissionError``) become a one-line message and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
import warnings

#: subcommand modules, in the order ``nashlab --help`` lists them
COMMANDS = ("service.generate_cmd", "service.train_cmd", "service.evaluate_cmd", "service.report_cmd",
            "service.sweep_cmd", "service.compare_cmd", "service.paper_cmd", "service.worker_cmd",
            "service.serve_cmd")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser; with ``only`` (a command name) just that command's module is imported, so that a
    quick command does not pay for importing the heavy ones."""
    parser = argparse.ArgumentParser(prog="nashlab", description=__doc__.splitlines()[0])
    parser.add_argument("--log-level", default="INFO", help="logging level (default INFO)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        if only is not None and name != f"service.{only}_cmd":
            continue
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # a command not built yet
                continue
            raise
        module.add_parser(sub)
    return parser


class _NoAdverts(logging.Filter):
    """Drops Lightning's advert for its cloud logger, which it logs at every Trainer: not news to our users."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "litlogger" not in record.getMessage()


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    positional = [a for a in argv if not a.startswith("-")]
    known = {name.rsplit(".", 1)[1].removesuffix("_cmd") for name in COMMANDS}
    parser = build_parser(positional[0] if positional and positional[0] in known else None)
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("pytorch_lightning.utilities.rank_zero").addFilter(_NoAdverts())
    # The pinned Lightning builds torch's deprecated LeafSpec at every training step's first flatten; torch
    # warns about Lightning's code, not ours, and nothing a user does changes it.
    warnings.filterwarnings("ignore", message=r"`isinstance\(treespec, LeafSpec\)` is deprecated",
                            category=FutureWarning)
    # MLflow's per-artifact download bars would interleave with the commands' own output; a user's setting wins
    os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, FileExistsError, PermissionError, NotADirectoryError) as exc:
        print(f"nashlab {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
