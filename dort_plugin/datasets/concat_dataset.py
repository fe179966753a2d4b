"""``ConcatDataset``: several datasets read as one, as mmengine's ``ConcatDataset``.

Index ``i`` runs through the datasets in order (the first ``len(datasets[0])`` indices are the
first dataset's samples, and so on). What a sample becomes is its own dataset's business (its
pipeline, its root); the batch layout (``collate_fn``) is the first dataset's. Use it to train on
more scenes than one root holds, e.g. DORT's refinement on the detector's training scenes plus
scenes the detector never saw::

    train_dataloader = dict(dataset=dict(type='ConcatDataset', datasets=[
        dict(type='NuScenesDataset', root='data/synthetic', ...),
        dict(type='NuScenesDataset', root='data/synthetic_extra', ...)]))

Sample tokens must be unique across the datasets: per-sample caches (DORT's detector cache) and
the evaluation key samples by token.
"""
from __future__ import annotations

import bisect
import itertools

from dort_plugin.registry import DATASETS


@DATASETS.register_module()
class ConcatDataset:
    """The datasets of ``datasets`` one after another.

    Args:
        datasets: dataset configs (``DATASETS``) or built datasets, at least one.

    Raises:
        ValueError: no dataset, or a sample token present in two of them.
    """

    def __init__(self, datasets):
        if not datasets:
            raise ValueError("ConcatDataset: datasets is empty; give at least one dataset config")
        self.datasets = [DATASETS.build(d) if isinstance(d, dict) else d for d in datasets]
        self.cumulative_sizes = list(itertools.accumulate(len(d) for d in self.datasets))
        self.collate_fn = getattr(self.datasets[0], "collate_fn", None)
        self._check_unique_tokens()

    def _check_unique_tokens(self) -> None:
        seen = {}
        for i, dataset in enumerate(self.datasets):
            for info in getattr(dataset, "infos", ()):
                first = seen.setdefault(info["token"], i)
                if first != i:
                    raise ValueError(f"ConcatDataset: sample token {info['token']} is in datasets {first} "
                                     f"({_describe(self.datasets[first])}) and {i} ({_describe(dataset)}); "
                                     "tokens must be unique (generate the extra data with another seed)")

    @property
    def infos(self) -> list:
        """The sample infos of every dataset, in index order."""
        return [info for d in self.datasets for info in d.infos]

    def set_epoch(self, epoch: int) -> None:
        for dataset in self.datasets:
            if hasattr(dataset, "set_epoch"):
                dataset.set_epoch(epoch)

    def __len__(self) -> int:
        return self.cumulative_sizes[-1]

    def locate(self, idx: int) -> tuple:
        """``(dataset index, index inside it)`` of sample ``idx`` (negative indices count from the end)."""
        if idx < 0:
            idx += len(self)
        if not 0 <= idx < len(self):
            raise IndexError(f"ConcatDataset: index {idx} out of range for {len(self)} samples")
        which = bisect.bisect_right(self.cumulative_sizes, idx)
        return which, idx - (self.cumulative_sizes[which - 1] if which else 0)

    def __getitem__(self, idx: int):
        which, inner = self.locate(idx)
        return self.datasets[which][inner]


def _describe(dataset) -> str:
    root, split = getattr(dataset, "root", None), getattr(dataset, "split", None)
    return f"{type(dataset).__name__} root={root} split={split}" if root is not None else type(dataset).__name__
