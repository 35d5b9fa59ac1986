"""Step-driven data: the batch of a step is a pure function of (step, the datamodule's RNG state).

Lightning's loaders only yield empty step tokens; the real batch is built in ``on_after_batch_transfer``,
on the device the token arrived on, from what the learner says it needs at the current global step
(``learner.batch_keys(step)``) and the config's schedules. All randomness comes from one
``torch.Generator`` on that device whose state is saved in the checkpoint (``state_dict``), so a run
resumed from a checkpoint draws exactly the batches an uninterrupted run draws. Validation batches are
fixed at construction and never touch that generator.

With ``data.adaptive`` set, part of each step's collocation points come from a pool scored by the learner's
residual (:mod:`datamodules.adaptive`); the learner hands its scorer to :meth:`training_batch`
(``learner.collocation_scores``), and the pool, with the step it was built at, is saved in the checkpoint
beside the generator's state.

A subclass implements :meth:`StepDataModule.training_batch`, :meth:`StepDataModule.uniform_collocation` and
:meth:`StepDataModule.validation_points`.
"""

from __future__ import annotations

import pytorch_lightning as pl
import torch
from torch.utils.data import DataLoader, Dataset

from datamodules.adaptive import AdaptivePool, mixed_collocation

#: the key of the adaptive pool in the datamodule's checkpoint state
POOL_KEY = "adaptive_pool"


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
        adaptive = config.data.adaptive
        self.pool = AdaptivePool(adaptive) if adaptive is not None else None

    # ------------------------------------------------------------------- subclass hooks
    # training_batch(keys, step, generator, device, scorer=None) -> dict: the batch entries `keys` of `step`
    #     (collocation through self.collocation, which needs `scorer` when data.adaptive is set);
    # uniform_collocation(n, n_terminal, window, generator, device) -> dict: n uniform points of the window,
    #     the last n_terminal at the terminal time;
    # validation_points() -> dict: fixed validation entries ("trajectories", "collocation"), on the CPU.

    def collocation(self, step: int, generator: torch.Generator, device: torch.device, scorer=None) -> dict:
        """The collocation points of ``step``: uniform, or partly from the adaptive pool (``data.adaptive``)."""
        data = self.config.data
        window = data.time_window.value_at(step)

        def uniform(n, n_terminal, g):
            return self.uniform_collocation(n, n_terminal, window, g, device)

        return mixed_collocation(data.adaptive, self.pool, data.collocation_points, data.terminal_points, step,
                                 window, uniform, scorer, generator, device)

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
            state = dict(self._pending_state or {})
        else:
            state = {"generator_state": self._generator.get_state(), "device": self._generator.device.type}
        if self.pool is not None:
            state[POOL_KEY] = self.pool.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        state = dict(state or {})
        pool = state.pop(POOL_KEY, {})
        if self.pool is not None:
            self.pool.load_state_dict(pool)
        elif pool:
            raise ValueError("resume: the checkpoint holds an adaptive collocation pool but this config has no "
                             "data.adaptive; resume with the config that wrote it")
        self._generator = None
        self._pending_state = state or None

    # ----------------------------------------------------------------------- loaders
    def train_dataloader(self) -> DataLoader:
        return DataLoader(_StepTokens(self.config.trainer.max_steps), batch_size=None)

    def val_dataloader(self) -> DataLoader:
        return DataLoader(_StepTokens(1), batch_size=None)

    def on_after_batch_transfer(self, batch, dataloader_idx: int):
        device = batch.device
        if self.trainer.training:
            learner = self.trainer.lightning_module
            step = learner.schedule_step  # the schedules' step (trainer.schedule_clock), the global one without
            return self.training_batch(learner.batch_keys(step), step, self.generator(device), device,
                                       scorer=learner.collocation_scores)
        return self.validation_batch(device)

    def validation_batch(self, device: torch.device) -> dict:
        if device not in self._validation_cache:
            self._validation_cache[device] = _to(self.validation_points(), device)
        return self._validation_cache[device]


def _to(tree, device):
    if isinstance(tree, dict):
        return {k: _to(v, device) for k, v in tree.items()}
    return tree.to(device)
