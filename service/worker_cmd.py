"""``nashlab worker --storage URL (--study NAME | --all)``: pull and run trials until none is left.

Run it on any machine that reaches the storage and the MLflow tracking server (and sees the work
directory's datasets); ``nashlab sweep``/``compare`` start local ones themselves. It survives a storage
restart (reconnecting, for up to --patience seconds), retries failed trials with the same settings (at most
twice) and fails the trials of dead workers so they run again (see sweeps/worker.py).
"""

from __future__ import annotations


def run(args) -> int:
    from configs.tracking_store import open_tracking_store
    from configs.workdir import resolve_tracking_uri, resolve_workdir
    from sweeps.runner import Stores
    from sweeps.worker import WorkerOptions, work

    for flag in ("poll_seconds", "patience"):
        if not getattr(args, flag) > 0:
            raise ValueError(f"--{flag.replace('_', '-')}: {getattr(args, flag)}; give a number of seconds > 0")
    if args.max_trials is not None and args.max_trials < 1:
        raise ValueError(f"--max-trials: {args.max_trials}; give 1 or more (or leave it out)")
    workdir = resolve_workdir(args.workdir)
    stores = Stores(workdir, args.storage, resolve_tracking_uri(args.tracking_uri, workdir), args.experiment,
                    args.grace_period)
    open_tracking_store(stores.tracking_uri)  # fails in seconds when no server answers; reaps dead workers' runs
    options = WorkerOptions(threads=args.threads, device=args.device, max_trials=args.max_trials,
                            poll_seconds=args.poll_seconds, patience=args.patience, wait=args.wait)
    work(stores, None if args.all else args.study, options)
    return 0


def add_parser(sub) -> None:
    from service.args import add_device, add_threads
    from service.sweep_cmd import add_store_arguments

    p = sub.add_parser("worker", help="pull and run trials of launched sweeps and comparisons",
                       description=__doc__.splitlines()[0])
    add_store_arguments(p, storage_required=True)
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--study", help="the study (spec) name")
    which.add_argument("--all", action="store_true", help="every launched study of the storage")
    p.add_argument("--wait", action="store_true",
                   help="with --study: wait until it is submitted and launched, end when it is done; with --all: "
                        "wait for new studies forever (a long-lived service worker)")
    add_threads(p, "torch intra-op CPU threads")
    add_device(p, "torch device of each trial's evaluation")
    p.add_argument("--max-trials", type=int, help="stop after this many trials")
    p.add_argument("--poll-seconds", type=float, default=5.0,
                   help="seconds between looks at the studies while waiting (default 5)")
    p.add_argument("--patience", type=float, default=600.0,
                   help="seconds of storage outage before the worker gives up (default 600)")
    p.set_defaults(func=run)
