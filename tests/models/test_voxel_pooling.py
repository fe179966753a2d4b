"""voxel_pool (index_add) equals a naive per-point loop, and passes gradients."""
import math

import torch

from dort_plugin.models.view_transformers import voxel_pool

XB, YB, ZB = (-4.0, 4.0, 0.5), (-3.0, 3.0, 0.75), (-2.0, 2.0, 4.0)


def loop_reference(points, feats):
    b, p, c = feats.shape
    nx, ny = 16, 8
    out = torch.zeros(b, c, ny, nx, dtype=feats.dtype)
    for bi in range(b):
        for pi in range(p):
            x, y, z = points[bi, pi].tolist()
            ix, iy = math.floor((x - XB[0]) / XB[2]), math.floor((y - YB[0]) / YB[2])
            if 0 <= ix < nx and 0 <= iy < ny and ZB[0] <= z < ZB[1]:
                out[bi, :, iy, ix] += feats[bi, pi]
    return out


def test_equals_loop_reference():
    g = torch.Generator().manual_seed(0)
    points = torch.rand(2, 400, 3, generator=g, dtype=torch.float64) \
        * torch.tensor([10.0, 8.0, 6.0], dtype=torch.float64) \
        - torch.tensor([5.0, 4.0, 3.0], dtype=torch.float64)  # some points fall outside on each axis
    feats = torch.randn(2, 400, 5, generator=g, dtype=torch.float64)
    out = voxel_pool(points, feats, XB, YB, ZB)
    ref = loop_reference(points, feats)
    assert out.shape == (2, 5, 8, 16)
    assert torch.allclose(out, ref)
    assert ref.abs().sum() > 0 and (ref == 0).any()  # both kept and dropped points occur


def test_hand_placed_points_and_gradient():
    points = torch.tensor([[[0.1, 0.1, 0.0], [0.4, 0.7, 1.0], [-3.9, 2.9, -1.9], [4.0, 0.0, 0.0]]])
    feats = torch.tensor([[[1.0], [2.0], [5.0], [7.0]]], requires_grad=True)
    out = voxel_pool(points, feats, XB, YB, ZB)
    # x=0.1 -> column 8, y=0.1 -> row 4; x=0.4 -> column 8, y=0.7 -> row 4; corner cell (0, 7).
    assert out[0, 0, 4, 8] == 3.0 and out[0, 0, 7, 0] == 5.0
    assert out.sum() == 8.0  # x=4.0 lies on the open upper bound: dropped
    out.sum().backward()
    assert feats.grad.flatten().tolist() == [1.0, 1.0, 1.0, 0.0]


def masked_pool(points, feats):
    """The masked-copy formulation voxel_pool replaced: its values and gradients, bit for bit."""
    b, p, c = feats.shape
    nx, ny = 16, 8
    ix = torch.floor((points[..., 0] - XB[0]) / XB[2]).long()
    iy = torch.floor((points[..., 1] - YB[0]) / YB[2]).long()
    keep = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny) & (points[..., 2] >= ZB[0]) & (points[..., 2] < ZB[1])
    flat = (torch.arange(b, device=points.device)[:, None].expand(b, p) * ny + iy) * nx + ix
    out = feats.new_zeros(b * ny * nx, c).index_add_(0, flat[keep], feats[keep])
    return out.view(b, ny, nx, c).permute(0, 3, 1, 2)


def test_same_bits_as_the_masked_copy_forward_and_backward(device):
    g = torch.Generator().manual_seed(1)
    points = (torch.rand(2, 3000, 3, generator=g) * torch.tensor([10.0, 8.0, 6.0]) - torch.tensor([5.0, 4.0, 3.0]))
    feats = torch.randn(2, 3000, 7, generator=g)
    grad = torch.randn(2, 7, 8, 16, generator=g)
    points, feats, grad = points.to(device), feats.to(device).requires_grad_(), grad.to(device)
    out = voxel_pool(points, feats, XB, YB, ZB)
    (got,) = torch.autograd.grad(out, feats, grad)
    ref = masked_pool(points, feats)
    (expected,) = torch.autograd.grad(ref, feats, grad)
    if device.type == "cpu":  # CUDA's index_add_ sums in no fixed order
        assert torch.equal(out, ref) and torch.equal(got, expected)
    else:
        assert torch.allclose(out, ref, atol=1e-5) and torch.allclose(got, expected)
    assert (expected == 0).any() and (expected != 0).any()  # dropped and kept points both occur
