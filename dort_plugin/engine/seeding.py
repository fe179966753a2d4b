"""Seeding, and per-sample data randomness that makes resuming mid-epoch exact.

Data augmentation draws from the global numpy / python / torch generators. If those streams ran
on across samples, a run resumed at iteration k would see different augmentations than the
uninterrupted run (worker processes restart, prefetching consumed draws). ``SeededDataset`` seeds
the generators from ``(seed, epoch, index)`` around every ``__getitem__`` instead, so the sample
is a pure function of those three numbers, in the main process or in any worker. The epoch comes
with the index (``SkipSampler(tag_epoch=True)`` yields ``(epoch, index)``), so loader workers kept
from one epoch to the next draw the new epoch's augmentations without being told.
"""
from __future__ import annotations

import random

import numpy as np
import torch
from torch.utils.data import Dataset


def set_random_seed(seed: int, deterministic: bool = False) -> None:
    """Seed python, numpy and torch (all devices)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    if deterministic:
        torch.use_deterministic_algorithms(True, warn_only=True)


def sample_seed(seed: int, epoch: int, index: int) -> int:
    """A 32-bit seed unique to (seed, epoch, index) (numpy's SeedSequence mixes the three)."""
    return int(np.random.SeedSequence([seed % 2**32, epoch, index]).generate_state(1)[0])


class SeededDataset(Dataset):
    """Wraps a dataset so that each item's randomness depends only on (seed, epoch, index).

    The caller's generator states are saved and restored around the item, so loading data never
    perturbs the model's own random stream (dropout, noise in proposals).
    """

    def __init__(self, dataset, seed: int):
        self.dataset = dataset
        self.seed = seed
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch
        if hasattr(self.dataset, "set_epoch"):
            self.dataset.set_epoch(epoch)

    def __len__(self):
        return len(self.dataset)

    def __getattr__(self, name):  # expose the wrapped dataset's attributes (infos, metainfo, ...)
        if name == "dataset":
            raise AttributeError(name)
        return getattr(self.dataset, name)

    def __getitem__(self, key):
        """``dataset[index]`` seeded by ``(seed, epoch, index)``; ``key`` is ``index`` (the epoch of
        the last :meth:`set_epoch`) or an ``(epoch, index)`` pair."""
        epoch, index = key if isinstance(key, tuple) else (self.epoch, key)
        s = sample_seed(self.seed, int(epoch), int(index))
        py_state, np_state = random.getstate(), np.random.get_state()
        with torch.random.fork_rng(devices=[]):
            random.seed(s)
            np.random.seed(s)
            torch.manual_seed(s)
            try:
                return self.dataset[index]
            finally:
                random.setstate(py_state)
                np.random.set_state(np_state)
