"""``--resume CKPT``: what a checkpoint must be before a run continues from it, and the run it belongs to.

A checkpoint is accepted only if it is a nashlab training checkpoint whose recorded config equals the
config of this command, except for :data:`RESUME_MAY_CHANGE` (fields that change logging, validation and
checkpoint cadence, never the weights; the wall-clock cap ``--max-time`` is not a config field and may
always change). Everything is checked from the file alone, before any MLflow run exists. The MLflow run a
checkpoint belongs to is recorded in it (``nashlab_run``, written by :class:`RecordRun`), so a resumed
run continues that same run: same id, metrics continuing at their steps.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import pytorch_lightning as pl

#: config fields a resumed run may change: they decide what is logged, validated and saved when, not the
#: batches, the loss or the optimiser (validation never touches the sampling generator)
RESUME_MAY_CHANGE = ("trainer.log_every_steps", "trainer.validate_every_steps", "trainer.checkpoint_every_steps",
                     "trainer.keep_checkpoints")
RUN_KEY = "nashlab_run"
_RUN_ID = re.compile(r"^[0-9a-f]{32}$")


@dataclass(frozen=True)
class ResumePoint:
    path: Path
    step: int
    max_steps: int
    run_id: str | None  # the MLflow run the checkpoint was written by (None: an untracked run)
    tracking_uri: str | None
    changed: tuple[str, ...] = ()  # allowed changes, "field: before -> now"

    @property
    def finished(self) -> bool:
        return self.step >= self.max_steps


def read_resume_point(path, config) -> ResumePoint:
    """The checkpoint at ``path`` checked against ``config``; a ``ValueError`` starting with ``--resume:``
    (``FileNotFoundError`` for a missing file) says what is wrong."""
    import torch

    from configs.loader import flatten, validate

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--resume: {path} does not exist")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises many kinds (pickle, zip, EOF) for a file that is not a checkpoint
        raise ValueError(f"--resume: {path} is not a training checkpoint ({type(exc).__name__}); pass a .ckpt "
                         "from <workdir>/checkpoints/<run id>/") from None
    recorded = checkpoint.get("hyper_parameters", {}).get("config") if isinstance(checkpoint, dict) else None
    if not isinstance(recorded, dict) or "global_step" not in checkpoint or "state_dict" not in checkpoint:
        raise ValueError(f"--resume: {path} is not a nashlab training checkpoint (no recorded config and step); "
                         "pass a .ckpt from <workdir>/checkpoints/<run id>/")
    try:
        before = flatten(validate(recorded))
    except ValueError as exc:
        raise ValueError(f"--resume: {path} records a config this nashlab cannot read ({exc})") from None
    now = flatten(config)
    differing = sorted(k for k in set(before) | set(now) if before.get(k) != now.get(k))
    changed = tuple(f"{k}: {before[k]} -> {now[k]}" for k in differing if k in RESUME_MAY_CHANGE)
    differing = [k for k in differing if k not in RESUME_MAY_CHANGE]
    if differing:
        shown = "; ".join(f"{k}: checkpoint {before.get(k, '(unset)')}, now {now.get(k, '(unset)')}"
                          for k in differing[:6])
        more = f" and {len(differing) - 6} more" if len(differing) > 6 else ""
        raise ValueError(f"--resume: {path} was trained with a different config ({shown}{more}); resume with the "
                         f"preset, --data and --set of the run that wrote it (only {', '.join(RESUME_MAY_CHANGE)} "
                         "and --max-time may change), or start a new run without --resume")
    run = checkpoint.get(RUN_KEY) or {}
    run_id = run.get("run_id")
    if run_id is None and _RUN_ID.match(path.parent.name):  # written before runs were recorded in checkpoints
        run_id = path.parent.name
    return ResumePoint(path.resolve(), int(checkpoint["global_step"]), config.trainer.max_steps, run_id,
                       run.get("tracking_uri"), changed)


class RecordRun(pl.Callback):
    """Writes the MLflow run (id and tracking URI) into every checkpoint, so ``--resume`` finds it."""

    def __init__(self, run_id: str, tracking_uri: str):
        self.run = {"run_id": run_id, "tracking_uri": tracking_uri}

    def on_save_checkpoint(self, trainer, module, checkpoint: dict) -> None:
        checkpoint[RUN_KEY] = dict(self.run)
