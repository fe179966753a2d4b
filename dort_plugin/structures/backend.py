"""Array-backend dispatch: one geometry implementation serves numpy arrays and torch tensors.

numpy and torch share most function names (``stack``, ``where``, ``arctan2``, ``clip``, ...) and
torch accepts numpy's ``axis=`` keyword, so geometry code calls ``xp = namespace(x)`` and writes
``xp.<function>`` once. The few calls whose names differ are wrapped here.
"""
from __future__ import annotations

import numpy as np
import torch


def is_tensor(x) -> bool:
    """Whether ``x`` is a torch tensor."""
    return isinstance(x, torch.Tensor)


def namespace(*arrays):
    """The module (``torch`` or ``numpy``) to compute with: torch if any input is a tensor."""
    for a in arrays:  # a plain loop: this runs on every geometry call
        if isinstance(a, torch.Tensor):
            return torch
    return np


def to_numpy(x) -> np.ndarray:
    """``x`` (tensor on any device, numpy array or array-like) as a numpy array, detached."""
    return x.detach().cpu().numpy() if is_tensor(x) else np.asarray(x)


def as_like(x, ref):
    """``x`` converted to the array type, floating dtype and device of ``ref``.

    Args:
        x: array-like (list, numpy array or tensor).
        ref: numpy array or tensor whose type, dtype and device ``x`` takes.
    """
    if is_tensor(ref):
        return torch.as_tensor(x, dtype=ref.dtype, device=ref.device)
    return np.asarray(to_numpy(x), dtype=ref.dtype if ref.dtype.kind == "f" else np.float64)


def as_float(x):
    """``x`` as floats: tensors keep a float dtype (ints become float32), numpy becomes float64."""
    if is_tensor(x):
        return x if x.is_floating_point() else x.float()
    return np.asarray(x, dtype=np.float64)


def cast_like(x, ref):
    """``x`` (same array type as ``ref``) cast to ``ref``'s dtype (e.g. a bool mask to floats)."""
    return x.to(ref.dtype) if is_tensor(x) else x.astype(ref.dtype)


def arange_like(n: int, ref):
    """Integer indices ``0 .. n-1`` as an array of ``ref``'s type (and device)."""
    return torch.arange(n, device=ref.device) if is_tensor(ref) else np.arange(n)


def eps_for(x) -> float:
    """A length tolerance (metres) suited to the float precision of ``x``."""
    dtype = x.dtype
    if is_tensor(x):
        return 1e-9 if dtype == torch.float64 else 1e-4
    return 1e-9 if dtype == np.float64 else 1e-4


def nonzero_2d(mask):
    """Row and column indices ``(i, j)`` of the true entries of a 2D mask, in row-major order.

    For numpy, the flat indices of the raveled mask split by division: several times faster than
    ``np.nonzero`` on a 2D mask (the tracker does this on every frame).
    """
    if is_tensor(mask):
        return torch.where(mask)
    flat = mask.ravel().nonzero()[0]
    rows = flat // mask.shape[1]
    return rows, flat - rows * mask.shape[1]


def clamp_min(x, low: float):
    """``max(x, low)`` elementwise, numpy or torch (gradient 1 above ``low``, 0 below)."""
    return x.clamp_min(low) if is_tensor(x) else np.maximum(x, low)
