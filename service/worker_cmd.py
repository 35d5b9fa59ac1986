"""``nashlab worker --storage URL --study NAME``: pull trials of a launched study until none is left.

Run it on any machine that reaches the storage and the MLflow tracking server (and sees the work
directory's datasets); ``nashlab sweep``/``compare`` start local ones themselves.
"""

from __future__ import annotations


def run(args) -> int:
    from configs.workdir import resolve_tracking_uri, resolve_workdir
    from sweeps.runner import Stores, work

    workdir = resolve_workdir(args.workdir)
    stores = Stores(workdir, args.storage, resolve_tracking_uri(args.tracking_uri, workdir), args.experiment)
    work(stores, args.study, threads=args.threads, device=args.device)
    return 0


def add_parser(sub) -> None:
    from service.sweep_cmd import add_store_arguments

    p = sub.add_parser("worker", help="pull and run trials of a launched sweep or comparison",
                       description=__doc__.splitlines()[0])
    add_store_arguments(p, storage_required=True)
    p.add_argument("--study", required=True, help="the study (spec) name")
    p.add_argument("--threads", type=int, help="torch threads (1 on a shared machine)")
    p.add_argument("--device", default="cpu", help="torch device for evaluation (cpu, cuda)")
    p.set_defaults(func=run)
