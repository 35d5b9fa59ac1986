"""One evaluation: a value model on a test set -> per-trajectory table, summary, arrays, MLflow logging.

Used by ``nashlab evaluate`` and by the report. Outputs of :func:`write_outputs` in ``DIR``:

* ``trajectories.csv``: one row per start: ``traj_id``, the start (the game's state names), ``collided``,
  ``collided_continuous``, ``gt_collided``, ``avoidable``, ``avoidable_continuous``, ``min_separation``
  (and ``min_distance`` for the narrow road), the model's and the actual closed-loop values at ``t = 0``,
  and where ground truth exists ``V1_gt_t0, V2_gt_t0, value_mae, value_t0_abs_error, control_mae``;
* ``summary.json``: model, test set, settings, rates with Wilson intervals, error statistics, timings;
* ``rollout.npz``: closed-loop ``t, x, value`` (actual), flags, and the ground truth's ``gt_t, gt_x,
  gt_value`` (float32), which the report's figures read back;
* ``trajectories.png`` (games with a ``projection``, Case 1) or ``distance.png`` (the others: the game's
  ``clearance`` over time, Case 2's centre distance), the single-model figure.

With :class:`NashGapSettings` (``nashlab evaluate --nash-gap``; off by default, it costs far more than the
rollout) also the Nash gap of :mod:`evaluation.nash_gap` on at most ``n`` of the starts (a random subset drawn
with ``seed`` when the test set has more): the flat metrics ``nash_gap_<p>_<stat>`` of
:func:`evaluation.nash_gap.summarise`, ``nash_gap_n_starts`` and ``nash_gap_seconds``; ``summary.json`` gains a
``nash_gap`` section (settings and the ``traj_id`` of the starts used) and ``trajectories.csv`` the columns
``nash_gap_<p>``, ``nash_gap_<p>_rel``, ``nash_gap_<p>_converged`` (empty for starts not in the subset).

Logged to a run (:func:`log_to_mlflow`) under the test set's key ``KEY`` (``LABEL-HASH``, see
:func:`evaluation.run.test_set_key`): metrics ``eval/KEY/<name>`` (the flat ``summary["metrics"]``), tags
``eval/KEY/label``, ``eval/KEY/test_path``, ``eval/KEY/test_hash``, ``eval/KEY/selection``, ``eval/game``,
``eval/types``, and the files above as artifacts under ``evaluation/KEY/``.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from evaluation import metrics as M
from evaluation.closed_loop import autograd_costates, rollout
from evaluation.models import LoadedModel
from evaluation.testset import TestSet

log = logging.getLogger(__name__)


#: every file :func:`write_outputs` may write into its directory
OUTPUT_FILES = ("trajectories.csv", "summary.json", "rollout.npz", "trajectories.png", "distance.png")


@dataclass(frozen=True)
class EvalSettings:
    """Closed-loop settings; the defaults are the reference's (docs/reference-protocol.md#evaluation and
    #narrow-road-evaluation)."""

    dt: float = 0.02
    steps: int | None = None  # round(horizon / dt): 150 for the 3 s games
    integrator: str = "semi_implicit"
    hold: bool = True
    value_rule: str = "reference"
    continuous: bool = True
    device: str = "cpu"
    # 1 = the feedback law; 0.1 reproduces the reference tanh script's hard-wired inverse scale for s = 1
    costate_gain: float = 1.0


