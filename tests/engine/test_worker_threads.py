"""Loader workers run opencv on one thread, so they do not oversubscribe the training cores."""
import cv2
import torch
from torch.utils.data import DataLoader, Dataset

from dort_plugin.engine.seeding import limit_worker_threads


class ThreadCounts(Dataset):
    def __len__(self):
        return 2

    def __getitem__(self, index):
        return torch.tensor([cv2.getNumThreads(), torch.get_num_threads()])


def test_worker_init_limits_opencv_to_one_thread():
    before = cv2.getNumThreads()
    cv2.setNumThreads(4)  # what a worker inherits on a 4-core machine
    try:
        plain = DataLoader(ThreadCounts(), batch_size=2, num_workers=1)
        assert next(iter(plain))[:, 0].tolist() == [4, 4]
        limited = DataLoader(ThreadCounts(), batch_size=2, num_workers=1, worker_init_fn=limit_worker_threads)
        assert next(iter(limited)).tolist() == [[1, 1], [1, 1]]
    finally:
        cv2.setNumThreads(before)
