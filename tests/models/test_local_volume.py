"""LocalVolumeRoIExtractor: geometry against hand-computed projections."""
import math

import pytest
import torch
import torch.nn.functional as F

from dort_plugin.models.roi_extractors import LocalVolumeRoIExtractor, sample_lifted_frustum
from dort_plugin.models.roi_extractors.frustum_sampling import pool_lifted_frustum
from dort_plugin.models.roi_extractors.local_volume import temper_depth

STRIDE, H, W = 16, 224, 400
h, w = H // STRIDE, W // STRIDE
DBINS = (1.0, 41.0, 1.0)  # bin k stands for depth 1.5 + k
D = 40
C = 3


def test_sampling_equals_grid_sample_on_the_materialised_frustum(device):
    g = torch.Generator().manual_seed(0)
    depth = torch.rand(4, D, h, w, generator=g)
    context = torch.rand(4, C, h, w, generator=g)
    coords = torch.stack([torch.rand(500, generator=g) * (w + 2) - 1.5,
                          torch.rand(500, generator=g) * (h + 2) - 1.5,
                          torch.rand(500, generator=g) * (D + 2) - 1.5], -1)
    view = torch.randint(0, 4, (500,), generator=g)
    # Sampled on ``device``; the reference is computed on the CPU.
    ours = sample_lifted_frustum(depth.to(device), context.to(device), view.to(device), coords.to(device)).cpu()

    volume = depth[:, None] * context[:, :, None]                     # (V, C, D, h, w)
    grid = torch.stack([2 * coords[:, 0] / (w - 1) - 1, 2 * coords[:, 1] / (h - 1) - 1,
                        2 * coords[:, 2] / (D - 1) - 1], -1)
    ref = torch.stack([F.grid_sample(volume[view[i]][None], grid[i].view(1, 1, 1, 1, 3),
                                     align_corners=True, padding_mode="zeros").view(C)
                       for i in range(500)])
    assert torch.allclose(ours, ref, atol=1e-6)


def test_pooled_bags_are_the_weighted_sums_of_the_samples_with_their_gradients(device):
    """``pool_lifted_frustum`` (one fused embedding_bag) against the materialised frustum sampled by
    ``grid_sample``, weighted and summed per bag by ``index_add``: values and both gradients."""
    g = torch.Generator().manual_seed(1)
    depth = torch.rand(3, D, h, w, generator=g, dtype=torch.float64)
    context = torch.rand(3, C, h, w, generator=g, dtype=torch.float64)
    m = 300
    coords = torch.stack([torch.rand(m, generator=g, dtype=torch.float64) * (w + 2) - 1.5,
                          torch.rand(m, generator=g, dtype=torch.float64) * (h + 2) - 1.5,
                          torch.rand(m, generator=g, dtype=torch.float64) * (D + 2) - 1.5], -1)
    view = torch.randint(0, 3, (m,), generator=g)
    bag = torch.randint(0, 120, (m,), generator=g).sort().values      # 120 bags, some of them empty
    weight = torch.rand(m, generator=g, dtype=torch.float64)

    def reference(dep, ctx):
        volume = dep[:, None] * ctx[:, :, None]                                    # (V, C, D, h, w)
        grid = torch.stack([2 * coords[:, 0] / (w - 1) - 1, 2 * coords[:, 1] / (h - 1) - 1,
                            2 * coords[:, 2] / (D - 1) - 1], -1)
        samples = torch.stack([F.grid_sample(volume[view[i]][None], grid[i].view(1, 1, 1, 1, 3),
                                             align_corners=True, padding_mode="zeros").view(C)
                               for i in range(m)])
        return torch.zeros(120, C, dtype=torch.float64).index_add(0, bag, weight[:, None] * samples)

    dep, ctx = depth.clone().requires_grad_(), context.clone().requires_grad_()
    ref = reference(dep, ctx)
    ref_grads = torch.autograd.grad((ref * ref.detach()).sum(), (dep, ctx))
    dep_d, ctx_d = depth.to(device).requires_grad_(), context.to(device).requires_grad_()
    ours = pool_lifted_frustum(dep_d, ctx_d, view.to(device), coords.to(device), bag.to(device), 120,
                               weight.to(device))
    grads = torch.autograd.grad((ours * ours.detach()).sum(), (dep_d, ctx_d))
    assert ours.shape == (120, C) and (ours.cpu()[torch.bincount(bag, minlength=120) == 0] == 0).all()
    assert torch.allclose(ours.cpu(), ref, rtol=0, atol=1e-12)
    for a, b in zip(grads, ref_grads):
        assert torch.allclose(a.cpu(), b, rtol=0, atol=1e-12)


