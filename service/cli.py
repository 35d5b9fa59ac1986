"""The nashlab command line: nashlab generate|train|config|evaluate|report|sweep|compare|paper|worker|serve|ui ...

Each subcommand lives in its own module exposing ``add_parser(subparsers)`` (which sets
``func`` on its parser) so that commands stay independent. Input errors (``ValueError``,
``FileNotFoundError``, ``FileExistsError``, ``PermissionError``, argparse's own) become a one-line message and
exit code 2, and so does a write the disk refuses (full, read-only, over quota: :data:`DISK_ERRORS`), naming
the path. A failed command removes the work or output directory it created when it left nothing in it.
"""

from __future__ import annotations

import errno
import importlib
import logging
import os
import sys
import warnings
from pathlib import Path

from service.args import Parser, add_log_level

#: subcommand modules, in the order ``nashlab --help`` lists them
COMMANDS = ("service.generate_cmd", "service.train_cmd", "service.config_cmd", "service.evaluate_cmd",
            "service.report_cmd",
            "service.sweep_cmd", "service.compare_cmd", "service.paper_cmd", "service.worker_cmd",
            "service.serve_cmd", "service.ui_cmd")


def build_parser(only: str | None = None) -> Parser:
    """The parser; with ``only`` (a command name) just that command's module is imported, so that a
    quick command does not pay for importing the heavy ones."""
    parser = Parser(prog="nashlab", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"nashlab {version()}")
    add_log_level(parser, default="INFO")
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
    for command in sub.choices.values():  # --log-level after the subcommand too
        add_log_level(command)
    return parser


def version() -> str:
    """The installed distribution's version (the checkout's pyproject.toml when it is not installed)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        return installed("nashlab")
    except PackageNotFoundError:
        import re

        found = re.search(r'^version\s*=\s*"([^"]+)"', (Path(__file__).parents[1] / "pyproject.toml").read_text(),
                          re.M)
        return found.group(1) if found else "unknown"


#: errno values of a write the disk refuses: a one-line error naming the path, not a traceback
DISK_ERRORS = {errno.ENOSPC: "the disk is full; free space or write elsewhere",
               errno.EDQUOT: "the disk quota is used up; free space or write elsewhere",
               errno.EROFS: "the file system is read-only; write elsewhere",
               errno.EFBIG: "the file is larger than the file system allows; write elsewhere",
               errno.EIO: "the disk reported an I/O error; check it or write elsewhere"}


def disk_error(exc: OSError, fallback: str | None) -> str | None:
    """The one-line message of a write the disk refused (``None`` for any other ``OSError``). pyarrow's write
    errors carry no errno, only its text: ``[errno 28] No space left on device``."""
    code = exc.errno
    if code is None:
        text = str(exc).lower()
        code = next((c for c in DISK_ERRORS if f"errno {c}]" in text or os.strerror(c).lower() in text), None)
    if code not in DISK_ERRORS:
        return None
    where = exc.filename or fallback or "a file"
    return f"{where}: {os.strerror(code)} ({DISK_ERRORS[code]})"


def _outputs(args) -> list[Path]:
    """The directories the command may create: its --out and its work directory."""
    paths = [getattr(args, "out", None), getattr(args, "workdir", None)
             or os.environ.get("NASHLAB_WORKDIR") or "nashlab-work"]
    return [Path(p).absolute() for p in paths if p]


def _remove_if_empty(path: Path) -> None:
    """Remove ``path`` when it holds nothing but empty directories."""
    if not path.is_dir() or any(p.is_file() or p.is_symlink() for p in path.rglob("*")):
        return
    for sub in sorted((p for p in path.rglob("*")), key=lambda p: len(p.parts), reverse=True):
        sub.rmdir()
    path.rmdir()


class _NoAdverts(logging.Filter):
    """Drops Lightning's advert for its cloud logger, which it logs at every Trainer: not news to our users."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "litlogger" not in record.getMessage()


#: OpenBLAS's kernel family that every CPU with AVX2 and FMA runs ground truth with (see pin_openblas_kernels)
OPENBLAS_KERNELS = "Haswell"


def pin_openblas_kernels(environ=os.environ, cpu_flags: set[str] | None = None) -> str | None:
    """Pin the kernel family of numpy's and scipy's OpenBLAS before either is loaded, so that ground truth (the
    PMP solver's linear algebra) has the same last bits, hence the same content hash, on every x86-64 CPU with
    AVX2 and FMA: OpenBLAS would pick SkylakeX kernels on AVX-512 CPUs and Zen ones on AMD's, whose sums round
    differently from the Haswell ones (measured here: 1e-14 between kernel families). A CPU without AVX2 or FMA
    cannot run these kernels and keeps OpenBLAS's own choice; ``OPENBLAS_CORETYPE`` set by the user wins.
    Returns the kernel family pinned, or None."""
    if "OPENBLAS_CORETYPE" in environ:
        return None
    flags = _cpu_flags() if cpu_flags is None else cpu_flags
    if not {"avx2", "fma"} <= flags:
        return None
    environ["OPENBLAS_CORETYPE"] = OPENBLAS_KERNELS
    return OPENBLAS_KERNELS


def _cpu_flags() -> set[str]:
    """The CPU's feature flags (Linux's /proc/cpuinfo; empty elsewhere)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    line = next((line for line in text.splitlines() if line.startswith("flags")), "")
    return set(line.partition(":")[2].split())


def main(argv: list[str] | None = None) -> int:
    pin_openblas_kernels()  # first: parsing the arguments may load numpy
    argv = sys.argv[1:] if argv is None else list(argv)
    positional = [a for a in argv if not a.startswith("-")]
    known = {name.rsplit(".", 1)[1].removesuffix("_cmd") for name in COMMANDS}
    parser = build_parser(positional[0] if positional and positional[0] in known else None)
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("pytorch_lightning.utilities.rank_zero").addFilter(_NoAdverts())
    # The pinned Lightning builds torch's deprecated LeafSpec at every training step's first flatten; torch
    # warns about Lightning's code, not ours, and nothing a user does changes it.
    warnings.filterwarnings("ignore", message=r"`isinstance\(treespec, LeafSpec\)` is deprecated",
                            category=FutureWarning)
    # MLflow's per-artifact download bars would interleave with the commands' own output; a user's setting wins
    os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")
    new = [p for p in _outputs(args) if not p.exists()]
    code = 1
    try:
        code = int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, FileExistsError, PermissionError, NotADirectoryError) as exc:
        print(f"nashlab {args.command}: error: {exc}", file=sys.stderr)
        code = 2
    except OSError as exc:
        message = disk_error(exc, getattr(args, "out", None) or getattr(args, "workdir", None))
        if message is None:
            raise
        print(f"nashlab {args.command}: error: {message}", file=sys.stderr)
        code = 2
    finally:
        if code != 0:  # a failed command leaves no empty directory of its own behind
            for path in new:
                _remove_if_empty(path)
    return code


if __name__ == "__main__":
    sys.exit(main())
