"""Depth targets (min-pooled, one-hot bins) and the BCE depth loss against hand computations."""
import math

import pytest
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


def test_view_transformer_loss_takes_depth_per_pixel_or_per_feature_cell(device):
    """LSSViewTransformer.loss min-pools a per-pixel depth_gt itself, and takes one the loader
    pooled already (PointsToDepthTargets(downsample=stride)) as it is: the same loss, bit for bit."""
    from dort_plugin.models.view_transformers import LSSViewTransformer
    vt = LSSViewTransformer(in_channels=8, context_channels=4, stride=4, dbound=(2.0, 6.0, 0.5),
                            xbound=(-4, 4, 1), ybound=(-4, 4, 1), zbound=(-2, 2, 4)).to(device)
    g = torch.Generator().manual_seed(0)
    full = torch.zeros(2, 3, 8, 12)
    full[..., ::3, ::2] = torch.rand(2, 3, 3, 6, generator=g) * 5 + 1.5   # some cells empty, some out of range
    full = full.to(device)
    pooled = torch.where(full > 0, full, torch.full_like(full, float("inf")))
    pooled = pooled.view(2, 3, 2, 4, 3, 4).permute(0, 1, 2, 4, 3, 5).flatten(-2).amin(-1)
    pooled = torch.where(torch.isfinite(pooled), pooled, torch.zeros_like(pooled))
    depth = torch.rand(2, 3, 8, 2, 3, generator=g).softmax(dim=2).to(device)
    per_pixel, per_cell = vt.loss(depth, full), vt.loss(depth, pooled)
    assert per_pixel.item() > 0 and torch.equal(per_pixel, per_cell)
    with pytest.raises(ValueError, match=r"depth_gt is 4x6: expected the image size 8x12 or .* 2x3 cells"):
        vt.loss(depth, full[..., :4, :6])
