"""The ground truth a study trains and tests on: generated once in the work directory, reused by content.

A :class:`~configs.sweep_spec.DatasetSpec` names a set by how it is made (game, types, domain, seed,
number of starts, time step). :func:`ensure_dataset` generates it with ``nashlab generate``'s machinery
into ``<workdir>/data/<readable name>-<fingerprint>`` (resumable: an interrupted study continues the set
where it stopped) or finds it finished there. :func:`trajectory_seconds` reads back what each start cost
the solver, which is what an equal-budget comparison charges a method that trains on it, whether the set
was generated now or long ago.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from configs.sweep_spec import DatasetSpec

log = logging.getLogger(__name__)


def generation_config(game: str, types: str | None, spec: DatasetSpec):
    from games.pmp.generate import GenerationConfig

    params = {"types": tuple(types.split(","))} if types else {}
    return GenerationConfig(game=game, game_params=params, n=spec.n, domain=spec.domain, seed=spec.seed, dt=spec.dt)


def dataset_dir(workdir: Path, game: str, types: str | None, spec: DatasetSpec) -> Path:
    fingerprint = generation_config(game, types, spec).fingerprint()[:12]
    types_part = f"-{types.replace(',', '_')}" if types else ""
    return Path(workdir) / "data" / f"{game}{types_part}-{spec.domain}-s{spec.seed}-n{spec.n}-{fingerprint}"


def ensure_dataset(workdir: Path, game: str, types: str | None, spec: DatasetSpec, jobs: int = 1) -> Path:
    """The finished dataset directory of ``spec`` (generated now, or continued, if it is not finished)."""
    from games.pmp.generate import generate

    out = dataset_dir(workdir, game, types, spec)
    done = (out / "manifest.json").is_file()
    if not done:
        log.info("ground truth: generating %s (%d starts, %d jobs)", out.name, spec.n, jobs)
    generate(generation_config(game, types, spec), out, jobs=jobs, progress=False)
    return out


def trajectory_seconds(path: Path) -> list[float]:
    """Solver seconds of each converged trajectory, in trajectory order (what a method pays per trajectory)."""
    from games.pmp.dataset import read_manifest

    manifest = read_manifest(Path(path))
    seconds: dict[int, float] = {}
    for sidecar in sorted((Path(path) / "shards").glob("shard-*.json")):
        for outcome in json.loads(sidecar.read_text())["outcomes"]:
            if outcome.get("converged"):
                seconds[int(outcome["traj_id"])] = float(outcome["seconds"])
    if not seconds:
        raise ValueError(f"data: {path} records no solver seconds per start (counts: {manifest.get('counts')})")
    return [seconds[k] for k in sorted(seconds)]
