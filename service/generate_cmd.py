"""``nashlab generate GAME ...``: PMP ground-truth datasets (parquet shards + manifest.json)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
import warnings

from games.pmp.choices import STRATEGIES
from games.registry import GAMES, make_game

log = logging.getLogger(__name__)


LOKY_TRACKER = "joblib.externals.loky.backend.resource_tracker"

def _parse_value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _game_params(args) -> dict:
    params = {}
    if args.types:
        params["types"] = tuple(t.strip() for t in args.types.split(","))
    if args.penalty:
        params["penalty"] = args.penalty
    for item in args.param or []:
        if "=" not in item:
            raise ValueError(f"param: {item!r} must look like key=value")
        key, value = item.split("=", 1)
        params[key.strip()] = _parse_value(value)
    return params


def _box(text: str | None):
    if not text:
        return None
    try:
        ranges = [tuple(float(v) for v in part.split(":")) for part in text.split(",")]
    except ValueError:
        raise ValueError(f"box: {text!r} must look like lo:hi,lo:hi,... (one range per state)") from None
    if any(len(r) != 2 for r in ranges):
        raise ValueError(f"box: {text!r} must look like lo:hi,lo:hi,... (one range per state)")
    return tuple(r[0] for r in ranges), tuple(r[1] for r in ranges)


def _names(text: str) -> tuple[str, ...]:
    return tuple(s.strip() for s in text.split(",") if s.strip())


def run(args) -> int:
    from games.pmp.generate import GenerationConfig, generate, read_initial_states
    from games.pmp.solve import SolverSettings

    if args.game not in GAMES:
        raise ValueError(f"game: {args.game!r} is not a registered game; choose one of {sorted(GAMES)}")
    params = _game_params(args)
    game = make_game(args.game, **params)
    starts = read_initial_states(args.initial_states, game) if args.initial_states else None
    solver = dataclasses.replace(
        SolverSettings(), tol=args.tol, max_nodes=args.max_nodes,
        **({"strategies": _names(args.strategies)} if args.strategies else {}),
        **({"fallback": _names(args.fallback)} if args.fallback is not None else {}))
    config = GenerationConfig(game=args.game, game_params=params, n=len(starts) if starts else args.n,
                              domain=args.domain, box=_box(args.box), seed=args.seed, initial_states=starts,
                              dt=args.dt, shard_size=args.shard_size, solver=solver)
    # Ctrl-C reaches loky's resource tracker (a child process) too, which then warns about semaphores it cannot
    # clean up; finished shards are whole regardless, so the interrupted command keeps to its one line. Child
    # interpreters inherit sys.warnoptions.
    sys.warnoptions.append(f"ignore::UserWarning:{LOKY_TRACKER}")
    warnings.filterwarnings("ignore", category=UserWarning, module=LOKY_TRACKER)
    try:
        manifest = generate(config, args.out, jobs=args.jobs, backend=args.backend, scheduler=args.scheduler,
                            progress=not args.no_progress)
    except KeyboardInterrupt:  # Ctrl-C: finished shards are on disk, written whole; say how to go on
        print(f"nashlab generate: interrupted; rerun the same command to resume from the finished shards in "
              f"{args.out}", file=sys.stderr)
        return 130  # 128 + SIGINT, what a shell reports for a command ended by Ctrl-C
    c = manifest["counts"]
    print(f"{args.out}: {c['converged']}/{c['requested']} converged, {c['failed']} failed, "
          f"{c['multiple_equilibria']} with several equilibria, {c['chosen_collides']} chosen trajectories collide; "
          f"{manifest['seconds']:.1f} s of solver time; content hash {manifest['content_hash'][:16]}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("generate", help="PMP ground truth for a game",
                       description="Solve one PMP boundary-value problem per start; resumable, parallel.")
    p.add_argument("game", help=f"one of {', '.join(sorted(GAMES))}")
    p.add_argument("--types", help="player types, e.g. a,a or a,na (intersection)")
    p.add_argument("--penalty", help="intersection collision penalty: shared (reference code) or per_player (paper)")
    p.add_argument("--param", action="append", metavar="KEY=VALUE", help="any other game parameter (repeatable)")
    p.add_argument("--n", type=int, default=1000, help="number of starts (default 1000)")
    p.add_argument("--domain", default="gt", help="named start domain: gt, xp, hj (default gt)")
    p.add_argument("--box", help="custom start box lo:hi,lo:hi,... (one range per state), instead of --domain")
    p.add_argument("--initial-states", help="CSV of starts whose columns are the game's state names")
    p.add_argument("--seed", type=int, default=0, help="seed of the Latin-hypercube starts (default 0)")
    p.add_argument("--dt", type=float, default=0.1, help="output grid step in s (default 0.1: 31 points)")
    p.add_argument("--tol", type=float, default=5e-3, help="collocation and boundary tolerance (default 5e-3)")
    p.add_argument("--max-nodes", type=int, default=1500, help="mesh size limit (default 1500)")
    p.add_argument("--strategies", help=f"guess strategies tried on every start, comma list from "
                   f"{', '.join(STRATEGIES)} (default: the game's; Case 1 consistent, Case 2 planned)")
    p.add_argument("--fallback", help="strategies tried only where none converged (default: the game's, "
                   "homotopy,reference for both cases; '' for none)")
    p.add_argument("--shard-size", type=int, default=25, help="starts per shard (default 25)")
    p.add_argument("--jobs", type=int, default=1,
                   help="processes solving shards of starts in parallel (default 1; -1 one per core). Not "
                        "--workers, which counts the trial workers of sweep, compare and paper")
    p.add_argument("--backend", default="loky", help="joblib backend (default loky)")
    p.add_argument("--scheduler", help="dask.distributed scheduler address: run the shards on that cluster")
    p.add_argument("--out", required=True, help="output dataset directory")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
