"""``nashlab paper``: every table of the paper from one command -- its comparisons, then the report.

Runs the paper's comparison specs in order, each exactly as ``nashlab compare SPEC`` runs it (rerunning resumes:
finished cells never rerun), then builds one report over all their cells, ``nashlab report`` style, with the
paper's published number beside each measured cell:

* ``paper-table1``: Table I, Case 1, four methods x four type pairs x three seeds (48 cells). Its HL and SL
  models of the four type pairs also give Table III (incomplete information), and its (a,a) runs the tanh / L1
  column of Table II.
* ``paper-table2``: the rest of Table II, the activations relu, sine and gelu for HL, SL and SSL and the L1
  boundary norm for HL, Case 1 (a,a), three seeds (30 cells).
* ``paper-table4``: Table IV, Case 2, the four methods (and Pontryagin rollouts beside them), three seeds (15 cells).

Every cell trains its method's full ``fast`` schedule (the paper's protocol: each method as published, not an
equal budget); ``--budget`` replaces that in every spec, e.g. for a quick look. ``--seeds N`` replaces every
spec's seeds with 0..N-1; rerunning with a larger N resumes, training only the new seeds' cells (a cell is
method|types|seed, whatever the other seeds), and a smaller N than a study already holds is refused. Each table
shows the per-seed range of a cell beside its pooled rate. The wall-clock of each spec in each invocation is
appended to ``OUT/paper-runs.json``, so the whole run's time is known across resumes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

from service.args import SEEDS_FIELD

PAPER_SPECS = ("paper-table1", "paper-table2", "paper-table4")



def _append_timing(path: Path, entry: dict) -> None:
    """Add ``entry`` to the JSON list at ``path`` (written to a partial file and renamed: never half-written)."""
    entries = json.loads(path.read_text()) if path.exists() else []
    entries.append(entry)
    partial = path.with_name(path.name + ".partial")
    partial.write_text(json.dumps(entries, indent=2))
    partial.replace(path)


def paper_specs(names, budget: str | None = None, seeds: int | None = None) -> list:
    """The comparison specs ``names`` as ``nashlab paper`` runs them: ``budget`` (``--budget``'s text) replacing
    each one's budget, ``seeds`` (``--seeds``) its seeds with 0..seeds-1; every one checked, none run."""
    from configs.sweep_spec import load_spec
    from service.sweep_cmd import respec
    from sweeps.compare import check_cells

    specs = []
    for name in names:  # every spec checked before the first cell runs
        spec = respec(load_spec(name, "comparison"), "comparison", budget, seeds)
        check_cells(spec)
        specs.append(spec)
    if len({s.name for s in specs}) != len(specs):
        raise ValueError(f"--specs: {[s.name for s in specs]} names a study twice; give each once")
    return specs


def run(args) -> int:
    from service.sweep_cmd import stores_of

    if args.workers < 1:
        raise ValueError(f"--workers: {args.workers}; give 1 or more (nashlab paper runs its cells here)")
    specs = paper_specs(args.specs, args.budget, args.seeds)
    if args.validate_only:
        print(f"paper: {', '.join(s.name for s in specs)}: valid; cells: "
              + ", ".join(f"{s.name} {len(s.cells())} (seeds {', '.join(map(str, s.seeds))})" for s in specs))
        return 0

    from evaluation.report import ReportSettings, build_report
    from sweeps.runner import launch
    from sweeps.study import check_study, open_storage

    stores = stores_of(args)
    storage = open_storage(stores.storage_url, stores.grace_period)
    for spec in specs:  # a study an earlier run left with other settings: refused before any cell runs
        check_study(spec, storage, SEEDS_FIELD)
    out = Path(args.out) if args.out else stores.workdir / "paper"
    timings = stores.workdir / "paper-runs.json"  # beside the stores: the report directory is rebuilt each time

    def report(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    runs, unfinished = [], []
    for spec in specs:
        t0, started = time.perf_counter(), datetime.now(UTC).isoformat(timespec="seconds")
        summary, done, _ = launch(spec, stores, workers=args.workers, threads=args.threads, device=args.device,
                                  report=report, poll_seconds=args.progress_seconds, seeds_field=SEEDS_FIELD)
        _append_timing(timings, {"spec": spec.name, "started": started, "seconds": time.perf_counter() - t0,
                                 "done": done, "workers": args.workers, "threads": args.threads,
                                 "budget": spec.budget.model_dump(exclude_none=True)})
        if not done:
            unfinished.append(spec.name)
        complete = summary[summary["state"] == "COMPLETE"] if not summary.empty else summary
        runs += [r for r in complete.get("mlflow_run_id", []) if isinstance(r, str)]
    if not runs:
        raise ValueError("nashlab paper: no cell finished, so there is nothing to tabulate; see the messages above")
    result = build_report(stores.tracking_uri, out, ReportSettings(
        runs=tuple(runs), belief=not args.no_belief, belief_n=args.belief_n, figures=not args.no_figures,
        log_to_mlflow=False))
    for name in sorted(result["tables"]):
        print((out / f"{name}.md").read_text())
    spent = sum(e["seconds"] for e in json.loads(timings.read_text()))
    print(f"wrote {len(result['files'])} files to {out}; {len(runs)} cells; wall-clock over every invocation so "
          f"far: {spent / 3600:.2f} h ({timings})")
    if unfinished:
        print(f"unfinished: {', '.join(unfinished)}; rerun the same command to continue", file=sys.stderr)
        return 1
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    from service.args import add_device, add_threads, positive_int
    from service.sweep_cmd import add_store_arguments

    p = sub.add_parser("paper", help="every table of the paper: its comparisons, then the report (resumable)",
                       description=__doc__.splitlines()[0], epilog="default specs: " + ", ".join(PAPER_SPECS))
    p.add_argument("--specs", nargs="+", default=list(PAPER_SPECS), metavar="SPEC",
                   help="comparison specs to run, in order (default: " + " ".join(PAPER_SPECS) + ")")
    p.add_argument("--workers", type=int, default=1,
                   help="local trial worker processes, each training one cell at a time (default 1)")
    add_threads(p, "torch intra-op CPU threads per worker")
    add_device(p, "torch device of each cell's evaluation")
    add_store_arguments(p)
    p.add_argument("--budget", help="replace every spec's budget (default: each method's own schedule, the "
                                    "paper's protocol): a duration (1h30m, 450s, 01:30:00), 2000steps, "
                                    "points=5000000")
    p.add_argument(SEEDS_FIELD, type=positive_int(SEEDS_FIELD), metavar="N",
                   help="replace every spec's seeds with 0..N-1 (default: each spec's own, three); rerunning with a "
                        "larger N trains only the new seeds' cells")
    p.add_argument("--out", help="report directory (default WORKDIR/paper); must be new, empty or an earlier report")
    p.add_argument("--no-belief", action="store_true", help="skip Table III (incomplete information)")
    p.add_argument("--belief-n", type=int, default=150, help="Table III starts (default 150, as the paper)")
    p.add_argument("--no-figures", action="store_true", help="tables only")
    p.add_argument("--progress-seconds", type=float, default=30.0, help="seconds between progress lines")
    p.add_argument("--validate-only", action="store_true", help="check the specs and stop")
    p.set_defaults(func=run)