@dataclass(frozen=True)
class NashGapSettings:
    """The Nash gap on at most ``n`` starts (all when the test set has no more; otherwise ``n`` drawn without
    replacement by ``numpy.random.default_rng(seed)``, kept in test-set order), ``iterations`` Adam iterations
    per best response. The closed loop's ``dt``, steps, integrator, gain and device are :class:`EvalSettings`'."""

    n: int = 100
    seed: int = 0
    iterations: int = 200

    def __post_init__(self):
        for name, value, low in (("n", self.n, 1), ("seed", self.seed, 0), ("iterations", self.iterations, 1)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
                what = "a positive integer" if low else "a non-negative integer"
                raise ValueError(f"--nash-gap-{name}: {value!r} must be {what}")

    def pick(self, n_starts: int) -> np.ndarray:
        """Indices (sorted) of the starts the gap is measured on."""
        if n_starts <= self.n:
            return np.arange(n_starts)
        return np.sort(np.random.default_rng(self.seed).choice(n_starts, self.n, replace=False))


@dataclass
class Evaluation:
    summary: dict
    table: pd.DataFrame
    arrays: dict


def _rate_metrics(prefix: str, rate: M.Rate | None) -> dict:
    if rate is None:
        return {}
    return {M.count_key(prefix): rate.count, f"{prefix}_rate": rate.rate, f"{prefix}_rate_lo": rate.lo,
            f"{prefix}_rate_hi": rate.hi}


def check_nash_gap(settings: EvalSettings, nash_gap: NashGapSettings | None, games=()) -> None:
    """Refuse closed-loop settings and games (of the test sets) the Nash gap cannot follow, before any rollout."""
    if nash_gap is None:
        return
    if not settings.hold:
        raise ValueError("--nash-gap: the best response holds each player's controls over a step; it has no "
                         "counterpart of --rk4-feedback (drop one of them)")
    for game in games:
        gamma = getattr(game, "gamma", None)
        if gamma is not None and not (math.isfinite(gamma) and gamma > 0):
            raise ValueError(f"--nash-gap: the test set's {game.name} game has the hard collision penalty (gamma = "
                             f"{gamma}), whose gradient a best response cannot follow; measure the gap on a test set "
                             "of the soft-penalty game (finite gamma)")


def _nash_gap(model: LoadedModel, test: TestSet, settings: EvalSettings, ng: NashGapSettings, table) -> tuple:
    """The flat metrics, the summary section and the seconds of the Nash gap; adds its columns to ``table``."""
    from evaluation.nash_gap import nash_gap, summarise

    index = ng.pick(len(test.starts))
    t0 = time.perf_counter()
    results = nash_gap(test.game, model.module, test.starts[index], horizon_steps=settings.steps, dt=settings.dt,
                       iterations=ng.iterations, integrator=settings.integrator, costate_gain=settings.costate_gain,
                       device=settings.device)
    seconds = time.perf_counter() - t0
    game = test.game if hasattr(test.game, "collides") else None  # br_collision_rate needs a collision test
    flat = {**summarise(results, game), "nash_gap_n_starts": int(len(index)), "nash_gap_seconds": seconds}
    for br in results:
        key = f"nash_gap_{br.player + 1}"
        for column, values in ((key, br.gap), (f"{key}_rel", br.relative), (f"{key}_converged", br.converged)):
            full = np.full(len(test.starts), np.nan)
            full[index] = values
            table[column] = full
    section = {**asdict(ng), "n_starts": int(len(index)), "traj_id": [int(i) for i in test.traj_id[index]],
               "gamma": getattr(test.game, "gamma", None), "value_rule": "left"}
    return flat, section, seconds


def evaluate(model: LoadedModel, test: TestSet, settings: EvalSettings = EvalSettings(),
             disjointness: dict | None = None, nash_gap: NashGapSettings | None = None) -> Evaluation:
    """Roll out every start of ``test`` under ``model`` and score it (see the module docstring); with
    ``nash_gap`` also measure the model's Nash gap."""
    check_nash_gap(settings, nash_gap, [test.game])
    game = test.game
    oracle = autograd_costates(model.module)
    t0 = time.perf_counter()
    roll = rollout(game, oracle, test.starts, dt=settings.dt, steps=settings.steps, integrator=settings.integrator,
                   hold=settings.hold, value_rule=settings.value_rule, device=settings.device,
                   costate_gain=settings.costate_gain).numpy()
    seconds = {"rollout": time.perf_counter() - t0}
    x = roll["x"]
    collided = M.collided_sampled(game, x)
    gt_x = test.gt["x"] if test.gt is not None else None
    gt_collided = M.collided_sampled(game, gt_x) if gt_x is not None else None
    rates = M.safety(collided, gt_collided)
    rates_c, cont = None, None
    if settings.continuous:
        cont = M.collided_continuous(game, x)
        rates_c = M.safety(cont, M.collided_continuous(game, gt_x) if gt_x is not None else None)
    sep = M.separation(game, x).min(axis=1)

    table = pd.DataFrame({"traj_id": test.traj_id})
    for k, name in enumerate(game.state_names):
        table[name] = test.starts[:, k]
    table["collided"] = collided
    table["collided_continuous"] = cont if cont is not None else np.nan
    table["gt_collided"] = gt_collided if gt_collided is not None else np.nan
    table["avoidable"] = rates["avoidable_flags"] if gt_collided is not None else np.nan
    table["avoidable_continuous"] = rates_c["avoidable_flags"] if rates_c and gt_collided is not None else np.nan
    table["min_separation"] = sep
    if hasattr(game, "distance"):
        table["min_distance"] = np.asarray(game.distance(x)).min(axis=1)
    for i in range(2):
        table[f"V{i + 1}_model_t0"] = roll["model_value"][:, 0, i]
        table[f"V{i + 1}_actual_t0"] = roll["value"][:, 0, i]

    flat = {"n_starts": int(len(test.starts)), **_rate_metrics("collision", rates["collision"]),
            **_rate_metrics("avoidable_collision", rates["avoidable"]),
            **_rate_metrics("gt_collision", rates["gt_collision"]),
            "min_separation": float(sep.min()), "rollout_seconds": seconds["rollout"]}
    if rates_c:
        flat.update(_rate_metrics("collision_continuous", rates_c["collision"]))
        flat.update(_rate_metrics("avoidable_collision_continuous", rates_c["avoidable"]))
    errors = None
    if test.gt is not None:
        t1 = time.perf_counter()
        errors = M.ground_truth_errors(game, oracle, test.gt)
        seconds["ground_truth_errors"] = time.perf_counter() - t1
        for i in range(2):
            table[f"V{i + 1}_gt_t0"] = test.gt["value"][:, 0, i]
        for key, values in errors["per_trajectory"].items():
            table[key] = values
        flat.update({k: v for k, v in errors.items() if isinstance(v, float)})
        flat.update({f"control_mae_{k}": v for k, v in errors["control_mae_by_name"].items()})
    gap_section = None
    if nash_gap is not None:
        gap_flat, gap_section, seconds["nash_gap"] = _nash_gap(model, test, settings, nash_gap, table)
        flat.update(gap_flat)

    info = model.info
    summary = {
        "model": _jsonable(info.describe()),
        "test": test.describe(),
        "settings": asdict(settings),
        "rates": {name: (r.as_dict() if r is not None else None) for name, r in
                  (("collision", rates["collision"]), ("avoidable_collision", rates["avoidable"]),
                   ("gt_collision", rates["gt_collision"]),
                   ("collision_continuous", rates_c["collision"] if rates_c else None),
                   ("avoidable_collision_continuous", rates_c["avoidable"] if rates_c else None))},
        "errors": None if errors is None else {k: v for k, v in errors.items() if k != "per_trajectory"},
        "metrics": flat,
        "disjointness": disjointness,
        "seconds": seconds,
    }
    if gap_section is not None:
        summary["nash_gap"] = gap_section
    arrays = {"t": roll["t"], "x": x.astype(np.float32), "value": roll["value"].astype(np.float32),
              "collided": collided, "avoidable": table["avoidable"].to_numpy(dtype=float)}
    if gt_x is not None:
        arrays.update(gt_t=test.gt["t"], gt_x=gt_x.astype(np.float32),
                      gt_value=np.asarray(test.gt["value"], dtype=np.float32), gt_collided=gt_collided)
    return Evaluation(summary=summary, table=table, arrays=arrays)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def check_output_dir(out: Path, field: str, is_ours, what: str) -> list[str]:
    """Refuse to write into ``out`` unless it is new, empty, or ``what`` (``is_ours(out)`` says so), so that no
    user's file is ever overwritten; returns the names ``out`` holds."""
    if not out.exists():
        return []
    if not out.is_dir():
        raise FileExistsError(f"{field}: {out} is a file; give a directory")
    held = sorted(p.name for p in out.iterdir())
    if held and not is_ours(out):
        shown = ", ".join(held[:3]) + (", ..." if len(held) > 3 else "")
        raise FileExistsError(f"{field}: {out} holds {shown}, not {what}; nothing is overwritten: give a new or "
                              "empty directory")
    return held


def write_outputs(evaluation: Evaluation, out, game, figure: bool = True) -> list[Path]:
    """Write the files of the module docstring into ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "trajectories.csv", out / "summary.json", out / "rollout.npz"]
    evaluation.table.to_csv(paths[0], index=False)
    paths[1].write_text(json.dumps(_jsonable(evaluation.summary), indent=2, sort_keys=True) + "\n")
    np.savez_compressed(paths[2], **evaluation.arrays)
    if figure:
        from evaluation.figures import single_model_figure

        title = evaluation.summary["model"].get("method") or Path(evaluation.summary["model"]["source"]).stem
        domain = game.domains.get(evaluation.summary["test"]["domain"] or "")
        path = single_model_figure(game, evaluation.arrays, title, out, domain)
        if path is not None:
            paths.append(path)
    return paths


def log_to_mlflow(evaluation: Evaluation, run_id: str, tracking_uri: str | None, paths: list[Path],
                  key: str) -> None:
    """Metrics, tags and artifacts of the module docstring on run ``run_id``, under the test set's ``key``."""
    from mlflow.entities import Metric, RunTag
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=tracking_uri)
    now = int(time.time() * 1000)
    metrics = [Metric(f"eval/{key}/{k}", float(v), now, 0) for k, v in evaluation.summary["metrics"].items()
               if isinstance(v, int | float) and math.isfinite(float(v))]
    test = evaluation.summary["test"]
    tags = [RunTag(f"eval/{key}/label", test["label"]), RunTag(f"eval/{key}/test_path", str(test["path"])),
            RunTag(f"eval/{key}/test_hash", str(test["content_hash"])), RunTag(f"eval/{key}/selection",
                                                                              test["selection"]),
            RunTag("eval/game", test["game"]), RunTag("eval/types", ",".join(test["types"]))]
    for i in range(0, len(metrics), 900):
        client.log_batch(run_id, metrics=metrics[i:i + 900], tags=tags if i == 0 else [])
    for path in paths:
        client.log_artifact(run_id, str(path), artifact_path=f"evaluation/{key}")