def forward_camera(height=1.5):
    """Camera at (0, 0, height) looking along the reference +x axis (OpenCV axes)."""
    cam2ref = torch.eye(4)
    cam2ref[:3, :3] = torch.tensor([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    cam2ref[2, 3] = height
    K = torch.tensor([[100.0, 0.0, 200.0], [0.0, 100.0, 120.0], [0.0, 0.0, 1.0]])
    return cam2ref, K


def make_batch(T, ref2cur=None, dt=0.5, device="cpu"):
    cam2ref, K = forward_camera()
    batch = {
        "cam2ref": cam2ref.expand(1, T, 1, 4, 4).clone(),
        "ref2cur": torch.eye(4).expand(1, T, 4, 4).clone() if ref2cur is None else ref2cur,
        "intrinsics": K.expand(1, T, 1, 3, 3).clone(),
        "ida": torch.eye(3).expand(1, T, 1, 3, 3).clone(),
        "time_offsets": torch.tensor([[dt * t for t in range(T)]]),
    }
    return {k: v.to(device) for k, v in batch.items()}


def plant(depth, context, t, u_cell, v_cell, depth_m, channel=1):
    """Puts a unit feature at feature cell (u, v) and the depth bin of ``depth_m`` in frame t."""
    k = int(round((depth_m - DBINS[0]) / DBINS[2] - 0.5))
    depth[0, t, 0, k, v_cell, u_cell] = 1.0
    context[0, t, 0, channel, v_cell, u_cell] = 1.0


def empty_frustum(T, device="cpu"):
    return torch.zeros(1, T, 1, D, h, w, device=device), torch.zeros(1, T, 1, C, h, w, device=device)


def box_at(x, y, z, vx=0.0, vy=0.0, device="cpu"):
    return torch.tensor([[x, y, z, 4.0, 2.0, 1.5, 0.0, vx, vy]], device=device)


def test_planted_feature_is_recovered_in_the_right_cell(device):
    # Pixel (200, 120) is the principal point: the optical axis, z = 19.5 m -> ref (19.5, 0, 1.5).
    # Its feature cell is u = 200 / 16 - 0.5 = 12, v = 120 / 16 - 0.5 = 7, depth bin 18.
    depth, context = empty_frustum(1, device)
    plant(depth, context, 0, 12, 7, 19.5)
    ex = LocalVolumeRoIExtractor(xy_range=(-1.5, 1.5), z_range=(-1.5, 1.5), cell_size=1.0).to(device)
    vol, valid = ex(box_at(19.5, 0.0, 1.5, device=device), torch.tensor([0], device=device),
                    dict(depth=depth, context=context), make_batch(1, device=device), DBINS, STRIDE)
    assert vol.shape == (1, 1, C, 3, 3, 3) and valid.all()
    cell = vol[0, 0, 1]
    assert cell[1, 1, 1].item() == pytest.approx(1.0, abs=1e-5)
    assert cell.argmax().item() == 13  # the centre of the 3x3x3 grid
    assert vol[0, 0, 0].abs().max() == 0 and vol[0, 0, 2].abs().max() == 0


def test_points_seen_by_no_camera_are_zero_and_invalid(device):
    depth, context = empty_frustum(1, device)
    depth += 1.0 / D
    context += 1.0
    ex = LocalVolumeRoIExtractor(xy_range=(-1.5, 1.5), z_range=(-1.5, 1.5), cell_size=1.0).to(device)
    behind = box_at(-20.0, 0.0, 1.5, device=device)       # behind the only camera
    vol, valid = ex(behind, torch.tensor([0], device=device), dict(depth=depth, context=context),
                    make_batch(1, device=device), DBINS, STRIDE)
    assert not valid.any() and vol.abs().max() == 0


@pytest.mark.parametrize("motion", ["pred", "gt", "static"])
def test_past_volume_follows_object_and_ego_motion(motion, device):
    # The object moves at 4 m/s along +x; the ego moved 3 m along +x between the frames.
    # Now (frame 0) the object is at (19.5, 0, 1.5); 0.5 s earlier it was at (17.5, 0, 1.5) in the
    # current reference, which is (20.5, 0, 1.5) in the past frame's own reference (bin 19).
    ref2cur = torch.eye(4).expand(1, 2, 4, 4).clone()
    ref2cur[0, 1, 0, 3] = -3.0
    depth, context = empty_frustum(2, device)
    plant(depth, context, 0, 12, 7, 19.5)
    plant(depth, context, 1, 12, 7, 20.5)
    ex = LocalVolumeRoIExtractor(xy_range=(-2.5, 2.5), z_range=(-0.5, 0.5), cell_size=1.0, motion=motion).to(device)
    box = box_at(19.5, 0.0, 1.5, vx=4.0 if motion == "pred" else 0.0, device=device)
    vol, _ = ex(box, torch.tensor([0], device=device), dict(depth=depth, context=context),
                make_batch(2, ref2cur, device=device), DBINS, STRIDE,
                gt_velocity=torch.tensor([[4.0, 0.0]], device=device))
    current, past = vol[0, 0, 1, 0], vol[0, 1, 1, 0]          # (Y, X) slices of channel 1
    assert current[2, 2].item() == pytest.approx(1.0, abs=1e-5)
    if motion == "static":
        # Ignoring the object's motion samples 2 m too far: the feature shows up v * Δt behind.
        assert past[2, 2].item() == pytest.approx(0.0, abs=1e-6)
        assert past[2, 0].item() == pytest.approx(1.0, abs=1e-5)
    else:
        # Lined up: the peak sits in the same (centre) cell in both frames.
        assert past[2, 2].item() == pytest.approx(1.0, abs=1e-5)
        assert past.argmax() == current.argmax() == 12


@pytest.mark.parametrize("min_speed, lined_up", [(3.0, True), (5.0, False)])
def test_min_speed_warps_slower_predicted_motion_as_static(min_speed, lined_up, device):
    # The setting above (the object at 4 m/s, the ego 3 m): a predicted 4 m/s under ``min_speed``
    # samples the past frame as the static warp does (the peak 2 m behind), over it as ``pred``.
    ref2cur = torch.eye(4).expand(1, 2, 4, 4).clone()
    ref2cur[0, 1, 0, 3] = -3.0
    depth, context = empty_frustum(2, device)
    plant(depth, context, 0, 12, 7, 19.5)
    plant(depth, context, 1, 12, 7, 20.5)
    ex = LocalVolumeRoIExtractor(xy_range=(-2.5, 2.5), z_range=(-0.5, 0.5), cell_size=1.0,
                                 min_speed=min_speed).to(device)
    frustum, batch = dict(depth=depth, context=context), make_batch(2, ref2cur, device=device)
    box = box_at(19.5, 0.0, 1.5, vx=4.0, device=device)
    past = ex(box, torch.tensor([0], device=device), frustum, batch, DBINS, STRIDE)[0][0, 1, 1, 0]
    assert past[2, 2].item() == pytest.approx(1.0 if lined_up else 0.0, abs=1e-5)
    assert past[2, 0].item() == pytest.approx(0.0 if lined_up else 1.0, abs=1e-5)
    # A call's ``motion`` replaces the extractor's own (``DORT.train_motion``).
    static = ex(box, torch.tensor([0], device=device), frustum, batch, DBINS, STRIDE, motion="static")[0]
    assert static[0, 1, 1, 0, 2, 0].item() == pytest.approx(1.0, abs=1e-5)


def test_gt_rows_warp_by_the_true_motion_and_the_other_rows_by_their_own(device):
    # The setting above (the object at 4 m/s, the ego 3 m): two copies of the box whose predicted
    # velocity is 0. The row in ``gt_rows`` is warped by its true 4 m/s (the past peak lined up,
    # as ``motion='gt'`` does), the other by its own velocity (the peak 2 m behind, as ``pred``).
    ref2cur = torch.eye(4).expand(1, 2, 4, 4).clone()
    ref2cur[0, 1, 0, 3] = -3.0
    depth, context = empty_frustum(2, device)
    plant(depth, context, 0, 12, 7, 19.5)
    plant(depth, context, 1, 12, 7, 20.5)
    ex = LocalVolumeRoIExtractor(xy_range=(-2.5, 2.5), z_range=(-0.5, 0.5), cell_size=1.0).to(device)
    frustum, batch = dict(depth=depth, context=context), make_batch(2, ref2cur, device=device)
    boxes = box_at(19.5, 0.0, 1.5, vx=0.0, device=device).repeat(2, 1)
    idx, gt_velocity = torch.zeros(2, dtype=torch.long, device=device), torch.tensor([[4.0, 0.0]] * 2, device=device)
    rows = torch.tensor([True, False], device=device)
    mixed, _ = ex(boxes, idx, frustum, batch, DBINS, STRIDE, gt_velocity=gt_velocity, gt_rows=rows)
    gt, _ = ex(boxes, idx, frustum, batch, DBINS, STRIDE, gt_velocity=gt_velocity, motion="gt")
    own, _ = ex(boxes, idx, frustum, batch, DBINS, STRIDE)
    assert torch.equal(mixed[0], gt[0]) and torch.equal(mixed[1], own[1])
    assert mixed[0, 1, 1, 0, 2, 2].item() == pytest.approx(1.0, abs=1e-5)   # lined up
    assert mixed[1, 1, 1, 0, 2, 0].item() == pytest.approx(1.0, abs=1e-5)   # 2 m behind
    with pytest.raises(ValueError, match="gt_rows needs gt_velocity"):
        ex(boxes, idx, frustum, batch, DBINS, STRIDE, gt_rows=rows)


@pytest.mark.parametrize("frames", [2, 3])
def test_with_static_stacks_the_motion_warp_and_the_static_warp(frames, device):
    # The setting above (the object at 4 m/s, the ego 3 m per 0.5 s): channels 0..C-1 are the
    # ``pred`` warp (the past peak lined up, in the centre cell), C..2C-1 the static one (the peak
    # v * Δt behind, 2 m per past frame); the current frame is the same volume twice.
    ref2cur = torch.eye(4).expand(1, frames, 4, 4).clone()
    ref2cur[0, :, 0, 3] = -3.0 * torch.arange(frames)
    depth, context = empty_frustum(frames, device)
    for t in range(frames):
        # 0.5 t s earlier the object was 2 t m back, 3 t m further from the ego of then: 19.5 + t m.
        plant(depth, context, t, 12, 7, 19.5 + t)
    frustum, batch = dict(depth=depth, context=context), make_batch(frames, ref2cur, device=device)
    box, idx = box_at(19.5, 0.0, 1.5, vx=4.0, device=device), torch.tensor([0], device=device)
    kw = dict(xy_range=(-4.5, 4.5), z_range=(-0.5, 0.5), cell_size=1.0)
    both, valid = LocalVolumeRoIExtractor(with_static=True, **kw).to(device)(box, idx, frustum, batch, DBINS, STRIDE)
    pred, pred_valid = LocalVolumeRoIExtractor(**kw).to(device)(box, idx, frustum, batch, DBINS, STRIDE)
    static, _ = LocalVolumeRoIExtractor(motion="static", **kw).to(device)(box, idx, frustum, batch, DBINS, STRIDE)
    assert both.shape == (1, frames, 2 * C, 1, 9, 9)
    assert torch.equal(both[:, :, :C], pred) and torch.equal(both[:, :, C:], static)
    assert torch.equal(both[:, 0, :C], both[:, 0, C:]) and torch.equal(valid, pred_valid)
    for t in range(frames):
        assert both[0, t, 1, 0, 4, 4].item() == pytest.approx(1.0, abs=1e-5)             # lined up
        assert both[0, t, C + 1, 0, 4, 4 - 2 * t].item() == pytest.approx(1.0, abs=1e-5)  # 2 t m behind
    empty, _ = LocalVolumeRoIExtractor(with_static=True, **kw).to(device)(box[:0], idx[:0], frustum, batch, DBINS,
                                                                           STRIDE)
    assert empty.shape == (0, frames, 2 * C, 1, 9, 9)
    with pytest.raises(ValueError, match="with_static must be True or False"):
        LocalVolumeRoIExtractor(with_static="yes")


def test_min_speed_and_motion_are_checked():
    with pytest.raises(ValueError, match="min_speed must be >= 0"):
        LocalVolumeRoIExtractor(min_speed=-1.0)
    with pytest.raises(ValueError, match="motion must be one of"):
        LocalVolumeRoIExtractor()._velocity(box_at(0.0, 0.0, 0.0), None, "teacher")


def test_yaw_aligned_grid_rotates_offsets(device):
    ex = LocalVolumeRoIExtractor(xy_range=(-1.5, 1.5), z_range=(-0.5, 0.5), cell_size=1.0, axes="yaw").to(device)
    box = box_at(10.0, 5.0, 1.0, device=device)
    box[0, 6] = math.pi / 2
    pts = ex.grid_points(box).view(3, 3, 3).cpu()  # (Y, X, 3) with a single z layer
    # Offset +1 along the grid's x axis becomes +1 along the reference y axis.
    assert torch.allclose(pts[1, 2], torch.tensor([10.0, 6.0, 1.0]), atol=1e-6)


def test_gradients_reach_depth_and_context(device):
    depth = torch.rand(1, 2, 1, D, h, w).to(device).requires_grad_()
    context = torch.rand(1, 2, 1, C, h, w).to(device).requires_grad_()
    ex = LocalVolumeRoIExtractor(xy_range=(-1.5, 1.5), z_range=(-1.5, 1.5), cell_size=1.0).to(device)
    vol, _ = ex(box_at(19.5, 0.0, 1.5, vx=2.0, device=device), torch.tensor([0], device=device),
                dict(depth=depth, context=context), make_batch(2, device=device), DBINS, STRIDE)
    vol.sum().backward()
    assert depth.grad.abs().sum() > 0 and context.grad.abs().sum() > 0
    assert context.grad[0, 1].abs().sum() > 0  # the past frame too


def test_exact_cells_keep_the_cell_size_and_centre_a_cell_on_the_box(device):
    fit = LocalVolumeRoIExtractor().to(device)  # the paper's ranges: 10 m / 0.8 m is not an integer
    exact = LocalVolumeRoIExtractor(cells="exact").to(device)
    assert fit.grid_shape == (8, 12, 12) and exact.grid_shape == (8, 13, 13)
    xs = exact.offsets.view(8, 13, 13, 3)[0, 0, :, 0].cpu()
    assert torch.allclose(xs[1:] - xs[:-1], torch.full((12,), 0.8), atol=1e-6)
    assert xs[6].item() == pytest.approx(0.0, abs=1e-6)  # a cell centred on the box centre
    zs = exact.offsets.view(8, 13, 13, 3)[:, 0, 0, 2].cpu()
    # 8 cells of 0.8 m centred on the middle (1.0 m) of [-2, 4]: -1.8 ... 3.8
    assert torch.allclose(zs, 1.0 + 0.8 * (torch.arange(8.0) - 3.5), atol=1e-6)


def test_camera_axes_turn_the_grid_to_the_camera_that_sees_the_box(device):
    # Two cameras at the origin looking along +x and along +y (OpenCV axes: z forward).
    def cam(yaw):
        c, s = math.cos(yaw), math.sin(yaw)
        forward, left = torch.tensor([c, s, 0.0]), torch.tensor([-s, c, 0.0])
        t = torch.eye(4)
        t[:3, 0], t[:3, 1], t[:3, 2] = -left, torch.tensor([0.0, 0.0, -1.0]), forward  # x right, y down
        return t
    cams = torch.stack([cam(0.0), cam(math.pi / 2)])[None].to(device)      # (1, N=2, 4, 4)
    ex = LocalVolumeRoIExtractor(xy_range=(-1.5, 1.5), z_range=(-0.5, 0.5), cell_size=1.0, axes="camera").to(device)
    ahead, left = box_at(10.0, 1.0, 1.0, device=device), box_at(1.0, 10.0, 1.0, device=device)
    pts = ex.grid_points(torch.cat([ahead, left]), cams.expand(2, -1, -1, -1)).view(2, 3, 3, 3).cpu()
    # The box ahead is seen best by the +x camera: the grid's x offset stays along reference x.
    assert torch.allclose(pts[0, 1, 2], torch.tensor([11.0, 1.0, 1.0]), atol=1e-5)
    # The box on the left by the +y camera: the grid's x offset (its depth axis) points along +y.
    assert torch.allclose(pts[1, 1, 2], torch.tensor([1.0, 11.0, 1.0]), atol=1e-5)
    with pytest.raises(ValueError, match="cam2ref"):
        ex.grid_points(ahead)
    with pytest.raises(ValueError, match="axes"):
        LocalVolumeRoIExtractor(axes="camera_y")


def test_depth_temperature_widens_the_sampled_depth_distribution(device):
    # One pixel on the optical axis holds 0.8 of its depth mass at 19.5 m and 0.2 at 20.5 m (bins 18
    # and 19). Sampled as it is, the cells at x = 19.5 and 20.5 m read 0.8 and 0.2; with τ = 2 they
    # read sqrt(0.8) and sqrt(0.2) renormalised: 2/3 and 1/3.
    depth, context = empty_frustum(1, device)
    plant(depth, context, 0, 12, 7, 19.5)
    depth[0, 0, 0, 18, 7, 12], depth[0, 0, 0, 19, 7, 12] = 0.8, 0.2
    context[0, 0, 0, 1] = 1.0                              # every pixel has context, one has depth mass
    frustum, batch = dict(depth=depth, context=context), make_batch(1, device=device)
    box, idx = box_at(19.5, 0.0, 1.5, device=device), torch.tensor([0], device=device)
    kw = dict(xy_range=(-1.5, 1.5), z_range=(-0.5, 0.5), cell_size=1.0)
    sharp, _ = LocalVolumeRoIExtractor(**kw).to(device)(box, idx, frustum, batch, DBINS, STRIDE)
    wide, _ = LocalVolumeRoIExtractor(depth_temperature=2.0, **kw).to(device)(box, idx, frustum, batch, DBINS,
                                                                             STRIDE)
    assert sharp[0, 0, 1, 0, 1, 1].item() == pytest.approx(0.8, abs=1e-5)
    assert sharp[0, 0, 1, 0, 1, 2].item() == pytest.approx(0.2, abs=1e-5)
    assert wide[0, 0, 1, 0, 1, 1].item() == pytest.approx(2 / 3, abs=1e-4)
    assert wide[0, 0, 1, 0, 1, 2].item() == pytest.approx(1 / 3, abs=1e-4)
    assert wide[0, 0, 1, 0, 1, 0].item() < 1e-5           # 18.5 m: a bin without mass stays (nearly) empty
    # A box 8 m to the side samples only pixels without depth mass: they stay 0 (not 1 / D per bin).
    aside, _ = LocalVolumeRoIExtractor(depth_temperature=2.0, **kw).to(device)(
        box_at(19.5, 8.0, 1.5, device=device), idx, frustum, batch, DBINS, STRIDE)
    assert aside.abs().max() == 0
    for bad in (0.0, -1.0, float("inf"), float("nan"), True, "2"):
        with pytest.raises(ValueError, match="depth_temperature must be a finite number > 0"):
            LocalVolumeRoIExtractor(depth_temperature=bad)


def test_temper_depth_is_the_renormalised_power_and_keeps_empty_cells_empty(device):
    gen = torch.Generator().manual_seed(0)
    depth = torch.rand(1, 2, 1, 5, 2, 3, generator=gen, dtype=torch.float64).softmax(dim=3).to(device)
    depth[0, 1] = 0.0                                      # a missing frame: no depth mass
    out = temper_depth(depth, 3.0)
    power = depth ** (1 / 3)
    expected = power / power.sum(dim=3, keepdim=True).clamp_min(1e-300)
    assert torch.allclose(out[0, 0], expected[0, 0], atol=1e-12)
    assert out[0, 1].abs().max() == 0
    assert torch.allclose(temper_depth(depth, 1.0), depth, atol=1e-12)
