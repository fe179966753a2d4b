"""LocalVolumeRoIExtractor: behaviours the older tests left open (issue 22)."""
import math

import pytest
import torch
import torch.nn.functional as F
from test_local_volume import DBINS, STRIDE, C, D, box_at, empty_frustum, forward_camera, h, make_batch, plant, w

from dort_plugin.models.roi_extractors import LocalVolumeRoIExtractor, sample_lifted_frustum


def two_frame_scene(device="cpu"):
    """A feature at (19.5, 0, 1.5) now and at (20.5, 0, 1.5) of the past frame's own reference.

    The ego moved 3 m along +x between the frames (0.5 s apart), so the past feature sits at
    (17.5, 0, 1.5) of the current reference: 2 m behind, what a 4 m/s object along +x covers.
    """
    ref2cur = torch.eye(4).expand(1, 2, 4, 4).clone()
    ref2cur[0, 1, 0, 3] = -3.0
    depth, context = empty_frustum(2, device)
    plant(depth, context, 0, 12, 7, 19.5)
    plant(depth, context, 1, 12, 7, 20.5)
    return dict(depth=depth, context=context), make_batch(2, ref2cur, device=device)


def past_slice(motion, box, gt_velocity=None):
    """On the device of ``box``."""
    frustum, batch = two_frame_scene(box.device)
    ex = LocalVolumeRoIExtractor(xy_range=(-2.5, 2.5), z_range=(-0.5, 0.5), cell_size=1.0,
                                 motion=motion).to(box.device)
    vol, _ = ex(box, torch.tensor([0], device=box.device), frustum, batch, DBINS, STRIDE, gt_velocity=gt_velocity)
    return vol[0, 1, 1, 0]                                    # (Y, X) of channel 1, past frame


def test_static_motion_ignores_the_box_velocity(device):
    # The paper's baseline: under 'static' a moving box samples the past frame at its *current*
    # place (ego motion only), so the feature shows up v * dt = 2 m (two cells) behind the centre.
    past = past_slice("static", box_at(19.5, 0.0, 1.5, vx=4.0, vy=0.0, device=device))
    assert past[2, 2].item() == pytest.approx(0.0, abs=1e-6)
    assert past[2, 0].item() == pytest.approx(1.0, abs=1e-5)
    # And the box's velocity changes nothing: the same volume as for a box at rest.
    assert torch.equal(past, past_slice("static", box_at(19.5, 0.0, 1.5, device=device)))


def test_gt_motion_uses_the_given_velocity_not_the_box_velocity(device):
    # The box claims to stand still, the ground truth says 4 m/s along +x: 'gt' must line up.
    past = past_slice("gt", box_at(19.5, 0.0, 1.5, device=device),
                      gt_velocity=torch.tensor([[4.0, 0.0]], device=device))
    assert past[2, 2].item() == pytest.approx(1.0, abs=1e-5)
    # A NaN ground-truth velocity (instance annotated once) counts as zero, as 'static'.
    nan_past = past_slice("gt", box_at(19.5, 0.0, 1.5, vx=4.0, device=device),
                          gt_velocity=torch.tensor([[float("nan")] * 2], device=device))
    assert nan_past[2, 0].item() == pytest.approx(1.0, abs=1e-5)


def test_gt_motion_without_a_velocity_is_a_clear_error():
    with pytest.raises(ValueError, match=r"LocalVolumeRoIExtractor\(motion='gt'\) needs gt_velocity"):
        past_slice("gt", box_at(19.5, 0.0, 1.5))
    with pytest.raises(ValueError, match="motion must be one of"):
        LocalVolumeRoIExtractor(motion="ego")


# ---------------------------------------------------------------- grid layout
def test_default_grid_is_the_papers_axis_aligned_grid(device):
    # 10 m / 0.8 m = 12.5 -> 12 cells of 10/12 m; 6 m / 0.8 m = 7.5 -> 8 cells of 0.75 m.
    ex = LocalVolumeRoIExtractor().to(device)
    assert ex.grid_shape == (8, 12, 12) and ex.num_points == 8 * 12 * 12
    box = box_at(10.0, 5.0, 1.0, device=device)
    box[0, 6] = 0.7                                            # the heading must not turn the grid
    pts = ex.grid_points(box).view(8, 12, 12, 3).cpu()         # (Z, Y, X, 3)
    step = 10.0 / 12
    assert torch.allclose(pts[0, 0, 0], torch.tensor([10.0 - 5 + step / 2, 5.0 - 5 + step / 2, 1.0 - 2 + 0.375]))
    assert torch.allclose(pts[7, 11, 11], torch.tensor([10.0 + 5 - step / 2, 5.0 + 5 - step / 2, 1.0 + 4 - 0.375]))
    assert torch.allclose(pts[3, 4, 5],
                          torch.tensor([10.0 - 5 + 5.5 * step, 5.0 - 5 + 4.5 * step, 1.0 - 2 + 3.5 * 0.75]))
    # The grid is derived from the config, not learned: checkpoints do not carry it.
    assert dict(ex.state_dict()) == {}


