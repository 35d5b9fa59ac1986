"""The ``nashlab`` command line: ``nashlab generate|train|evaluate|report ...``.

Each subcommand lives in its own module exposing ``add_parser(subparsers)`` (which sets
``func`` on its parser) so that commands stay independent. Input errors (``ValueError``,
``FileNotFoundError``, ``FileExistsError``, ``PermissionError``) become a one-line message and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

#: subcommand modules, in the order ``nashlab --help`` lists them
COMMANDS = ("service.generate_cmd", "service.train_cmd", "service.evaluate_cmd", "service.report_cmd")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="nashlab", description=__doc__.splitlines()[0])
    parser.add_argument("--log-level", default="INFO", help="logging level (default INFO)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # a command not built yet
                continue
            raise
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, FileExistsError, PermissionError, NotADirectoryError) as exc:
        print(f"nashlab {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
