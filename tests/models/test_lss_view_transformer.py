"""LSS geometry: frustum points vs hand-computed unprojection, lift, and splat into BEV cells."""
import math

import pytest
import torch

from dort_plugin.models.view_transformers import LSSViewTransformer, camera_params, depth_bin_centers, frustum_points
from dort_plugin.structures.camera import project_points

K = torch.tensor([[100.0, 0.0, 32.0], [0.0, 100.0, 16.0], [0.0, 0.0, 1.0]])
# Camera looking along the reference +x axis (camera z -> ref x, camera x -> ref -y, camera y -> ref -z).
CAM2REF = torch.tensor([[0.0, 0.0, 1.0, 1.5], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 1.6], [0.0, 0.0, 0.0, 1.0]])


def test_bin_centres(device):
    assert depth_bin_centers((2.0, 4.0, 0.5), device).tolist() == [2.25, 2.75, 3.25, 3.75]


def test_frustum_points_hand_computed(device):
    ida = torch.tensor([[0.5, 0.0, -2.0], [0.0, 0.5, 0.0], [0.0, 0.0, 1.0]])  # resize + crop
    # Computed on ``device``, compared with the hand computation on the CPU.
    pts = frustum_points(K.to(device), ida.to(device), CAM2REF.to(device), (2, 4), 8, (2.0, 4.0, 0.5)).cpu()
    assert pts.shape == (4, 2, 4, 3)
    # Bin 1 (d = 2.75), cell (i=1, j=2): augmented pixel (20, 12) -> original ((20 + 2) / 0.5, 12 / 0.5).
    u, v, d = 44.0, 24.0, 2.75
    cam = torch.tensor([(u - 32.0) * d / 100.0, (v - 16.0) * d / 100.0, d])
    expected = CAM2REF[:3, :3] @ cam + CAM2REF[:3, 3]
    assert torch.allclose(pts[1, 1, 2], expected, atol=1e-5)
    # Round trip through the shared projection: every point lands on its cell centre at its depth.
    uv, depth, _ = (x.cpu() for x in project_points(pts.reshape(-1, 3).to(device), K.to(device), CAM2REF.to(device),
                                                     ida.to(device)))
    d_grid, v_grid, u_grid = torch.meshgrid(depth_bin_centers((2.0, 4.0, 0.5)), torch.tensor([4.0, 12.0]),
                                            torch.tensor([4.0, 12.0, 20.0, 28.0]), indexing="ij")
    assert torch.allclose(uv, torch.stack([u_grid, v_grid], -1).reshape(-1, 2), atol=1e-3)
    assert torch.allclose(depth, d_grid.reshape(-1), atol=1e-5)


def make_vt(**kw):
    cfg = dict(in_channels=8, mid_channels=8, context_channels=4, dbound=(2.0, 10.0, 1.0),
               xbound=(-8.0, 8.0, 1.0), ybound=(-8.0, 8.0, 1.0), zbound=(-5.0, 5.0, 10.0), stride=8)
    cfg.update(kw)
    return LSSViewTransformer(**cfg)


def test_lift_shapes_and_softmax(device):
    vt = make_vt().to(device)
    feats = torch.randn(2, 3, 8, 2, 4).to(device)
    k = K.to(device).expand(2, 3, 3, 3)
    ida = torch.eye(3, device=device).expand(2, 3, 3, 3)
    c2r = CAM2REF.to(device).expand(2, 3, 4, 4)
    out = vt.lift(feats, k, ida, c2r, torch.eye(4, device=device).expand(2, 1, 4, 4))
    assert out["depth"].shape == (2, 3, 8, 2, 4) and out["context"].shape == (2, 3, 4, 2, 4)
    assert torch.allclose(out["depth"].sum(2), torch.ones(2, 3, 2, 4, device=device))
    assert camera_params(k, ida, c2r, torch.eye(4, device=device)).shape == (2, 3, 31)


def test_splat_places_a_planted_feature_in_its_bev_cell(device):
    vt = make_vt().to(device)
    depth = torch.zeros(1, 1, 8, 2, 4, device=device)
    depth[0, 0, 3, 1, 2] = 1.0  # bin 3 -> 5.5 m, cell (1, 2) -> pixel (20, 12)
    context = torch.zeros(1, 1, 4, 2, 4, device=device)
    context[0, 0, :, 1, 2] = torch.tensor([1.0, 2.0, 3.0, 4.0], device=device)
    # Exact on CUDA too: the other frustum points add zeros, in whatever order.
    bev = vt.splat(depth, context, K[None, None].to(device), torch.eye(3, device=device)[None, None],
                   CAM2REF[None, None].to(device))
    # Camera point ((20-32)*5.5/100, (12-16)*5.5/100, 5.5) -> ref (1.5 + 5.5, 0.66, 1.6 + 0.22).
    ix, iy = math.floor(7.0 + 8.0), math.floor(0.66 + 8.0)
    assert bev.shape == (1, 4, 16, 16)
    assert bev[0, :, iy, ix].tolist() == [1.0, 2.0, 3.0, 4.0]
    assert bev.abs().sum() == 10.0


def test_ego_motion_alignment_shifts_bev_by_the_motion(device):
    """A past frame seen from a reference frame 2 m behind lands 2 cells further back (static world)."""
    vt = make_vt().to(device)
    g = torch.Generator().manual_seed(1)
    depth = torch.rand(1, 1, 8, 2, 4, generator=g).softmax(2).to(device)
    context = torch.rand(1, 1, 4, 2, 4, generator=g).to(device)
    args = (K[None, None].to(device), torch.eye(3, device=device)[None, None])
    ref2cur = torch.eye(4)
    ref2cur[0, 3] = -2.0  # the past reference frame sits 2 m behind the current one
    cur = vt.splat(depth, context, *args, CAM2REF[None, None].to(device))
    past = vt.splat(depth, context, *args, (ref2cur @ CAM2REF)[None, None].to(device))
    assert torch.allclose(past[..., :-2], cur[..., 2:], atol=1e-5)
    assert cur.abs().sum() > 0


def test_bad_stride_rejected():
    with pytest.raises(ValueError, match=r"depth_gt is 15x32: expected the image size 16x32"):
        make_vt().loss(torch.rand(1, 8, 2, 4), torch.zeros(1, 15, 32))


def test_aspp_keeps_the_depth_net_shapes_and_reaches_far_context(device):
    vt = make_vt(with_aspp=True).to(device).eval()
    cam = camera_params(K, torch.eye(3), CAM2REF, torch.eye(4))[None].expand(1, 31).to(device)
    x = torch.zeros(1, 8, 12, 20, device=device)
    base, _ = vt.depth_net(x, cam)
    x[..., 0, 0] = 5.0  # a change at one corner shows 6+ cells away only through the dilated convs
    moved, _ = vt.depth_net(x, cam)
    assert base.shape == (1, 8, 12, 20)
    assert not torch.allclose(base[..., 11, 19], moved[..., 11, 19])
