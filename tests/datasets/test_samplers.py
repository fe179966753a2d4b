"""DefaultSampler and CBGSSampler: balance, determinism, DDP shards, exact mid-epoch resume."""
from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from dort_plugin.datasets.samplers import CBGSSampler, DefaultSampler
from dort_plugin.engine.samplers import SkipSampler
from dort_plugin.registry import DATASETS


class InfoDataset:
    """Stands in for NuScenesDataset: only ``infos`` with ``ann.labels`` and ``len``."""

    def __init__(self, labels_per_sample):
        self.infos = [{"ann": {"labels": np.asarray(labels, dtype=np.int64)}} for labels in labels_per_sample]

    def __len__(self):
        return len(self.infos)


def skewed_dataset(n=400, seed=0) -> InfoDataset:
    """Cars in most samples, pedestrians in some, traffic cones in few, some samples empty."""
    rng = np.random.default_rng(seed)
    labels = []
    for _ in range(n):
        s = []
        if rng.uniform() < 0.9:
            s += [0] * int(rng.integers(1, 5))
        if rng.uniform() < 0.3:
            s.append(8)
        if rng.uniform() < 0.05:
            s.append(9)
        labels.append(s)
    return InfoDataset(labels)


def class_draws(dataset, indices) -> Counter:
    """How many drawn samples contain each class."""
    return Counter(c for i in indices for c in set(dataset.infos[i]["ann"]["labels"].tolist()))


def test_cbgs_equalises_class_frequencies():
    ds = skewed_dataset()
    before = class_draws(ds, range(len(ds)))
    sampler = CBGSSampler(ds, seed=3, rank=0, world_size=1)
    indices = list(sampler)
    after = class_draws(ds, indices)
    assert max(before.values()) / min(before.values()) > 10      # cars vs cones: very skewed
    assert max(after.values()) / min(after.values()) < 3         # balanced draws (cars co-occur)
    total = sum(before.values())
    assert len(indices) == (total // 3) * 3                      # S // K draws for each of K = 3 classes
    # The rare class's samples repeat; samples without annotations are never drawn.
    empty = {i for i in range(len(ds)) if len(ds.infos[i]["ann"]["labels"]) == 0}
    assert empty and not empty & set(indices)
    assert after[9] >= total // 3


def test_cbgs_is_deterministic_for_a_seed_and_changes_with_epoch():
    ds = skewed_dataset()
    a = list(CBGSSampler(ds, seed=5, rank=0, world_size=1))
    b = list(CBGSSampler(ds, seed=5, rank=0, world_size=1))
    c = list(CBGSSampler(ds, seed=6, rank=0, world_size=1))
    s = CBGSSampler(ds, seed=5, rank=0, world_size=1)
    s.set_epoch(1)
    assert a == b and a != c and list(s) != a


@pytest.mark.parametrize("cls,kwargs", [(CBGSSampler, {}), (DefaultSampler, {"shuffle": True})])
def test_shards_are_disjoint_and_cover_the_epoch(cls, kwargs):
    ds = skewed_dataset(n=101)
    world = 4
    full = cls(ds, seed=1, rank=0, world_size=1, **kwargs).epoch_indices(0)
    shards = [list(cls(ds, seed=1, rank=r, world_size=world, **kwargs)) for r in range(world)]
    assert len({len(s) for s in shards}) == 1                     # equal lengths for DDP
    positions = [list(range(r, len(shards[0]) * world, world)) for r in range(world)]
    taken = sorted(p for ps in positions for p in ps)
    assert taken == list(range(len(shards[0]) * world))          # each epoch position exactly once
    padded = np.resize(full, len(shards[0]) * world)
    for r in range(world):
        assert shards[r] == padded[positions[r]].tolist()
    pad = len(shards[0]) * world - len(full)
    assert 0 <= pad < world


@pytest.mark.parametrize("cls", [CBGSSampler, DefaultSampler])
def test_skipping_the_consumed_indices_resumes_mid_epoch(cls):
    """The one resume mechanism: an epoch's order is a function of (seed, epoch, rank), so the
    runner's SkipSampler dropping the indices already consumed continues the epoch exactly."""
    ds = skewed_dataset(n=60)
    ref = cls(ds, seed=11, rank=1, world_size=2)
    ref.set_epoch(2)
    expected = list(ref)
    assert list(ref) == expected                                # iterating again: the same epoch
    resumed = SkipSampler(cls(ds, seed=11, rank=1, world_size=2))
    resumed.set_epoch(2)
    resumed.skip = 7
    assert expected[:7] + list(resumed) == expected
    assert list(resumed) == expected                            # the skip applies to one pass only
    resumed.set_epoch(3)
    assert list(resumed) != expected and len(list(resumed)) == len(expected)


def test_default_sampler_orders():
    ds = InfoDataset([[0]] * 10)
    assert list(DefaultSampler(ds, shuffle=False, rank=0, world_size=1)) == list(range(10))
    shuffled = list(DefaultSampler(ds, shuffle=True, seed=0, rank=0, world_size=1))
    assert sorted(shuffled) == list(range(10)) and shuffled != list(range(10))
    assert list(DefaultSampler(ds, shuffle=False, rank=2, world_size=3)) == [2, 5, 8, 1]  # padded with the head
    assert list(DefaultSampler(ds, shuffle=False, rank=1, world_size=3)) == [1, 4, 7, 0]


def test_samplers_build_from_the_registry_as_the_engine_does():
    ds = skewed_dataset(n=20)
    s = DATASETS.build(dict(type="CBGSSampler"), default_args=dict(dataset=ds, seed=0, rank=0, world_size=1))
    assert isinstance(s, CBGSSampler) and len(list(s)) == len(s)


def test_bad_inputs():
    with pytest.raises(ValueError, match="rank 2 outside world_size 2"):
        DefaultSampler(InfoDataset([[0]]), rank=2, world_size=2)
    with pytest.raises(ValueError, match="no sample"):
        CBGSSampler(InfoDataset([[], []]), rank=0, world_size=1)
    with pytest.raises(ValueError, match="infos"):
        CBGSSampler(list(range(3)), rank=0, world_size=1)
