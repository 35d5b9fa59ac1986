"""``nashlab evaluate``: closed-loop safety and ground-truth errors of value models on test sets.

Argument parsing and printing; the work is :func:`evaluation.run.evaluate_models`, which checks all
inputs (and output directories) before the first evaluation starts. Several ``--model`` and ``--test`` values
evaluate every model on each test set of its game and types in one process (a whole Table I at once).
``--nash-gap`` (off by default: about 1000x the rollout's cost) adds the Nash gap on a seeded subset of the starts.
"""

from __future__ import annotations

import argparse
import logging

from configs.workdir import resolve_tracking_uri, resolve_workdir
from evaluation.choices import INTEGRATORS, VALUE_RULES
from games.registry import make_game
from service.args import add_device, add_threads, positive_int, refused

log = logging.getLogger(__name__)


def _game_for_csv(args, info):
    from evaluation.models import parse_types

    name = args.game or info.game
    if not name:
        raise ValueError("game: the model records no game; pass --game (and --types) with --initial-states")
    types = parse_types(args.types) if args.types else info.types
    return make_game(name, **({"types": tuple(types)} if types else {}))


def _line(name: str, rate: dict | None) -> str:
    if not rate or not rate["n"]:
        return f"{name}: n/a"
    return (f"{name}: {rate['count']}/{rate['n']} = {100 * rate['rate']:.2f}% "
            f"[95% CI {100 * rate['lo']:.2f}, {100 * rate['hi']:.2f}]")


def _report(result) -> None:
    from evaluation.run import test_set_key

    s = result.evaluation.summary
    rates = s["rates"]
    who = " ".join(str(v) for v in (s["model"].get("method"), ",".join(s["test"]["types"]) or None) if v)
    print(f"{result.model.info.source} {who} on {test_set_key(result.test)} ({s['test']['n']} starts, rollout "
          f"{s['seconds']['rollout']:.2f} s)")
    print("  " + _line("collisions", rates["collision"]))
    print("  " + _line("avoidable collisions", rates["avoidable_collision"]))
    for key in ("collision_continuous", "avoidable_collision_continuous"):
        if rates.get(key):
            print("  " + _line(key.replace("_", " "), rates[key]))
    if s["errors"]:
        e = s["errors"]
        print(f"  value MAE {e['value_mae']:.3f} (median {e['value_median_ae']:.4f}); control MAE "
              f"{e['control_mae']:.3f} (variance {e['control_abs_error_variance']:.3f})")
    if "nash_gap" in s:
        m, ng = s["metrics"], s["nash_gap"]
        cells = [f"player {p} {m[f'nash_gap_{p}_mean']:.4g} (median {m[f'nash_gap_{p}_median']:.4g}, max "
                 f"{m[f'nash_gap_{p}_max']:.4g}; {100 * m[f'nash_gap_{p}_rel_mean']:.2f}% of |V|)" for p in (1, 2)]
        print(f"  Nash gap on {ng['n_starts']} starts ({s['seconds']['nash_gap']:.1f} s): " + ", ".join(cells))
    print(f"  wrote {result.out}" + (f"; logged to run {result.logged_to}" if result.logged_to else ""))


NASH_GAP_OPTIONS = (("n", "--nash-gap-n", 1), ("seed", "--nash-gap-seed", 0),
                    ("iterations", "--nash-gap-iterations", 1))


def _nash_gap_settings(args):
    """``NashGapSettings`` of ``--nash-gap`` and its options (``None`` without it); bad values name their flag."""
    given = {name: getattr(args, f"nash_gap_{name}") for name, _, _ in NASH_GAP_OPTIONS}
    if not args.nash_gap:
        for name, flag, _ in NASH_GAP_OPTIONS:
            if given[name] is not None:
                raise ValueError(f"{flag}: applies only with --nash-gap (add --nash-gap, or drop {flag})")
        return None
    from evaluation.pipeline import NashGapSettings

    values = {}
    for name, flag, low in NASH_GAP_OPTIONS:
        if given[name] is None:
            continue
        try:
            values[name] = int(given[name])
        except ValueError:
            values[name] = None
        if values[name] is None or values[name] < low:
            raise ValueError(f"{flag}: {given[name]!r} must be a {'positive' if low else 'non-negative'} integer")
    return NashGapSettings(**values)


