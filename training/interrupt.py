"""SIGINT (Ctrl-C) and SIGTERM during :func:`training.fit.fit`: stop with a checkpoint to resume from.

Inside the training loop the first signal lets the step in progress finish, saves ``last.ckpt`` in the
run's checkpoint directory at that step boundary (the moment Lightning's own periodic checkpoints are
taken, so resuming from it is exact) and raises :class:`TrainingInterrupted`. Outside the loop (reading
data, exporting), or on a second signal, it raises at once, naming the newest checkpoint already on disk.

Lightning's own SIGTERM handling is replaced while the loop runs: it saves nothing and ends in a
``SystemExit`` without a code, which a scheduler reads as success.
"""

from __future__ import annotations

import logging
import signal
from pathlib import Path

import pytorch_lightning as pl

log = logging.getLogger(__name__)

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class TrainingInterrupted(BaseException):
    """Training stopped by ``signum``; ``checkpoint`` (None if none exists yet) is where it can resume.

    A ``BaseException``, like ``KeyboardInterrupt``, so that no ``except Exception`` swallows it."""

    def __init__(self, signum: int, checkpoint: Path | None, step: int | None):
        self.signum, self.checkpoint, self.step = signum, checkpoint, step
        where = "before training started" if step is None else f"at step {step}"
        super().__init__(f"{signal.Signals(signum).name} {where}")

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class StopOnSignal(pl.Callback):
    """Install with :meth:`install` before any work, :meth:`restore` after; add to the Trainer's callbacks."""

    def __init__(self, checkpoint_dir: Path | None, fallback: Path | None = None):
        self.checkpoint_dir, self.fallback = checkpoint_dir, fallback
        self.signum: int | None = None
        self.in_loop = False
        self.step: int | None = None
        self._saved: Path | None = None  # the checkpoint written at the step boundary after a signal
        self._previous: dict = {}

    def install(self) -> None:
        for signum in SIGNALS:
            self._previous.setdefault(signum, signal.signal(signum, self._handle))

    def restore(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous = {}

    def newest_checkpoint(self) -> Path | None:
        """The run's newest checkpoint on disk, else the one it resumed from (None for a fresh run)."""
        directory = self.checkpoint_dir
        files = list(Path(directory).glob("*.ckpt")) if directory is not None and Path(directory).is_dir() else []
        return max(files, key=lambda p: p.stat().st_mtime) if files else self.fallback

    def _handle(self, signum, frame) -> None:
        first = self.signum is None
        self.signum = signum
        if self.in_loop and first:
            log.warning("received %s: stopping after the step in progress", signal.Signals(signum).name)
            return
        raise TrainingInterrupted(signum, self.newest_checkpoint(), self.step)

    def on_train_start(self, trainer, module) -> None:
        self.in_loop = True
        self.step = trainer.global_step
        for signum in SIGNALS:  # Lightning registered its SIGTERM handler on top of ours; put ours back
            signal.signal(signum, self._handle)

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx) -> None:
        self.step = trainer.global_step
        if self.signum is not None and self._saved is None:
            self._saved = Path(self.checkpoint_dir) / "last.ckpt"
            trainer.save_checkpoint(self._saved)
        # the stop itself waits for the next hook: Lightning logs this step's metrics after this hook returns,
        # and a run resumed from the checkpoint starts at the next step, so every step is logged exactly once

    def on_train_batch_start(self, trainer, module, batch, batch_idx) -> None:
        self._stop()

    def on_train_end(self, trainer, module) -> None:
        self._stop()
        self.in_loop = False

    def _stop(self) -> None:
        if self._saved is not None:
            self.in_loop = False
            raise TrainingInterrupted(self.signum, self._saved, self.step)

    def on_exception(self, trainer, module, exception) -> None:
        self.in_loop = False
