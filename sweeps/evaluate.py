"""A trial's evaluation: its run's model on one ground-truth set, logged to the run, metrics returned.

The same :func:`evaluation.run.evaluate_models` as ``nashlab evaluate``, so a trial's numbers and a
later ``nashlab evaluate`` of the same run and test set are the same numbers under the same names. With a
sweep's ``nash_gap`` the trial's model is also measured for its Nash gap (``nashlab evaluate --nash-gap``),
and :func:`worse_player` makes the players' gaps one score a study can rank on.
"""

from __future__ import annotations

import re
from pathlib import Path

from configs.sweep_spec import NASH_GAP_OBJECTIVES

#: the statistics of a player's gap that :func:`worse_player` combines (``nash_gap_<p>_<stat>``): a sweep's
#: Nash-gap objectives
NASH_GAP_STATS = tuple(name.removeprefix("nash_gap_") for name in NASH_GAP_OBJECTIVES)


def worse_player(metrics: dict) -> dict[str, float]:
    """``nash_gap_<stat>``: the largest of the players' ``nash_gap_<p>_<stat>`` for each of :data:`NASH_GAP_STATS`
    found in ``metrics`` (a policy pair is only as near an equilibrium as the player with most to gain by
    deviating); empty where the gap was not measured."""
    out = {}
    for stat in NASH_GAP_STATS:
        values = [float(v) for k, v in metrics.items() if re.fullmatch(rf"nash_gap_\d+_{stat}", k)]
        if values:
            out[f"nash_gap_{stat}"] = max(values)
    return out


def evaluate_run(run_id: str, test_dir: Path, *, label: str, tracking_uri: str, workdir: Path,
                 device: str = "cpu", collision_free: bool = False, limit: int | None = None,
                 nash_gap=None) -> dict[str, float]:
    """Closed-loop safety and ground-truth errors of ``run_id`` on ``test_dir`` (flat ``{metric: value}``), and
    with ``nash_gap`` (a :class:`configs.sweep_spec.NashGapSpec`) its Nash gap, per player and
    :func:`worse_player`'s."""
    from evaluation.pipeline import NashGapSettings
    from evaluation.run import evaluate_models, load_models
    from evaluation.testset import load_test_set, select

    models = load_models([run_id], tracking_uri=tracking_uri, device=device)
    test = select(load_test_set(test_dir, label=label), collision_free, limit)
    gap = None if nash_gap is None else NashGapSettings(n=nash_gap.n, seed=nash_gap.seed,
                                                        iterations=nash_gap.iterations)
    (result,) = evaluate_models(models, [test], workdir=workdir, tracking_uri=tracking_uri, figure=False,
                                nash_gap=gap)
    metrics = {k: float(v) for k, v in result.evaluation.summary["metrics"].items()
               if isinstance(v, int | float) and not isinstance(v, bool)}
    return {**metrics, **worse_player(metrics)}
