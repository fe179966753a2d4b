"""Samplers for training and testing: ``DefaultSampler`` and class-balanced ``CBGSSampler``.

Both are DDP-aware and hold no state besides the epoch. The index order of an epoch is a pure
function of ``(seed, epoch)``, identical on every rank; it is padded to a multiple of
``world_size`` by repeating its head (so every rank draws the same number of samples) and rank
``r`` takes positions ``r, r + world_size, ...``, so the shards are disjoint apart from the
padding. A resumed run continues an epoch by skipping the samples already consumed
(``dort_plugin.engine.samplers.SkipSampler``, the one resume mechanism).

Samplers register in ``DATASETS`` (the engine builds them with ``dataset``, ``seed``, ``rank`` and
``world_size``).
"""
from __future__ import annotations

import numpy as np
from torch.utils.data import Sampler

from dort_plugin.datasets.classes import CLASSES
from dort_plugin.registry import DATASETS
from dort_plugin.utils.dist import get_rank, get_world_size


class _ShardedSampler(Sampler):
    """Sharding and epochs shared by the samplers; subclasses give the epoch order."""

    def __init__(self, dataset, seed: int = 0, rank: int | None = None, world_size: int | None = None):
        self.dataset = dataset
        self.seed = int(seed)
        self.rank = get_rank() if rank is None else int(rank)
        self.world_size = get_world_size() if world_size is None else int(world_size)
        if not 0 <= self.rank < self.world_size:
            raise ValueError(f"{type(self).__name__}: rank {self.rank} outside world_size {self.world_size}")
        self.epoch = 0

    def epoch_indices(self, epoch: int) -> np.ndarray:
        """All dataset indices of an epoch, in order, before sharding (identical on all ranks)."""
        raise NotImplementedError

    def _generator(self, epoch: int) -> np.random.Generator:
        return np.random.default_rng([self.seed % 2**32, epoch])

    def _num_total(self) -> int:
        raise NotImplementedError

    def __len__(self) -> int:
        """Indices this rank yields per epoch."""
        return -(-self._num_total() // self.world_size)

    def __iter__(self):
        indices = self.epoch_indices(self.epoch)
        per_rank = len(self)
        total = per_rank * self.world_size
        if len(indices) and total > len(indices):
            indices = np.resize(indices, total)  # repeats the head: equal shard lengths for DDP
        for index in indices[self.rank:total:self.world_size]:
            yield int(index)

    def set_epoch(self, epoch: int) -> None:
        """Select the epoch whose order the next iteration yields."""
        self.epoch = int(epoch)


@DATASETS.register_module()
class DefaultSampler(_ShardedSampler):
    """Every sample once per epoch, shuffled by ``(seed, epoch)`` if ``shuffle``.

    Args:
        dataset: anything with ``len``.
        shuffle: random order per epoch (else ``0..len-1``).
        seed: the shuffle seed, the same on every rank.
        rank, world_size: this process's shard (default: from ``torch.distributed``).
    """

    def __init__(self, dataset, shuffle: bool = True, seed: int = 0, rank: int | None = None,
                 world_size: int | None = None):
        super().__init__(dataset, seed, rank, world_size)
        self.shuffle = bool(shuffle)

    def _num_total(self) -> int:
        return len(self.dataset)

    def epoch_indices(self, epoch: int) -> np.ndarray:
        n = len(self.dataset)
        return self._generator(epoch).permutation(n) if self.shuffle else np.arange(n)


def sample_class_sets(dataset) -> list:
    """The set of class indices annotated in each sample (from ``dataset.infos[i]['ann']['labels']``)."""
    try:
        return [set(np.asarray(info["ann"]["labels"], dtype=np.int64).reshape(-1).tolist())
                for info in dataset.infos]
    except (AttributeError, KeyError) as e:
        raise ValueError("CBGSSampler needs dataset.infos with ann.labels (docs/internals.md)") from e


@DATASETS.register_module()
class CBGSSampler(_ShardedSampler):
    """Class-balanced grouping and sampling (Zhu et al. 2019), as BEVDet/BEVDepth use it.

    For each class ``c`` with ``n_c`` samples containing it (a sample counts once per class it
    contains; ``S = sum_c n_c``), draw ``floor(n_c * (1/K) / (n_c / S)) = floor(S / K)`` samples
    with replacement from those ``n_c`` samples, ``K`` being the number of present classes. Every
    class thus gets the same number of draws; samples with rare classes repeat and samples without
    annotations drop out. The draws are redone each epoch from ``(seed, epoch)`` and shuffled.

    Args:
        dataset: with ``infos`` (docs/internals.md sample infos).
        seed: the seed, the same on every rank.
        rank, world_size: this process's shard (default: from ``torch.distributed``).
        classes: class indices to balance over (default: all ten).
        shuffle: shuffle the concatenated draws (else grouped by class).
    """

    def __init__(self, dataset, seed: int = 0, rank: int | None = None, world_size: int | None = None,
                 classes=None, shuffle: bool = True):
        super().__init__(dataset, seed, rank, world_size)
        wanted = range(len(CLASSES)) if classes is None else [int(c) for c in classes]
        sets = sample_class_sets(dataset)
        self.class_samples = {c: np.array([i for i, s in enumerate(sets) if c in s], dtype=np.int64)
                              for c in wanted}
        self.class_samples = {c: v for c, v in self.class_samples.items() if len(v)}
        if not self.class_samples:
            raise ValueError("CBGSSampler: no sample of the dataset holds an annotation of the balanced classes")
        self.shuffle = bool(shuffle)
        total = sum(len(v) for v in self.class_samples.values())
        self.draws_per_class = total // len(self.class_samples)

    def _num_total(self) -> int:
        return self.draws_per_class * len(self.class_samples)

    def epoch_indices(self, epoch: int) -> np.ndarray:
        rng = self._generator(epoch)
        draws = np.concatenate([rng.choice(v, self.draws_per_class, replace=True)
                                for v in self.class_samples.values()])
        return rng.permutation(draws) if self.shuffle else draws