def test_yaw_aligned_grid_rotates_every_offset_about_the_box_centre(device):
    ex = LocalVolumeRoIExtractor(xy_range=(-1.5, 1.5), z_range=(-1.0, 1.0), cell_size=1.0, axes="yaw").to(device)
    yaw = 0.3
    box = box_at(10.0, 5.0, 1.0, device=device)
    box[0, 6] = yaw
    pts = ex.grid_points(box)[0].cpu()                         # (P, 3)
    off = LocalVolumeRoIExtractor(xy_range=(-1.5, 1.5), z_range=(-1.0, 1.0), cell_size=1.0).offsets
    c, s = math.cos(yaw), math.sin(yaw)
    expected = torch.stack([10.0 + c * off[:, 0] - s * off[:, 1], 5.0 + s * off[:, 0] + c * off[:, 1],
                            1.0 + off[:, 2]], -1)
    assert torch.allclose(pts, expected, atol=1e-6)


def test_no_boxes_gives_empty_volumes_of_the_right_shape(device):
    depth, context = empty_frustum(2, device)
    ex = LocalVolumeRoIExtractor(xy_range=(-1.5, 1.5), z_range=(-0.5, 0.5), cell_size=1.0).to(device)
    vol, valid = ex(torch.zeros(0, 9, device=device), torch.zeros(0, dtype=torch.long, device=device),
                    dict(depth=depth, context=context), make_batch(2, device=device), DBINS, STRIDE)
    assert vol.shape == (0, 2, C, 1, 3, 3) and vol.dtype == context.dtype
    assert valid.shape == (0, 2, 1, 3, 3) and valid.dtype == torch.bool


# ---------------------------------------------------------------- visibility edges
# A camera whose arithmetic is exact in float64: focal 64, principal point (200, 120), at
# (0, 0, 1.5) looking along +x. Feature cell (u, v) and depth bin d map back to a reference point.
EXACT_K = torch.tensor([[64.0, 0.0, 200.0], [0.0, 64.0, 120.0], [0.0, 0.0, 1.0]], dtype=torch.float64)


def reference_point(u, v, d, dbins=DBINS):
    """The reference-frame point seen at feature coords (u, v) and depth-bin coord d."""
    dmin, _, step = dbins
    z = dmin + (d + 0.5) * step
    x_cam = ((u + 0.5) * STRIDE - 200.0) / 64.0 * z
    y_cam = ((v + 0.5) * STRIDE - 120.0) / 64.0 * z
    return z, -x_cam, 1.5 - y_cam                              # OpenCV camera -> reference axes


def one_point_volume(point, frustum, dbins=DBINS, dtype=torch.float64, num_cams=1):
    """Samples a single-point grid at ``point`` (on the frustum's device); returns (value (C,), valid)."""
    device = frustum["depth"].device
    cam2ref, _ = forward_camera()
    T = frustum["depth"].shape[1]
    batch = make_batch(T)
    batch.update(cam2ref=cam2ref.to(dtype).expand(1, T, num_cams, 4, 4).clone(),
                 intrinsics=EXACT_K.to(dtype).expand(1, T, num_cams, 3, 3).clone(),
                 ida=torch.eye(3, dtype=dtype).expand(1, T, num_cams, 3, 3).clone())
    batch = {k: v.to(device) for k, v in batch.items()}
    ex = LocalVolumeRoIExtractor(xy_range=(-0.05, 0.05), z_range=(-0.05, 0.05), cell_size=0.1).to(device)
    box = torch.tensor([[*point, 4.0, 2.0, 1.5, 0.0, 0.0, 0.0]], dtype=dtype, device=device)
    vol, valid = ex(box, torch.tensor([0], device=device), frustum, batch, dbins, STRIDE)
    return vol[0, 0, :, 0, 0, 0], bool(valid[0, 0, 0, 0, 0])


