"""Chunked, parallel, resumable ground-truth generation.

The starts of a dataset are split into shards of ``shard_size`` consecutive starts. A shard is a pure
function of the configuration and its index (each shard gets a fresh :class:`~games.pmp.solve.Solver`, so
the ``neighbour`` warm start never crosses shards): serial and parallel runs, and runs resumed after a
kill, produce bit-identical shards and the same content hash. Workers only compute; the parent process
writes each finished shard atomically (see :mod:`games.pmp.dataset`) and writes ``manifest.json`` last.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from games.base import Box
from games.pmp import dataset as ds
from games.pmp.solve import Solver, SolverSettings, resample
from games.registry import make_game

log = logging.getLogger(__name__)
PACKAGE_VERSION = "0.1.0"


@dataclass(frozen=True)
class GenerationConfig:
    """Everything that determines a dataset's content (not how it is computed: jobs, scheduler)."""

    game: str
    game_params: dict = field(default_factory=dict)
    n: int = 1000
    domain: str = "gt"
    box: tuple[tuple[float, ...], tuple[float, ...]] | None = None  # overrides the named domain
    seed: int = 0
    initial_states: tuple[tuple[float, ...], ...] | None = None  # explicit starts (from a CSV)
    dt: float = 0.1
    shard_size: int = 25
    solver: SolverSettings = SolverSettings()

    def __post_init__(self):
        game = make_game(self.game, **self.game_params)  # validates game name and parameters
        if not math.isfinite(game.gamma):
            raise ValueError("gamma: the PMP solver needs a finite penalty shape (the soft penalty); "
                             "the hard penalty (gamma=inf) has no derivatives")
        if self.initial_states is None and self.n < 1:
            raise ValueError(f"n: {self.n} starts requested; give --n 1 or more")
        if self.box is not None and self.initial_states is not None:
            raise ValueError("box: cannot be combined with initial states (they give the starts themselves); "
                             "drop --box or --initial-states")
        if self.box is not None:
            if len(self.box[0]) != game.state_dim or len(self.box[1]) != game.state_dim:
                raise ValueError(f"box: needs {game.state_dim} ranges ({', '.join(game.state_names)})")
            for name, lo, hi in zip(game.state_names, *self.box):
                if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                    raise ValueError(f"box: the range {lo}:{hi} of {name} is empty, inverted or not finite; "
                                     "give finite lo < hi for every state")
            game.check_box(*self.box)
        else:
            game.domain(self.domain)
        if self.initial_states is not None and len(self.initial_states) \
                and all(len(x) == game.state_dim for x in self.initial_states):
            game.check_starts(self.initial_states)
        if not (0 < self.dt <= game.horizon):
            raise ValueError(f"dt: {self.dt} must be in (0, {game.horizon}]")
        steps = game.horizon / self.dt
        if abs(steps - round(steps)) > 1e-9:
            raise ValueError(f"dt: {self.dt} must divide the horizon {game.horizon} into whole steps")
        if self.shard_size < 1:
            raise ValueError("shard_size: must be >= 1")

    def build_game(self):
        return make_game(self.game, **self.game_params)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["solver"] = asdict(self.solver)
        return json.loads(json.dumps(d))  # tuples -> lists, canonical

    def fingerprint(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()

    def starts(self) -> np.ndarray:
        """All initial states, ``[N, n]``: the given ones, or a seeded Latin hypercube of the domain."""
        game = self.build_game()
        if self.initial_states is not None:
            return np.asarray(self.initial_states, dtype=float)
        domain = self.domain if self.box is None else Box(tuple(self.box[0]), tuple(self.box[1]))
        return game.sample(domain, self.n, np.random.default_rng(self.seed))

    def time_grid(self) -> np.ndarray:
        game = self.build_game()
        return np.linspace(0.0, game.horizon, int(round(game.horizon / self.dt)) + 1)


def config_from_dict(d: dict) -> GenerationConfig:
    d = dict(d)
    d["solver"] = SolverSettings(**{k: tuple(v) if isinstance(v, list) else v for k, v in d["solver"].items()})
    if d.get("box") is not None:
        d["box"] = (tuple(d["box"][0]), tuple(d["box"][1]))
    if d.get("initial_states") is not None:
        d["initial_states"] = tuple(tuple(s) for s in d["initial_states"])
    return GenerationConfig(**d)


def solve_shard(config: GenerationConfig, index: int, starts: np.ndarray, first_id: int):
    """Solve one shard; returns its rows (DataFrame) and sidecar (per-start outcomes)."""
    from threadpoolctl import threadpool_limits

    t0 = time.perf_counter()
    game = config.build_game()
    grid = config.time_grid()
    fine = np.linspace(0.0, game.horizon, 301)
    solver = Solver(game, config.solver)
    columns = ds.column_names(game)
    rows, outcomes = [], []
    with threadpool_limits(1):
        results = solver.solve_many(starts)  # side by side: the same solutions as one by one, cheaper
        for k, (x0, result) in enumerate(zip(starts, results)):
            tid, ts = first_id + k, time.perf_counter()
            outcome = {"traj_id": tid, "x0": [float(v) for v in x0], "converged": result.converged,
                       "attempts": result.attempts, "n_equilibria": len(result.equilibria),
                       "equilibria": [{"strategy": e.strategy, "V1": float(e.values[0]), "V2": float(e.values[1])}
                                      for e in sorted(result.equilibria, key=lambda e: -e.welfare)]}
            if result.converged:
                out = resample(game, result.chosen.sol, grid)
                block = np.column_stack([np.full(len(grid), tid), grid, out["x"],
                                         out["costate"].reshape(len(grid), -1), *out["controls"], out["value"]])
                rows.append(block)
                outcome["strategy"] = result.chosen.strategy
                outcome["collides"] = bool(np.any(game.collides(result.chosen.sol.sol(fine)[:game.state_dim].T)))
            else:
                outcome["reason"] = "; ".join(f"{s}: {m}" for s, m in result.failures.items()) or "no strategy ran"
            outcome["seconds"] = result.seconds + (time.perf_counter() - ts)  # its solve, then its rows
            outcomes.append(outcome)
    data = np.concatenate(rows) if rows else np.empty((0, len(columns)))
    frame = pd.DataFrame(data, columns=columns)
    frame["traj_id"] = frame["traj_id"].astype(np.int64)
    return index, frame, {"outcomes": outcomes, "seconds": time.perf_counter() - t0, "n_starts": len(starts),
                          "fingerprint": config.fingerprint()}


def _check_directory(out: Path, config: GenerationConfig) -> None:
    """Refuse an existing directory holding another configuration (nothing is overwritten)."""
    cfg_path, fingerprint = out / "config.json", config.fingerprint()
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"out: {out} exists and is not a directory; choose another --out")
    started = (out / "shards").exists() and any((out / "shards").glob("shard-*.json"))
    existing = _read_json(cfg_path) if started else None
    if existing is not None:
        if existing.get("fingerprint") != fingerprint:
            old, new = existing.get("config", {}), config.to_dict()
            diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
            raise FileExistsError(f"out: {out} holds a dataset of a different configuration (differs in "
                                  f"{', '.join(diff) or 'settings'}); choose another --out or rerun with its settings")
    elif started and {(_read_json(p) or {}).get("fingerprint") for p in (out / "shards").glob("shard-*.json")} != {
            fingerprint}:
        # config.json deleted or garbled: the shards are reused only when each records this configuration
        raise FileExistsError(f"out: {out} holds shards but no readable config.json, and not every shard records "
                              "this configuration; choose another --out, or delete the directory to regenerate it")
    elif out.exists() and any(p.name not in ("config.json", "shards") and not _ours_tmp(p) for p in out.iterdir()):
        raise FileExistsError(f"out: {out} is not empty and is not a nashlab dataset; choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise PermissionError(f"out: cannot write to {out} ({exc.strerror}); choose a writable --out") from None
    # (re)written until the first shard exists: a run that failed before solving anything locks nothing
    ds.atomic_write_json(cfg_path, {"fingerprint": fingerprint, "config": config.to_dict()})
    for stale in [p for p in out.iterdir() if _ours_tmp(p)] + list((out / "shards").glob(f"*{ds.TMP_MARK}*")):
        stale.unlink()  # leftovers of a killed run; never read


def _read_json(path: Path) -> dict | None:
    """A JSON object from ``path``; None when it is missing or not one (damaged)."""
    try:
        obj = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return obj if isinstance(obj, dict) else None


def _of_this_dataset(sidecar: dict, config: GenerationConfig, starts: np.ndarray, index: int) -> bool:
    """Whether a (verified) shard holds this configuration's shard ``index``: the fingerprint it records
    (older sidecars record none) and the starts it solved must be this configuration's."""
    block = starts[index * config.shard_size:(index + 1) * config.shard_size]
    return (sidecar.get("fingerprint", config.fingerprint()) == config.fingerprint()
            and [o.get("x0") for o in sidecar.get("outcomes", [])] == block.tolist())


def _ours_tmp(path: Path) -> bool:
    """A temporary file a killed run of ours left in the dataset directory (``config.json.tmp-<pid>`` ...)."""
    return any(path.name.startswith(f"{name}{ds.TMP_MARK}") for name in ("config.json", ds.MANIFEST))


def ignore_sigint() -> None:
    """A local worker process's initializer: SIGINT is the parent's to handle."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def generate(config: GenerationConfig, out: str | os.PathLike, jobs: int = 1, backend: str = "loky",
             scheduler: str | None = None, progress: bool = True) -> dict:
    """Generate (or finish) the dataset of ``config`` in ``out``; returns the manifest."""
    from joblib import Parallel, delayed, parallel_config
    from tqdm import tqdm

    out = Path(out)
    if jobs == 0 or jobs < -1:
        raise ValueError(f"jobs: {jobs}; give a positive number of workers (or -1 for one per core)")
    starts = config.starts()
    game = config.build_game()
    if starts.ndim != 2 or starts.shape[1] != game.state_dim:
        raise ValueError(f"initial_states: need {game.state_dim} columns ({', '.join(game.state_names)})")
    _check_directory(out, config)
    size = config.shard_size
    n_shards = (len(starts) + size - 1) // size
    # a shard counts as done only when its files hold what its sidecar records (damaged ones are redone)
    sidecars = {i: s for i in range(n_shards) if (s := ds.read_shard_sidecar(out, i)) is not None}
    for i in [i for i, s in sidecars.items() if not _of_this_dataset(s, config, starts, i)]:
        log.warning("shard %s holds another configuration's starts; regenerating it", ds.shard_paths(out, i)[0])
        del sidecars[i]
    todo = [i for i in range(n_shards) if i not in sidecars]
    done_starts = len(starts) - sum(len(starts[i * size:(i + 1) * size]) for i in todo)
    if todo:
        log.info("generating %d of %d shards (%d starts) into %s", len(todo), n_shards, len(starts) - done_starts, out)
    client = None
    if scheduler:
        from distributed import Client

        client = Client(scheduler)
        backend = "dask"
    try:
        # loky workers leave Ctrl-C to this process, which stops them (else each one prints a traceback)
        pool = {"initializer": ignore_sigint} if backend == "loky" else {}
        with parallel_config(backend=backend, n_jobs=jobs, **pool), warnings.catch_warnings(), \
                tqdm(total=len(starts), initial=done_starts, unit="traj", disable=not progress,
                     desc=f"{config.game} ground truth") as bar:
            tasks = (delayed(solve_shard)(config, i, starts[i * size:(i + 1) * size], i * size) for i in todo)
            # joblib warns when an interrupted run cancels queued shards: expected, and a rerun redoes them
            warnings.filterwarnings("ignore", message=r".*tasks which were still being processed", category=UserWarning)
            for index, frame, sidecar in Parallel(return_as="generator_unordered")(tasks):
                sidecars[index] = ds.write_shard(out, index, frame, sidecar)
                bar.update(sidecar["n_starts"])
    finally:
        if client is not None:
            client.close()
    return _write_manifest(out, config, game, [sidecars[i] for i in range(n_shards)])


def _write_manifest(out: Path, config: GenerationConfig, game, sidecars: list[dict]) -> dict:
    n_shards = len(sidecars)
    outcomes = [o for s in sidecars for o in s["outcomes"]]
    converged = [o for o in outcomes if o["converged"]]
    shard_hashes = [s["content_hash"] for s in sidecars]
    manifest = {
        "format_version": ds.FORMAT_VERSION,
        "package_version": PACKAGE_VERSION,
        "game": config.game,
        "types": list(getattr(game, "types", ()) or ()),
        "constants": json.loads(json.dumps(game.constants(), default=str)),
        "state_names": list(game.state_names),
        "columns": ds.column_names(game),
        "domain": config.domain if config.initial_states is None else "initial_states",
        "seed": config.seed,
        "config": config.to_dict(),
        "fingerprint": config.fingerprint(),
        "solver": config.to_dict()["solver"],
        "dt": config.dt,
        "n_time": len(config.time_grid()),
        "n_shards": n_shards,
        "shard_hashes": shard_hashes,
        "content_hash": hashlib.sha256("".join(shard_hashes).encode()).hexdigest(),
        "initial_states": [o["x0"] for o in outcomes],
        "counts": {
            "requested": len(outcomes),
            "converged": len(converged),
            "failed": len(outcomes) - len(converged),
            "multiple_equilibria": sum(o["n_equilibria"] > 1 for o in outcomes),
            "chosen_collides": sum(bool(o.get("collides")) for o in converged),
        },
        "strategy_wins": _tally(o["strategy"].split(":")[0] for o in converged),
        "failures": [{"traj_id": o["traj_id"], "x0": o["x0"], "reason": o["reason"]}
                     for o in outcomes if not o["converged"]],
        "equilibria": {str(o["traj_id"]): o["equilibria"] for o in outcomes if o["n_equilibria"] > 1},
        "seconds": sum(s["seconds"] for s in sidecars),
    }
    ds.atomic_write_json(out / ds.MANIFEST, manifest)
    return manifest


def _tally(items) -> dict:
    counts: dict = {}
    for item in items:
        counts[item] = counts.get(item, 0) + 1
    return dict(sorted(counts.items()))


def read_initial_states(path: str | os.PathLike, game) -> tuple[tuple[float, ...], ...]:
    """Starts from a CSV whose columns are exactly the game's state names."""
    path = Path(path)
    names = list(game.state_names)
    if not path.is_file():
        raise FileNotFoundError(f"initial-states: {path} does not exist or is not a file")
    if path.stat().st_size == 0:
        raise ValueError(f"initial-states: {path} is empty; it needs a header line {','.join(names)} "
                         "and one start per row")
    try:
        frame = pd.read_csv(path)
    except UnicodeDecodeError:
        raise ValueError(f"initial-states: {path} is not a text CSV file (it holds binary data); give a CSV "
                         f"with the header {','.join(names)}") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        problem = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"initial-states: {path} is not a readable CSV ({problem}); give a CSV with the header "
                         f"{','.join(names)}") from None
    missing = [c for c in names if c not in frame.columns]
    if missing:
        raise ValueError(f"initial-states: {path} lacks column(s) {', '.join(missing)}; "
                         f"the columns must be {','.join(names)}")
    extra = [c for c in frame.columns if c not in names]
    if extra:
        raise ValueError(f"initial-states: {path} has unknown column(s) {', '.join(map(str, extra))}; "
                         f"the columns must be {','.join(names)}")
    if frame.empty:
        raise ValueError(f"initial-states: {path} has no rows")
    values = frame[names].apply(pd.to_numeric, errors="coerce")
    bad = ~np.isfinite(values.to_numpy(dtype=float))
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise ValueError(f"initial-states: {path} row {row + 1} column {names[col]} is empty, NaN, infinite or "
                         "not a number; give a finite number")
    return tuple(tuple(float(v) for v in r) for r in values.to_numpy())
