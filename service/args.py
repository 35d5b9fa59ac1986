"""What every ``nashlab`` command's parser shares: one-line errors, plain help text, and the flags that mean the
same in every command (``--log-level``, ``--set`` beside a positional preset, ``--device``, ``--threads``).

Light on purpose: importing it loads argparse and nothing of torch, pandas or MLflow.
"""

from __future__ import annotations

import argparse
import re
import textwrap

#: the logging levels ``--log-level`` accepts (any case)
LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")

_ROLE = re.compile(r":[a-z]+:`~?([^`]+)`")  # :func:`x`, :mod:`~a.b`


def plain(text: str) -> str:
    """``text`` without reStructuredText markup: roles become their target, literal quotes (````x````, ```x```) go."""
    return _ROLE.sub(r"\1", text).replace("``", "").replace("`", "")


class Formatter(argparse.HelpFormatter):
    """Help text without markup, wrapped at spaces only: ``intersection/hl-fast`` never splits at its hyphen."""

    def _split_lines(self, text, width):
        text = self._whitespace_matcher.sub(" ", plain(text)).strip()
        return textwrap.wrap(text, width, break_on_hyphens=False, break_long_words=False)

    def _fill_text(self, text, width, indent):
        text = self._whitespace_matcher.sub(" ", plain(text)).strip()
        return textwrap.fill(text, width, initial_indent=indent, subsequent_indent=indent, break_on_hyphens=False,
                             break_long_words=False)


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, ``nashlab CMD: error: FIELD: what and the fix`` (exit 2),
    and whose ``checks`` (callables ``check(parser, namespace)``) run after it parsed its arguments."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", Formatter)
        super().__init__(*args, **kwargs)
        self.checks: list = []

    def parse_known_args(self, args=None, namespace=None):
        namespace, extras = super().parse_known_args(args, namespace)
        for check in self.checks:
            check(self, namespace)
        return namespace, extras

    def error(self, message: str):
        message = re.sub(r"^argument ([^:]+): ", r"\1: ", message)
        self.exit(2, f"{self.prog}: error: {message}\n")


def log_level(text: str) -> str:
    """``--log-level``: a logging level name, any case."""
    level = str(text).strip().upper()
    if level not in LEVELS:
        raise argparse.ArgumentTypeError(f"{text!r} is not a logging level; choose one of {', '.join(LEVELS)}")
    return level


def add_log_level(parser: argparse.ArgumentParser, default=argparse.SUPPRESS) -> None:
    """``--log-level``, before the subcommand (``default`` INFO) or after it (not given: the one before wins)."""
    parser.add_argument("--log-level", type=log_level, default=default, metavar="LEVEL",
                        help=f"logging level: {', '.join(LEVELS)} (default INFO)")


class _Overrides(argparse.Action):
    """``--set KEY=VALUE ...``: collects the overrides; a word without ``=`` is kept aside for the positional
    (``nashlab train --set a=1 PRESET``: the preset is not an override)."""

    def __call__(self, parser, namespace, values, option_string=None):
        items = list(getattr(namespace, self.dest, None) or [])
        strays = list(getattr(namespace, "_set_strays", None) or [])
        for value in values:
            (items if "=" in value else strays).append(value)
        setattr(namespace, self.dest, items)
        namespace._set_strays = strays


def add_preset_and_overrides(parser: Parser, preset_help: str) -> None:
    """The positional ``preset`` and ``--set KEY=VALUE ...``, in any order: the words of ``--set`` without ``=``
    are the preset when it is not given elsewhere, else refused."""
    parser.add_argument("preset", nargs="?", metavar="PRESET", help=preset_help)
    parser.add_argument("--set", action=_Overrides, nargs="+", metavar="KEY=VALUE",
                        help="override config fields, e.g. --set network.activation=gelu data.supervised_batch=512 "
                             "(before or after the preset)")

    def check(parser, namespace):
        strays = list(getattr(namespace, "_set_strays", None) or [])
        if hasattr(namespace, "_set_strays"):
            delattr(namespace, "_set_strays")
        if namespace.preset is None and strays:
            namespace.preset = strays.pop(0)
        if strays:
            parser.error(f"--set: {strays[0]!r} is not KEY=VALUE; write e.g. --set trainer.max_steps=1000")
        if namespace.preset is None:
            parser.error("PRESET: missing; name a shipped preset (listed in --help) or a YAML file, e.g. "
                         f"{parser.prog} intersection/hl-fast")

    parser.checks.append(check)


def add_device(parser: argparse.ArgumentParser, what: str = "torch device", default: str = "cpu") -> None:
    parser.add_argument("--device", default=default, help=f"{what} (cpu, cuda, cuda:1, ...; default {default})")


def add_threads(parser: argparse.ArgumentParser, what: str = "torch intra-op CPU threads") -> None:
    parser.add_argument("--threads", type=positive_int("--threads"), metavar="N",
                        help=f"{what}; default torch's (all cores); 1 is often faster on a machine whose cores "
                             f"are busy")


def positive_int(flag: str):
    """An argparse ``type``: a whole number >= 1, refused naming ``flag``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = 0
        if value < 1:
            raise argparse.ArgumentTypeError(f"{text!r} is not a positive whole number; e.g. {flag} 1")
        return value

    return parse


def refused(new: str, why: str):
    """An argparse action for a retired flag: exit 2 naming the flag that replaced it."""

    class Refused(argparse.Action):
        def __call__(self, parser, namespace, values, option_string=None):
            parser.error(f"{option_string}: {why}; use {new}")

    return Refused


#: the flag that sets a comparison's seeds (compare, paper); its study may resume with more seeds than it began
#: with (sweeps.study.open_study)
SEEDS_FIELD = "--seeds"
