"""``nashlab report``: the paper's Tables I-IV and figures from the evaluated MLflow runs.

Argument parsing and printing; the work (and every refusal) is :func:`evaluation.report.build_report`.
"""

from __future__ import annotations

import argparse
import logging
import os
from pathlib import Path

import numpy as np

from configs.workdir import default_artifact_root, resolve_tracking_uri
from service.args import add_device

log = logging.getLogger(__name__)


def run(args) -> int:
    from evaluation.report import ReportSettings, build_report  # torch, pandas, MLflow: only when it runs

    if args.no_belief and args.belief_model:
        raise ValueError("--belief-model: given with --no-belief, which skips Table III; drop one of them")
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    # nothing may be created before the store is known to exist: a mistyped --workdir must not become a new one
    workdir = Path(args.workdir or os.environ.get("NASHLAB_WORKDIR") or "nashlab-work").resolve()
    tracking_uri = resolve_tracking_uri(args.tracking_uri, workdir)
    field = "--tracking-uri" if args.tracking_uri or os.environ.get("MLFLOW_TRACKING_URI") else "--workdir"
    starts = None
    if args.belief_starts:
        from games.pmp.generate import read_initial_states
        from games.registry import make_game

        starts = np.asarray(read_initial_states(args.belief_starts, make_game("intersection")))
    settings = ReportSettings(
        experiments=tuple(args.experiment) if args.experiment else None,
        runs=tuple(args.run) if args.run else None, belief=not args.no_belief,
        belief_methods=tuple(m.strip() for m in args.belief_methods.split(",")) if args.belief_methods else None,
        belief_models=tuple(args.belief_model) if args.belief_model else None, belief_starts=starts,
        belief_n=args.belief_n, belief_seed=args.belief_seed, figures=not args.no_figures,
        log_to_mlflow=not args.no_log, artifact_location=default_artifact_root(workdir), device=args.device)
    out = Path(args.out) if args.out else workdir / "report"
    result = build_report(tracking_uri, out, settings, field=field)
    for name in sorted(result["tables"]):
        print((out / f"{name}.md").read_text())
    print(f"wrote {len(result['files'])} files to {out}"
          + (f"; logged to report run {result['report_run_id']}" if result["report_run_id"] else ""))
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="the paper's tables and figures from evaluated MLflow runs",
                       description="Tables I-IV (Markdown, LaTeX, CSV) with Wilson intervals and seeds, and the "
                                   "trajectory, distance, value and hardening figures (PNG), from the runs that "
                                   "`nashlab evaluate` logged to; everything is also logged to a report run.")
    p.add_argument("--tracking-uri", help="MLflow tracking URI (default: $MLFLOW_TRACKING_URI, else sqlite in the work "
                                          "directory)")
    p.add_argument("--workdir", help="work directory (default ./nashlab-work or NASHLAB_WORKDIR)")
    p.add_argument("--out", help="output directory (default WORKDIR/report); must be new, empty or an earlier "
                                 "report, which is replaced")
    p.add_argument("--experiment", action="append", help="only runs of this experiment (repeatable; default all)")
    p.add_argument("--run", action="extend", nargs="+", metavar="RUN_ID",
                   help="only these training runs (default: every evaluated run)")
    p.add_argument("--no-belief", action="store_true", help="skip Table III (incomplete information)")
    p.add_argument("--belief-methods", help="methods for Table III, e.g. HL,SL (default: all with four type pairs)")
    p.add_argument("--belief-model", action="extend", nargs="+", metavar="MODEL",
                   help="Table III acts with these models (value_model.pt files, run ids or models:/ URIs, each "
                        "carrying its method and type pair; all four pairs of a method) instead of the store's "
                        "runs; with them no evaluated run (or store) is needed")
    p.add_argument("--belief-starts", help="CSV of the Table III starts (d1,v1,d2,v2; default: --belief-n from X_GT)")
    p.add_argument("--belief-n", type=int, default=150, help="Table III starts sampled from X_GT (default 150)")
    p.add_argument("--belief-seed", type=int, default=0, help="seed of those starts (default 0)")
    p.add_argument("--no-figures", action="store_true", help="tables only")
    p.add_argument("--threads", type=int, help="torch intra-op threads (default: torch's; 1 is much faster for "
                                               "rollouts on a machine whose cores are busy)")
    p.add_argument("--no-log", action="store_true", help="do not log the report to MLflow")
    add_device(p, "torch device of Table III's value models (figures are drawn on the CPU)")
    p.set_defaults(func=run)
