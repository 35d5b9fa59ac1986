"""``nashlab sweep SPEC``: run (or resume) an Optuna study, every trial an MLflow child run.

``SPEC`` is a shipped spec name (``nashlab sweep --list``) or a YAML file. The same command resumes an
interrupted study: finished trials never rerun. ``nashlab compare`` (:mod:`service.compare_cmd`) shares
everything here but the spec kind.
"""

from __future__ import annotations

import argparse
import logging
import shlex
import sys

from service.args import SEEDS_FIELD, add_device, add_threads

log = logging.getLogger(__name__)

def parse_budget(text: str) -> dict:
    """``--budget``: :func:`configs.budget.parse_budget` (``1h30m``, ``450s``, ``01:30:00``, ``2000steps``,
    ``steps=2000``, ``points=5e6``, ``preset``), the grammar ``train --max-time`` shares."""
    from configs.budget import parse_budget as parse

    return parse(text, "--budget")


def respec(spec, kind: str, budget: str | None = None, seeds: int | None = None):
    """``spec`` with ``budget`` (``--budget``'s text) as its budget and, a comparison, ``seeds`` (``--seeds``) as
    its seeds 0..seeds-1; validated again. Unchanged when neither is given."""
    from configs.sweep_spec import parse_spec

    if not (budget or seeds):
        return spec
    raw = spec.model_dump(mode="json")
    if budget:
        raw["budget"] = parse_budget(budget)
    if seeds:
        raw["seeds"] = list(range(seeds))
    return parse_spec(raw, kind)


def load(args, kind: str):
    """The spec of the command line (``--budget`` replacing the spec's budget, ``--seeds`` a comparison's
    seeds), validated."""
    from configs.sweep_spec import load_spec

    return respec(load_spec(args.spec, kind), kind, args.budget, getattr(args, "seeds", None))


def stores_of(args):
    from configs.workdir import resolve_tracking_uri, resolve_workdir
    from sweeps.runner import Stores
    from sweeps.study import default_storage

    workdir = resolve_workdir(args.workdir)
    tracking_uri = resolve_tracking_uri(args.tracking_uri, workdir)
    return Stores(workdir, args.storage or default_storage(workdir), tracking_uri, args.experiment, args.grace_period)


def browse_command(stores) -> str:
    """The command that browses the stores: ``nashlab ui`` over the work directory's embedded store (see
    :mod:`service.ui_cmd`), the tracking server itself otherwise."""
    if stores.tracking_uri.startswith(("http://", "https://")):
        return f"open {stores.tracking_uri}"
    return f"nashlab ui --workdir {shlex.quote(str(stores.workdir))}"


def experiment_link(stores, base: str = "http://127.0.0.1:5000") -> str | None:
    """The experiment's runs table, as ``nashlab ui`` prints it; None when the store has no such experiment."""
    from service.ui_cmd import runs_link

    root = stores.tracking_uri if stores.tracking_uri.startswith("http") else base
    link, found = runs_link(stores.tracking_uri, stores.experiment, root.rstrip("/"))
    return link if found else None


def run_study(args, kind: str) -> int:
    spec = load(args, kind)
    if args.validate_only:  # the spec against its presets, without loading Optuna, pandas or torch
        if kind == "sweep":
            from sweeps.space import check_space

            check_space(spec)
        else:
            from sweeps.compare import check_cells

            check_cells(spec)
        print(f"{spec.kind} {spec.name}: valid")
        return 0
    from sweeps.runner import launch

    if args.workers < 0:
        raise ValueError(f"--workers: {args.workers}; give 0 (launch only, for workers elsewhere) or more")
    stores = stores_of(args)

    def report(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    from sweeps.tables import study_tables

    def tabulate(summary):
        return study_tables(stores, spec, summary)

    summary, done, files = launch(spec, stores, workers=args.workers, threads=args.threads, device=args.device,
                                  report=report, poll_seconds=args.progress_seconds, tabulate=tabulate,
                                  seeds_field=SEEDS_FIELD if getattr(args, "seeds", None) else None)
    if args.workers == 0 and not done:
        return 0  # launched for workers elsewhere
    if not summary.empty:
        print(summary.to_string(index=False))
    table = next((f for f in files if f.name == "table1.md"), None)
    if table is not None:
        print(table.read_text())
        print(f"tables and figures: {table.parent}")
    runs = next((f for f in files if f.name == "runs.csv"), None)
    if runs is not None:
        print(f"every run's budget and validation: {runs}")
    print(f"browse: {browse_command(stores)}")
    link = experiment_link(stores)
    if link:
        print(f"then open: {link}")
    return 0 if done else 1


def add_store_arguments(parser: argparse.ArgumentParser, storage_required: bool = False) -> None:
    """``--storage``, ``--tracking-uri``, ``--workdir``, ``--experiment``, ``--grace-period``: the same in every
    command that uses the stores (sweep, compare, worker, serve)."""
    parser.add_argument("--storage", required=storage_required,
                        help="Optuna storage: journal:PATH" + ("" if storage_required else
                                                              " (default WORKDIR/optuna/journal.log)")
                        + " or postgresql+psycopg://USER@HOST/DB")
    parser.add_argument("--tracking-uri", help="MLflow tracking URI (default $MLFLOW_TRACKING_URI, else sqlite in "
                                               "the work directory)")
    parser.add_argument("--workdir", help="work directory (default ./nashlab-work or $NASHLAB_WORKDIR)")
    parser.add_argument("--experiment", default="nashlab", help="MLflow experiment (default nashlab)")
    parser.add_argument("--grace-period", type=int, default=90,
                        help="seconds without a heartbeat before a PostgreSQL-stored trial counts as dead and is "
                             "retried (default 90)")


def add_study_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--workers", type=int, default=1,
                        help="local trial worker processes, each training one trial at a time, and as many "
                             "processes solve the study's ground truth first (default 1; 0 launches the study for "
                             "nashlab worker processes elsewhere). generate and serve call their ground-truth "
                             "processes --jobs")
    add_store_arguments(parser)
    parser.add_argument("--budget", help="replace the spec's budget: a duration (1h30m, 450s, 01:30:00; the grammar of "
                                         "train --max-time), 2000steps, points=5000000 or preset")
    add_threads(parser, "torch intra-op CPU threads per worker")
    add_device(parser, "torch device of each trial's evaluation")
    parser.add_argument("--progress-seconds", type=float, default=30.0, help="seconds between progress lines")
    parser.add_argument("--validate-only", action="store_true", help="check the spec and stop")


def add_study_parser(sub, command: str, kind: str, help: str, doc: str, spec_help: str) -> None:
    """The parser of ``nashlab sweep`` or ``nashlab compare`` (they differ in the spec kind only)."""
    from configs.sweep_spec import list_specs

    p = sub.add_parser(command, help=help, description=doc.splitlines()[0],
                       epilog="shipped specs: " + ", ".join(list_specs()))
    p.add_argument("spec", help=spec_help)
    add_study_arguments(p)
    if kind == "comparison":
        from service.args import positive_int

        p.add_argument(SEEDS_FIELD, type=positive_int(SEEDS_FIELD), metavar="N",
                       help="replace the spec's seeds with 0..N-1; rerunning with a larger N trains only the new "
                            "seeds' cells (a smaller N than the study holds is refused)")
    p.set_defaults(func=lambda args: run_study(args, kind))


def add_parser(sub) -> None:
    add_study_parser(sub, "sweep", "sweep", "run or resume an Optuna sweep; each trial an MLflow child run", __doc__,
                     "a shipped spec name or a YAML file")
