"""NearestCenterAssigner (DORT's proposal-to-target assignment) against hand-computed matches."""
import pytest
import torch

from dort_plugin.registry import TASK_UTILS


def box(x, y, vx=0.0):
    return [x, y, 0.0, 4.0, 2.0, 1.5, 0.0, vx, 0.0]


def test_nearest_same_class_ground_truth_within_the_distance(device):
    assigner = TASK_UTILS.build(dict(type="NearestCenterAssigner", max_distance=2.0))
    gt = [torch.tensor([box(0, 0, 1.0), box(1, 0, 2.0), box(10, 0, 3.0)], device=device),
          torch.tensor([box(5, 5, 4.0)], device=device)]
    gt_labels = [torch.tensor([0, 1, 0], device=device), torch.tensor([0], device=device)]
    boxes = torch.tensor([box(0.9, 0), box(0.9, 0), box(10, 1.9), box(10, 2.1), box(5, 5)], device=device)
    labels = torch.tensor([0, 1, 0, 0, 1], device=device)
    batch_idx = torch.tensor([0, 0, 0, 0, 1], device=device)
    targets, matched = assigner.assign(boxes, labels, batch_idx, gt, gt_labels)
    # Row 0: class 0 -> (0, 0) at 0.9 m, not the nearer (1, 0) of class 1; row 1: class 1 -> (1, 0);
    # row 2: 1.9 m from (10, 0); row 3: 2.1 m, too far; row 4: sample 1 has no class-1 box.
    assert matched.tolist() == [True, True, True, False, False]
    assert targets[:3, 7].tolist() == [1.0, 2.0, 3.0]
    assert torch.equal(targets[3:], torch.zeros(2, 9, device=device))


def test_empty_inputs_and_bad_distance(device):
    assigner = TASK_UTILS.build(dict(type="NearestCenterAssigner"))
    empty = torch.zeros(0, dtype=torch.long, device=device)
    targets, matched = assigner.assign(torch.zeros(0, 9, device=device), empty, empty,
                                       [torch.zeros(0, 9, device=device)], [torch.zeros(0, device=device)])
    assert targets.shape == (0, 9) and matched.shape == (0,)
    with pytest.raises(ValueError, match="max_distance"):
        TASK_UTILS.build(dict(type="NearestCenterAssigner", max_distance=0.0))


def test_class_aware_radii(device):
    # Class 0 matches within 3 m, class 1 within 1 m: the same 2 m offset matches only class 0.
    assigner = TASK_UTILS.build(dict(type="NearestCenterAssigner", max_distance=(3.0, 1.0)))
    gt = [torch.tensor([box(0, 0), box(20, 0)], device=device)]
    gt_labels = [torch.tensor([0, 1], device=device)]
    boxes = torch.tensor([box(2, 0), box(22, 0), box(20.5, 0)], device=device)
    batch_idx = torch.zeros(3, dtype=torch.long, device=device)
    targets, matched = assigner.assign(boxes, torch.tensor([0, 1, 1], device=device), batch_idx, gt, gt_labels)
    assert matched.tolist() == [True, False, True]
    with pytest.raises(ValueError, match="radii for class index 2"):
        assigner.assign(boxes, torch.tensor([0, 1, 2], device=device), batch_idx, gt,
                        [torch.tensor([0, 2], device=device)])
    with pytest.raises(ValueError, match="max_distance"):
        TASK_UTILS.build(dict(type="NearestCenterAssigner", max_distance=(1.0, -1.0)))
