"""The shared greedy NMS pass against the textbook dense loop on random overlaps."""
import numpy as np
import torch

from dort_plugin.structures.nms import greedy_keep, greedy_suppress


def dense_greedy(overlap: np.ndarray) -> np.ndarray:
    """NMS by definition: walk the boxes by score, keep one unless a kept better box overlaps it."""
    keep = np.zeros(len(overlap), dtype=bool)
    for i in range(len(overlap)):
        keep[i] = not any(keep[k] and overlap[k, i] for k in range(i))
    return keep


def test_greedy_suppress_equals_the_definition_on_random_overlaps():
    rng = np.random.default_rng(0)
    for k, density in [(1, 0.5), (7, 0.3), (40, 0.1), (40, 0.6)]:
        overlap = rng.random((k, k)) < density  # need not be symmetric: row i is what box i suppresses
        assert np.array_equal(greedy_suppress(torch.from_numpy(overlap)).numpy(), dense_greedy(overlap))


def test_a_suppressed_box_suppresses_nothing():
    # 0 suppresses 1, 1 would suppress 2: 2 survives because 1 was dropped.
    keep = greedy_keep(3, np.array([0, 1]), np.array([1, 2]))
    assert keep.tolist() == [True, False, True]
    assert greedy_keep(0, np.zeros(0, int), np.zeros(0, int)).shape == (0,)
