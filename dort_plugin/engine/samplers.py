"""Sampler plumbing of the runner: building a registered sampler and skipping for resumes.

The samplers themselves (``DefaultSampler``, ``CBGSSampler``) live in
:mod:`dort_plugin.datasets.samplers`; their order depends only on (seed, epoch, rank), so skipping
the indices already consumed resumes an epoch exactly.
"""
from __future__ import annotations

from torch.utils.data import Sampler

from dort_plugin.registry import DATASETS


def build_sampler(cfg: dict, dataset, seed: int, rank: int, world_size: int):
    cfg = dict(cfg)
    return DATASETS.build(cfg, default_args=dict(dataset=dataset, seed=seed, rank=rank,
                                                 world_size=world_size))


class SkipSampler(Sampler):
    """Forwards a sampler, dropping its first ``skip`` indices once (set before an epoch).

    With ``tag_epoch`` it yields ``(epoch, index)`` pairs, ``epoch`` from the last ``set_epoch``:
    :class:`~dort_plugin.engine.seeding.SeededDataset` seeds each item by the epoch it comes with,
    so persistent loader workers, whose copy of the dataset never sees ``set_epoch``, still draw
    each epoch's own augmentations.
    """

    def __init__(self, sampler, tag_epoch: bool = False):
        self.sampler = sampler
        self.skip = 0
        self.tag_epoch = bool(tag_epoch)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)
        if hasattr(self.sampler, "set_epoch"):
            self.sampler.set_epoch(epoch)

    def __iter__(self):
        skip, self.skip = self.skip, 0
        epoch = self.epoch
        for i, index in enumerate(self.sampler):
            if i >= skip:
                yield (epoch, index) if self.tag_epoch else index

    def __len__(self):
        return len(self.sampler)
