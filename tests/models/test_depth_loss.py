"""Depth targets (min-pooled, one-hot bins) and the BCE depth loss against hand computations."""
import math

import torch

from dort_plugin.models.view_transformers import depth_loss, depth_targets

DBOUND = (2.0, 6.0, 0.5)  # 8 bins


def test_targets_min_pool_and_bins(device):
    gt = torch.zeros(1, 4, 4, device=device)
    gt[0, 0, 1], gt[0, 1, 0] = 5.3, 7.0  # cell (0, 0): nearest 5.3 -> bin floor(3.3 / 0.5) = 6
    gt[0, 2, 3] = 9.0  # cell (1, 1): beyond dmax -> no target
    gt[0, 3, 0] = 2.0  # cell (1, 0): exactly dmin -> bin 0
    t = depth_targets(gt, stride=2, dbound=DBOUND)
    assert t.shape == (1, 2, 2, 8)
    assert t[0, 0, 0].tolist() == [0, 0, 0, 0, 0, 0, 1, 0]
    assert t[0, 1, 0].tolist() == [1, 0, 0, 0, 0, 0, 0, 0]
    assert t[0, 1, 1].sum() == 0 and t[0, 0, 1].sum() == 0


def test_loss_matches_hand_bce(device):
    gt = torch.zeros(1, 2, 4, device=device)
    gt[0, 0, 0] = 3.2  # cell (0, 0): bin 2; cell (0, 1): no depth
    depth = torch.full((1, 8, 1, 2), 1 / 8, device=device)
    depth[0, :, 0, 0] = torch.tensor([0.1, 0.1, 0.3, 0.1, 0.1, 0.1, 0.1, 0.1], device=device)
    loss = depth_loss(depth, gt, stride=2, dbound=DBOUND)
    expected = -(math.log(0.3) + 7 * math.log(0.9))  # one foreground cell
    assert math.isclose(loss.item(), expected, rel_tol=1e-5)


def test_loss_without_lidar_is_zero_and_differentiable(device):
    depth = torch.full((1, 8, 1, 2), 1 / 8, requires_grad=True, device=device)
    loss = depth_loss(depth, torch.zeros(1, 2, 4, device=device), stride=2, dbound=DBOUND)
    loss.backward()
    assert loss.item() == 0.0 and depth.grad is not None
