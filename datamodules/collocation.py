"""Collocation points: uniform in a state box times the expanding time-to-go window, drawn on the device.

``sample_collocation`` draws ``n`` points in one tensor operation (no Python loop over points): states
uniform in ``[lower, upper]``, time to go uniform in ``[0, window * horizon]``, and the last
``n_terminal`` rows pinned at time to go 0 (the terminal time ``t = T``; the reference pins 1 000).
The window fraction comes from :class:`configs.schedules.TimeWindow` at the current step.
"""

from __future__ import annotations

import torch


def sample_collocation(n: int, n_terminal: int, lower: torch.Tensor, upper: torch.Tensor, horizon: float,
                       window: float, generator: torch.Generator) -> dict[str, torch.Tensor]:
    """``time_to_go[n]`` and ``x[n, dim]`` on ``lower``'s device and dtype; ``lower``, ``upper`` ``[dim]``."""
    uniform = torch.rand(n, 1 + lower.shape[0], generator=generator, device=lower.device, dtype=lower.dtype)
    time_to_go = uniform[:, 0] * (window * horizon)
    if n_terminal:
        time_to_go[n - n_terminal:] = 0.0
    return {"time_to_go": time_to_go, "x": lower + uniform[:, 1:] * (upper - lower)}


def sample_rows(points: dict[str, torch.Tensor], n: int | None, generator: torch.Generator) -> dict[str, torch.Tensor]:
    """``n`` rows of ``points`` drawn uniformly with replacement (all rows, in order, when ``n`` is None)."""
    if n is None:
        return points
    first = next(iter(points.values()))
    index = torch.randint(0, first.shape[0], (n,), generator=generator, device=first.device)
    return {k: v[index] for k, v in points.items()}