def uniform_frustum(dtype=torch.float64, device="cpu"):
    depth = torch.ones(1, 1, 1, D, h, w, dtype=dtype, device=device)
    context = torch.ones(1, 1, 1, C, h, w, dtype=dtype, device=device)
    return dict(depth=depth, context=context)


@pytest.mark.parametrize("u, v, d", [
    (0, 3, 5), (w - 1, 3, 5), (4, 0, 5), (4, h - 1, 5), (4, 3, 0), (4, 3, D - 1), (w - 1.5, h - 1.5, D - 1.5)])
def test_points_on_the_edge_of_the_frustum_are_seen(u, v, d, device):
    value, valid = one_point_volume(reference_point(u, v, d), uniform_frustum(device=device))
    assert valid and value.tolist() == pytest.approx([1.0] * C)


@pytest.mark.parametrize("u, v, d", [
    (-0.5, 3, 5), (w - 0.5, 3, 5), (4, -0.5, 5), (4, h - 0.5, 5), (4, 3, -0.25), (4, 3, D - 0.5)])
def test_points_half_a_cell_outside_the_frustum_are_not_seen(u, v, d, device):
    # grid_sample would still give them half weight; the extractor calls them unseen instead.
    value, valid = one_point_volume(reference_point(u, v, d), uniform_frustum(device=device))
    assert not valid and value.abs().max() == 0


def test_a_point_nearer_than_one_metre_projects_with_its_own_depth(device):
    # Depth bins of 0.25 m from 0: bin 3 stands for 0.875 m. A feature one cell right of the
    # principal point there sits 0.875 * 16 / 64 = 0.21875 m off the optical axis.
    near = (0.0, 10.0, 0.25)
    depth = torch.zeros(1, 1, 1, 40, h, w, dtype=torch.float64, device=device)
    context = torch.zeros(1, 1, 1, C, h, w, dtype=torch.float64, device=device)
    depth[0, 0, 0, 3, 7, 13] = 1.0
    context[0, 0, 0, 2, 7, 13] = 1.0
    point = reference_point(13, 7, 3, near)
    value, valid = one_point_volume(point, dict(depth=depth, context=context), dbins=near)
    assert valid and value.tolist() == pytest.approx([0.0, 0.0, 1.0])


# ---------------------------------------------------------------- cameras, frames, dtypes
def two_camera_batch(T, cam2ref_1, device="cpu"):
    """Camera 0 is ``forward_camera``; camera 1 has pose ``cam2ref_1``; same intrinsics."""
    cam2ref, K = forward_camera()
    batch = make_batch(T)
    batch["cam2ref"] = torch.stack([cam2ref, cam2ref_1]).expand(1, T, 2, 4, 4).clone()
    batch["intrinsics"] = K.expand(1, T, 2, 3, 3).clone()
    batch["ida"] = torch.eye(3).expand(1, T, 2, 3, 3).clone()
    return {k: v.to(device) for k, v in batch.items()}


