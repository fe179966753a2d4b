"""How a collated batch crosses from a loader worker to the training process.

torch's ``DataLoader`` pickles a worker's batch with ``ForkingPickler``, which moves each tensor's
storage into a shared-memory segment of its own and hands its file descriptor over a socket: about
0.5 ms per tensor in the receiving process, whatever its size. A detector's batch is a few large
tensors (the images) and a dozen small ones (cameras, poses, depth targets, boxes), and the small
ones made most of the 7-9 ms the training process spent receiving a batch (docs/results.md,
"Small tensors by value"). :class:`WorkerCollate` sends the tensors of at most ``max_bytes``
inside the pickle instead, as numpy arrays, and the receiving side rebuilds them as tensors: the
batch is the same (dtypes, shapes and values), only its transport changes.
"""
from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import default_collate, get_worker_info

# Below about 100 kB a tensor costs less inside the pickle than in shared memory. Measured on the
# 2-core development machine, per tensor received: 0.16-0.34 ms against 0.48-0.54 ms for 1-64 kB,
# 0.96 against 0.59 ms at 256 kB.
MAX_BYTES_BY_VALUE = 64 * 1024


def _tensor_from_array(array: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(array)


class _ByValue:
    """A small CPU tensor that pickles as its numpy array and unpickles as a tensor again."""

    __slots__ = ("tensor",)

    def __init__(self, tensor: torch.Tensor):
        self.tensor = tensor

    def __reduce__(self):
        return _tensor_from_array, (self.tensor.numpy(),)


def _by_value(obj, max_bytes: int):
    """``obj`` with each small tensor in its dicts, lists and tuples wrapped in :class:`_ByValue`."""
    if isinstance(obj, torch.Tensor):
        # The storage's size, not the view's: a small view of a large storage stays in shared memory.
        small = obj.device.type == "cpu" and obj.untyped_storage().nbytes() <= max_bytes
        # numpy has no bfloat16.
        return _ByValue(obj) if small and obj.dtype != torch.bfloat16 and not obj.requires_grad else obj
    if isinstance(obj, dict):
        return {k: _by_value(v, max_bytes) for k, v in obj.items()}
    if type(obj) in (list, tuple):  # not their subclasses (named tuples), which pass as they are
        return type(obj)(_by_value(v, max_bytes) for v in obj)
    return obj


def _identity(obj):
    return obj


class _Batch:
    """A worker's batch on its way to the training process; it unpickles as the batch itself."""

    __slots__ = ("batch", "max_bytes")

    def __init__(self, batch, max_bytes: int):
        self.batch, self.max_bytes = batch, max_bytes

    def __reduce__(self):
        return _identity, (_by_value(self.batch, self.max_bytes),)


class WorkerCollate:
    """A loader's ``collate_fn`` whose batches cross from a worker with their small tensors by value.

    In the training process (``num_workers=0``) it returns the collated batch as it is.

    Args:
        collate_fn: the collation (``None``: torch's ``default_collate``).
        max_bytes: tensors whose storage holds at most this many bytes go inside the pickle.
    """

    def __init__(self, collate_fn=None, max_bytes: int = MAX_BYTES_BY_VALUE):
        self.collate_fn = collate_fn or default_collate
        self.max_bytes = int(max_bytes)

    def __call__(self, samples):
        batch = self.collate_fn(samples)
        return _Batch(batch, self.max_bytes) if get_worker_info() is not None else batch
