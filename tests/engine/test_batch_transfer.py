"""A worker's batch crosses to the training process unchanged, its small tensors inside the pickle."""
import pickle
from multiprocessing.reduction import ForkingPickler

import numpy as np
import torch
import torch.multiprocessing  # noqa: F401  (registers the tensor reductions with ForkingPickler)
from torch.utils.data import DataLoader, Dataset

from dort_plugin.engine.batch_transfer import MAX_BYTES_BY_VALUE, WorkerCollate, _Batch, _by_value, _ByValue


def sample(i: int) -> dict:
    g = torch.Generator().manual_seed(i)
    return dict(img=torch.randint(0, 255, (2, 6, 3, 64, 96), dtype=torch.uint8, generator=g),  # 221 kB
                ida=torch.randn(2, 6, 3, 3, generator=g, dtype=torch.float64),
                frame_valid=torch.tensor([True, i % 2 == 0]),
                gt_labels=torch.arange(i + 3),
                half=torch.randn(4, generator=g).to(torch.bfloat16),
                metas=dict(token=f"s{i}", size=(64, 96), lidar=np.arange(5.0) * i))


def collate(samples: list) -> dict:
    batch = {k: torch.stack([s[k] for s in samples]) for k in ("img", "ida", "frame_valid", "half")}
    batch["gt_labels"] = [s["gt_labels"] for s in samples]
    batch["metas"] = [s["metas"] for s in samples]
    return batch


class Samples(Dataset):
    def __len__(self):
        return 6

    def __getitem__(self, i):
        return sample(i)


def assert_same_batch(a, b):
    assert type(a) is type(b)
    if isinstance(a, torch.Tensor):
        assert a.dtype == b.dtype and a.shape == b.shape and torch.equal(a, b)
    elif isinstance(a, dict):
        assert list(a) == list(b)
        for k in a:
            assert_same_batch(a[k], b[k])
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            assert_same_batch(x, y)
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b)
    else:
        assert a == b


def test_small_tensors_go_by_value_large_ones_and_bfloat16_stay_tensors():
    batch = collate([sample(0), sample(1)])
    wrapped = _by_value(batch, MAX_BYTES_BY_VALUE)
    assert isinstance(wrapped["ida"], _ByValue) and isinstance(wrapped["frame_valid"], _ByValue)
    assert all(isinstance(t, _ByValue) for t in wrapped["gt_labels"])
    assert isinstance(wrapped["img"], torch.Tensor)      # 442 kB: shared memory
    assert isinstance(wrapped["half"], torch.Tensor)     # numpy has no bfloat16
    assert wrapped["metas"][1]["lidar"] is batch["metas"][1]["lidar"]  # numpy and the rest: as they are
    # A view of a large storage would send all of it by value: it stays a tensor.
    assert isinstance(_by_value(batch["img"][0, 0, 0, 0, :2], MAX_BYTES_BY_VALUE), torch.Tensor)


def test_the_pickled_batch_unpickles_as_the_batch_itself():
    batch = collate([sample(0), sample(1)])
    for dumps in (pickle.dumps, lambda x: bytes(ForkingPickler.dumps(x))):
        data = dumps(_Batch(batch, MAX_BYTES_BY_VALUE))
        back = pickle.loads(data)
        assert_same_batch(back, batch)
        back["ida"][0, 0, 0, 0, 0] = 7.0         # writable, its own memory
        assert batch["ida"][0, 0, 0, 0, 0] != 7.0
    # The small tensors' bytes travel inside the pickle (ForkingPickler puts tensors in shared memory).
    inside = len(ForkingPickler.dumps(_Batch(batch, MAX_BYTES_BY_VALUE)))
    shared = len(ForkingPickler.dumps(batch))
    assert inside - shared > batch["ida"].numel() * 8 * 0.9


def test_a_worker_batch_equals_the_batch_collated_in_process():
    """Through a real loader worker: every dtype, shape, value and nested entry arrives unchanged;
    without workers the collate returns the batch as it is."""
    expected = [collate([sample(i) for i in idx]) for idx in ((0, 1), (2, 3), (4, 5))]
    plain = WorkerCollate(collate)
    assert_same_batch(plain([sample(0), sample(1)]), expected[0])
    loader = DataLoader(Samples(), batch_size=2, num_workers=1, collate_fn=plain)
    received = list(loader)
    assert len(received) == 3
    for got, want in zip(received, expected):
        assert_same_batch(got, want)


def test_default_collate_when_the_dataset_has_none():
    loader = DataLoader([torch.tensor([i, i + 1]) for i in range(4)], batch_size=2, num_workers=1,
                        collate_fn=WorkerCollate(None))
    got = list(loader)
    assert [g.tolist() for g in got] == [[[0, 1], [1, 2]], [[2, 3], [3, 4]]]
