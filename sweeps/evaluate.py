"""A trial's evaluation: its run's model on one ground-truth set, logged to the run, metrics returned.

The same :func:`evaluation.run.evaluate_models` as ``nashlab evaluate``, so a trial's numbers and a
later ``nashlab evaluate`` of the same run and test set are the same numbers under the same names.
"""

from __future__ import annotations

from pathlib import Path


def evaluate_run(run_id: str, test_dir: Path, *, label: str, tracking_uri: str, workdir: Path,
                 device: str = "cpu", collision_free: bool = False, limit: int | None = None) -> dict[str, float]:
    """Closed-loop safety and ground-truth errors of ``run_id`` on ``test_dir`` (flat ``{metric: value}``)."""
    from evaluation.run import evaluate_models, load_models
    from evaluation.testset import load_test_set, select

    models = load_models([run_id], tracking_uri=tracking_uri, device=device)
    test = select(load_test_set(test_dir, label=label), collision_free, limit)
    (result,) = evaluate_models(models, [test], workdir=workdir, tracking_uri=tracking_uri, figure=False)
    return {k: float(v) for k, v in result.evaluation.summary["metrics"].items()
            if isinstance(v, int | float) and not isinstance(v, bool)}