def test_each_camera_and_frame_is_read_from_its_own_view(device):
    # Camera 1 looks backwards (along -x). Frame t, camera n holds a unit feature in channel 2t + n
    # at its principal point, 19.5 m deep: (19.5, 0, 1.5) for camera 0, (-19.5, 0, 1.5) for camera 1.
    rear = torch.eye(4)
    rear[:3, :3] = torch.tensor([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    rear[2, 3] = 1.5
    T = 3
    batch = two_camera_batch(T, rear, device)
    depth, context = torch.zeros(1, T, 2, D, h, w, device=device), torch.zeros(1, T, 2, 2 * T, h, w, device=device)
    for t in range(T):
        for n in range(2):
            depth[0, t, n, 18, 7, 12] = 1.0
            context[0, t, n, 2 * t + n, 7, 12] = 1.0
    ex = LocalVolumeRoIExtractor(xy_range=(-0.5, 0.5), z_range=(-0.5, 0.5), cell_size=1.0, motion="static").to(device)
    boxes = torch.cat([box_at(19.5, 0.0, 1.5, device=device), box_at(-19.5, 0.0, 1.5, device=device)])
    vol, valid = ex(boxes, torch.tensor([0, 0], device=device), dict(depth=depth, context=context), batch, DBINS,
                    STRIDE)
    assert valid.shape == (2, T, 1, 1, 1) and valid.all()
    got = vol[:, :, :, 0, 0, 0].cpu()                          # (R, T, C)
    expected = torch.eye(2 * T).view(T, 2, 2 * T).transpose(0, 1)   # box n, frame t: channel 2t + n
    assert torch.allclose(got, expected, atol=1e-5)


def test_sampling_at_the_far_corners_stays_inside_the_maps(device):
    # Corners half a cell beyond the last row/column/bin of the last view must read zeros, not
    # the next view's memory (or past the end of it).
    g = torch.Generator().manual_seed(3)
    depth, context = torch.rand(2, D, h, w, generator=g), torch.rand(2, C, h, w, generator=g)
    coords = torch.tensor([[w - 0.5, h - 0.5, D - 0.5], [w - 0.75, h - 1.0, D - 1.0], [-0.5, -0.5, -0.5]])
    view = torch.tensor([1, 1, 0])
    # Sampled on ``device``; the reference is computed on the CPU.
    ours = sample_lifted_frustum(depth.to(device), context.to(device), view.to(device), coords.to(device)).cpu()
    volume = depth[:, None] * context[:, :, None]
    grid = torch.stack([2 * coords[:, 0] / (w - 1) - 1, 2 * coords[:, 1] / (h - 1) - 1,
                        2 * coords[:, 2] / (D - 1) - 1], -1)
    ref = torch.stack([F.grid_sample(volume[view[i]][None], grid[i].view(1, 1, 1, 1, 3), align_corners=True,
                                     padding_mode="zeros").view(C) for i in range(3)])
    assert torch.allclose(ours, ref, atol=1e-6)
    assert ours[1].abs().sum() > 0


def test_a_point_seen_by_two_cameras_gets_their_mean(device):
    cam2ref, _ = forward_camera()
    batch = two_camera_batch(1, cam2ref, device)               # two cameras with the same pose
    depth, context = torch.zeros(1, 1, 2, D, h, w, device=device), torch.zeros(1, 1, 2, C, h, w, device=device)
    depth[0, 0, :, 18, 7, 12] = 1.0
    context[0, 0, 0, 1, 7, 12] = 1.0
    context[0, 0, 1, 1, 7, 12] = 0.5
    ex = LocalVolumeRoIExtractor(xy_range=(-0.5, 0.5), z_range=(-0.5, 0.5), cell_size=1.0).to(device)
    vol, valid = ex(box_at(19.5, 0.0, 1.5, device=device), torch.tensor([0], device=device),
                    dict(depth=depth, context=context), batch, DBINS, STRIDE)
    assert bool(valid.all()) and vol[0, 0, 1, 0, 0, 0].item() == pytest.approx(0.75)


def test_float64_matrices_are_converted_to_the_boxes_dtype(device):
    # Matrices straight from numpy are float64; the boxes and the frustum are float32.
    frustum, batch = two_frame_scene(device)
    batch = {k: v.double() for k, v in batch.items()}
    ex = LocalVolumeRoIExtractor(xy_range=(-2.5, 2.5), z_range=(-0.5, 0.5), cell_size=1.0, motion="gt").to(device)
    vol, _ = ex(box_at(19.5, 0.0, 1.5, device=device), torch.tensor([0], device=device), frustum, batch, DBINS,
                STRIDE, gt_velocity=torch.tensor([[4.0, 0.0]], dtype=torch.float64, device=device))
    assert vol.dtype == torch.float32
    assert vol[0, 1, 1, 0, 2, 2].item() == pytest.approx(1.0, abs=1e-5)


# ---------------------------------------------------------------- camera axes, exact cells, ida
def _level_camera(x, y, yaw, pitch=0.0):
    """cam2ref (4, 4) of a camera at (x, y, 1.5) looking along ``yaw``, tilted down by ``pitch``."""
    c, s, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    forward = torch.tensor([c * cp, s * cp, -sp])
    left = torch.tensor([-s, c, 0.0])
    down = torch.linalg.cross(forward, left)     # completes the right-handed (x right, y down, z forward)
    t = torch.eye(4)
    t[:3, 0], t[:3, 1], t[:3, 2] = -left, down, forward
    t[:3, 3] = torch.tensor([x, y, 1.5])
    return t


def test_best_camera_is_the_one_whose_axis_points_closest_to_the_box(device):
    from dort_plugin.models.roi_extractors.local_volume import best_camera_yaw
    # Three cameras at different places, one pitched: a brute-force angle comparison decides.
    cams = torch.stack([_level_camera(0.0, 0.0, 0.0), _level_camera(10.0, 0.0, math.pi / 2, pitch=0.3),
                        _level_camera(-2.0, 3.0, math.pi)])
    centres = torch.tensor([[30.0, 2.0, 0.5], [11.0, 20.0, 0.5], [-20.0, 5.0, 0.5], [10.5, 3.0, 0.5]])
    got = best_camera_yaw(centres.to(device), cams.to(device).expand(len(centres), -1, -1, -1)).cpu()
    for centre, yaw in zip(centres, got):
        angles = []
        for cam in cams:
            axis, pos = cam[:2, 2], cam[:2, 3]
            to_box = centre[:2] - pos
            angles.append(math.acos(float(axis @ to_box / (axis.norm() * to_box.norm()))))
        best = cams[min(range(3), key=angles.__getitem__)]
        assert yaw.item() == pytest.approx(math.atan2(best[1, 2], best[0, 2]), abs=1e-6)
    # The last box is 3 m from camera 1, 11 m from camera 0, 10 deg off camera 1's axis and 16 deg off
    # camera 0's: only the angle counts (an unnormalised dot product would pick camera 0).
    assert got[3].item() == pytest.approx(math.pi / 2, abs=1e-6)


def test_exact_cells_on_a_range_the_cell_divides_and_on_one_narrower_than_a_cell():
    from dort_plugin.models.roi_extractors.local_volume import _axis_centres
    assert torch.allclose(_axis_centres(-2.0, 4.0, 0.75, "exact"), 1.0 + 0.75 * (torch.arange(8.0) - 3.5))
    one = _axis_centres(0.0, 0.5, 0.8, "exact")
    assert one.tolist() == pytest.approx([0.25]) and one.dtype == torch.float32


def test_camera_axes_in_forward_equal_the_yaw_grid_turned_to_that_camera(device):
    torch.manual_seed(0)
    depth, context = torch.rand(1, 1, 1, D, h, w).to(device), torch.rand(1, 1, 1, C, h, w).to(device)
    batch = make_batch(1, device=device)
    box = box_at(19.5, 2.0, 1.5, device=device)
    camera = LocalVolumeRoIExtractor(xy_range=(-1.5, 1.5), z_range=(-0.5, 0.5), cell_size=1.0,
                                     axes="camera").to(device)
    yaw = LocalVolumeRoIExtractor(xy_range=(-1.5, 1.5), z_range=(-0.5, 0.5), cell_size=1.0, axes="yaw").to(device)
    turned = box.clone()
    turned[0, 6] = 0.0  # the forward camera looks along +x
    box[0, 6] = 1.0     # the box's own heading must not matter with camera axes
    frustum = dict(depth=depth, context=context)
    idx = torch.tensor([0], device=device)
    a, _ = camera(box, idx, frustum, batch, DBINS, STRIDE)
    b, _ = yaw(turned, idx, frustum, batch, DBINS, STRIDE)
    c, _ = yaw(box, idx, frustum, batch, DBINS, STRIDE)
    assert torch.equal(a, b) and not torch.allclose(a, c)


def test_the_image_augmentation_matrix_is_part_of_the_projection(device):
    torch.manual_seed(0)
    depth, context = torch.rand(1, 1, 1, D, h, w).to(device), torch.rand(1, 1, 1, C, h, w).to(device)
    ex = LocalVolumeRoIExtractor(xy_range=(-1.5, 1.5), z_range=(-0.5, 0.5), cell_size=1.0).to(device)
    ida = torch.tensor([[0.8, 0.0, 30.0], [0.0, 0.8, 20.0], [0.0, 0.0, 1.0]], device=device)
    batch = make_batch(1, device=device)
    augmented = dict(batch, ida=ida.expand(1, 1, 1, 3, 3).clone())
    folded = dict(batch, intrinsics=(ida @ batch["intrinsics"][0, 0, 0]).expand(1, 1, 1, 3, 3).clone())
    box, idx = box_at(19.5, 0.0, 1.5, device=device), torch.tensor([0], device=device)
    frustum = dict(depth=depth, context=context)
    with_ida, _ = ex(box, idx, frustum, augmented, DBINS, STRIDE)
    assert torch.allclose(with_ida, ex(box, idx, frustum, folded, DBINS, STRIDE)[0], atol=1e-6)
    assert not torch.allclose(with_ida, ex(box, idx, frustum, batch, DBINS, STRIDE)[0])