def run(args) -> int:
    # torch, pandas and MLflow load here, when the command runs, not for --help or argument parsing
    from evaluation.models import parse_types
    from evaluation.pipeline import EvalSettings
    from evaluation.run import evaluate_models, load_models
    from evaluation.testset import load_test_set, select, starts_from_csv

    nash_gap = _nash_gap_settings(args)  # before anything is loaded
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    from configs.tracking_store import check_tracking_uri, reap_dead_runs

    workdir = resolve_workdir(args.workdir)
    tracking_uri = resolve_tracking_uri(args.tracking_uri, workdir)
    check_tracking_uri(tracking_uri)  # an unreachable server fails here, in seconds
    reap_dead_runs(tracking_uri)  # a killed training's run is FAILED, not RUNNING (a missing store stays missing)
    models = load_models(args.model, tracking_uri=tracking_uri, device=args.device, game=args.game,
                         types=parse_types(args.types) if args.types else None)
    if args.test:
        tests = [select(load_test_set(path, label=args.label), args.collision_free, args.limit) for path in args.test]
    else:
        game = _game_for_csv(args, models[0].info)
        tests = [select(starts_from_csv(args.initial_states, game, label=args.label), args.collision_free, args.limit)]
    settings = EvalSettings(dt=args.dt, steps=args.rollout_steps, integrator=args.integrator,
                            hold=not args.rk4_feedback,
                            value_rule=args.value_rule, continuous=not args.no_continuous, device=args.device,
                            costate_gain=args.costate_gain)
    results = evaluate_models(models, tests, settings, workdir=workdir, out=args.out, tracking_uri=tracking_uri,
                              force=args.force, log_runs=not args.no_log, figure=not args.no_figure,
                              nash_gap=nash_gap)
    for result in results:
        _report(result)
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="closed-loop safety and value/control errors of a value model",
                       description="Roll out both players under a value model from every start of a test set "
                                   "(batched), count (avoidable) collisions with Wilson intervals and measure value "
                                   "and control errors on the ground truth. Writes trajectories.csv, summary.json, "
                                   "rollout.npz and a figure; logs them to the model's MLflow run.")
    p.add_argument("--model", required=True, nargs="+",
                   help="MLflow run id(s), registered model(s) (models:/NAME/VERSION or models:/NAME@ALIAS), "
                        "Lightning checkpoint(s) or TorchScript file(s)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--test", nargs="+", help="ground-truth test set directory(ies) (from `nashlab generate --dt "
                                               "0.02`); each model is evaluated on those of its game and types")
    src.add_argument("--initial-states", help="CSV of starts (columns = the game's state names); no ground truth")
    p.add_argument("--collision-free", action="store_true",
                   help="only starts whose ground truth is collision-free (the paper's Case-2 test set)")
    p.add_argument("--limit", type=int, help="only the first N starts (after --collision-free)")
    p.add_argument("--game", help="the model's game when it records none (needed with --initial-states)")
    p.add_argument("--types", help="the model's player types when it records none, e.g. a,a")
    p.add_argument("--label", help="name of the test set in metric keys eval/LABEL-HASH/... (default: its domain)")
    p.add_argument("--tracking-uri", help="MLflow tracking URI (default: $MLFLOW_TRACKING_URI, else sqlite in the work "
                                          "directory)")
    p.add_argument("--workdir", help="work directory (default ./nashlab-work or NASHLAB_WORKDIR)")
    p.add_argument("--out", help="output directory (default WORKDIR/evaluations/MODEL-LABEL-HASH; with several "
                                 "evaluations OUT/MODEL-LABEL-HASH); must be new, empty or an earlier evaluation "
                                 "of the same model on the same test set")
    p.add_argument("--dt", type=float, default=0.02, help="closed-loop step in seconds (default 0.02)")
    p.add_argument("--rollout-steps", type=positive_int("--rollout-steps"), metavar="N",
                   help="closed-loop steps of each rollout (default horizon/dt: 150)")
    p.add_argument("--steps", nargs="?", help=argparse.SUPPRESS,
                   action=refused("--rollout-steps N", "renamed: --steps counts training steps only (nashlab train); "
                                  "the closed-loop steps of a rollout are --rollout-steps"))
    p.add_argument("--integrator", choices=INTEGRATORS, default="semi_implicit",
                   help="semi_implicit (reference, default), euler, rk4, trapezoid")
    p.add_argument("--rk4-feedback", action="store_true", help="with rk4: recompute controls at every stage")
    p.add_argument("--value-rule", choices=VALUE_RULES, default="reference",
                   help="actual-value Riemann sum: reference (right-inclusive) or left")
    p.add_argument("--costate-gain", type=float, default=1.0,
                   help="multiply the value gradients before the controls (default 1, the feedback law); 0.1 "
                        "reproduces the reference tanh script's fixed inverse scale of 10 for (a,a) SL/HL (s = 1)")
    p.add_argument("--no-continuous", action="store_true", help="skip the continuous-time collision check")
    p.add_argument("--nash-gap", action="store_true",
                   help="also the Nash gap (exploitability): each player's best response to the other's feedback "
                        "policy, per start, and how much it gains (metrics nash_gap_1_*, nash_gap_2_*). Off by "
                        "default: it costs about 1000x the rollout (measured on Case 1 with a reference-size "
                        "network, one thread of a busy 2-core CPU: 282 s for 100 starts, 2.8 s per start, 200 "
                        "iterations; the rollout of the same 100 starts took 0.28 s)")
    p.add_argument("--nash-gap-n", metavar="N",
                   help="with --nash-gap: at most N starts, a random subset (--nash-gap-seed) when the test set has "
                        "more (default 100)")
    p.add_argument("--nash-gap-seed", metavar="SEED", help="with --nash-gap: seed of that subset (default 0)")
    p.add_argument("--nash-gap-iterations", metavar="K",
                   help="with --nash-gap: Adam iterations per best response (default 200; each start stops "
                        "earlier when converged)")
    add_device(p, "torch device of the rollouts")
    add_threads(p, "torch intra-op CPU threads")
    p.add_argument("--force", action="store_true", help="evaluate even if the test set shares starts with training")
    p.add_argument("--no-log", action="store_true", help="do not log to the model's MLflow run")
    p.add_argument("--no-figure", action="store_true", help="do not draw the figure")
    p.set_defaults(func=run)
