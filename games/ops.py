"""Array operations that work on numpy arrays and torch tensors alike.

The game maths is written once against these helpers so that the same formulas serve the
Pontryagin solver (numpy, float64, per collocation node) and the learners (torch, autograd,
any device). torch is imported lazily: the ground-truth workers never pay for it.
"""

from __future__ import annotations

import functools

import numpy as np


def _is_torch(a) -> bool:
    return type(a).__module__.startswith("torch")


def namespace(a):
    """numpy or torch, whichever owns ``a``."""
    if _is_torch(a):
        import torch

        return torch
    return np


@functools.cache
def expit():
    """scipy's ``expit`` (the numpy sigmoid), imported on first use (scipy stays out of ``import games``) and
    then returned from the cache (an import statement per collocation pass costs a module look-up each time)."""
    from scipy.special import expit

    return expit


def sigmoid(z):
    if _is_torch(z):
        import torch

        return torch.sigmoid(z)
    return expit()(z)


def clip(a, lo, hi):
    if _is_torch(a):
        import torch

        return torch.clamp(a, lo, hi)
    return np.clip(a, lo, hi)


def stack(arrays, axis=-1):
    if _is_torch(arrays[0]):
        import torch

        return torch.stack(list(arrays), dim=axis)
    if all(type(a) is np.float64 for a in arrays):  # scalars (a game's terms at one state): the same array, sooner
        return np.array(arrays, dtype=np.float64)
    return np.stack(arrays, axis=axis)


def cat(arrays, axis=-1):
    if _is_torch(arrays[0]):
        import torch

        return torch.cat(list(arrays), dim=axis)
    return np.concatenate(arrays, axis=axis)


def where(cond, a, b):
    return namespace(cond).where(cond, a, b)


def as_like(value, like):
    """A constant array with ``like``'s dtype and device."""
    if _is_torch(like):
        import torch

        return torch.as_tensor(value, dtype=like.dtype, device=like.device)
    return np.asarray(value, dtype=like.dtype)


def indicator(cond, like):
    """1.0 where ``cond`` holds, else 0.0, in ``like``'s dtype."""
    if _is_torch(cond):
        return cond.to(like.dtype)
    return cond.astype(like.dtype)
