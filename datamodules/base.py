"""Step-driven data: the batch of a step is a pure function of (step, the datamodule's RNG state).

Lightning's loaders only yield empty step tokens; the real batch is built in ``on_after_batch_transfer``,
on the device the token arrived on, from what the learner says it needs at the current global step
(``learner.batch_keys(step)``) and the config's schedules. All randomness comes from one
``torch.Generator`` on that device whose state is saved in the checkpoint (``state_dict``), so a run
resumed from a checkpoint draws exactly the batches an uninterrupted run draws. Validation batches are
fixed at construction and never touch that generator.

A subclass implements :meth:`StepDataModule.training_batch` and :meth:`StepDataModule.validation_points`.
"""

from __future__ import annotations

import pytorch_lightning as pl
import torch
from torch.utils.data import DataLoader, Dataset


class _StepTokens(Dataset):
    """``length`` empty tokens (sized, so the progress bar knows the run's length)."""

    def __init__(self, length: int):
        self.length = length

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> torch.Tensor:
        return torch.zeros(())


class StepDataModule(pl.LightningDataModule):
    def __init__(self, config):
        super().__init__()
        self.config = config
        self._generator: torch.Generator | None = None
        self._pending_state: dict | None = None
        self._validation_cache: dict = {}

    # ------------------------------------------------------------------- subclass hooks
    # training_batch(keys, step, generator, device) -> dict: the batch entries `keys` of `step`;
    # validation_points() -> dict: fixed validation entries ("trajectories", "collocation"), on the CPU.

    # --------------------------------------------------------------------------- RNG
    def generator(self, device: torch.device) -> torch.Generator:
        """The sampling generator on ``device``: seeded from ``trainer.seed`` or restored from a checkpoint."""
        if self._generator is None or self._generator.device != torch.device(device):
            self._generator = torch.Generator(device=device)
            self._generator.manual_seed(self.config.trainer.seed)
            if self._pending_state is not None:
                if self._pending_state["device"] != self._generator.device.type:
                    raise ValueError(f"resume: the checkpoint's sampler ran on {self._pending_state['device']}, this "
                                     f"run on {self._generator.device.type}; resume on the same kind of device")
                self._generator.set_state(self._pending_state["generator_state"])
                self._pending_state = None
        return self._generator

    def state_dict(self) -> dict:
        if self._generator is None:
            return dict(self._pending_state or {})
        return {"generator_state": self._generator.get_state(), "device": self._generator.device.type}

    def load_state_dict(self, state: dict) -> None:
        self._generator = None
        self._pending_state = dict(state) if state else None

    # ----------------------------------------------------------------------- loaders
    def train_dataloader(self) -> DataLoader:
        return DataLoader(_StepTokens(self.config.trainer.max_steps), batch_size=None)

    def val_dataloader(self) -> DataLoader:
        return DataLoader(_StepTokens(1), batch_size=None)

    def on_after_batch_transfer(self, batch, dataloader_idx: int):
        device = batch.device
        if self.trainer.training:
            step = self.trainer.global_step
            keys = self.trainer.lightning_module.batch_keys(step)
            return self.training_batch(keys, step, self.generator(device), device)
        return self.validation_batch(device)

    def validation_batch(self, device: torch.device) -> dict:
        if device not in self._validation_cache:
            self._validation_cache[device] = _to(self.validation_points(), device)
        return self._validation_cache[device]


def _to(tree, device):
    if isinstance(tree, dict):
        return {k: _to(v, device) for k, v in tree.items()}
    return tree.to(device)
