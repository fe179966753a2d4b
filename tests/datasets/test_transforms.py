"""The data pipeline on a hand-built two-frame, six-camera scene with textured images.

The key property (issue 3): after any augmentation, a ground-truth box centre projected with the
augmented matrices lands on the same image content as it did before (up to resampling).
"""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from dort_plugin.datasets.classes import CAMERAS, CLASSES
from dort_plugin.datasets.collate import collate
from dort_plugin.datasets.transforms import (
    BEVAug3D,
    ImageAug3D,
    LoadAnnotations3D,
    LoadMultiViewImages,
    NormalizeMultiViewImages,
    PointsToDepthTargets,
    bda_matrix,
    depth_map,
    ida_matrix,
    loading,
    warp_image,
)
from dort_plugin.datasets.transforms.formatting import uint8_channels_first
from dort_plugin.registry import TRANSFORMS
from dort_plugin.structures.transforms import invert_transform, make_transform, yaw_to_quaternion

WIDTH, HEIGHT = 160, 96
CAM_YAWS = {"CAM_FRONT_LEFT": 55.0, "CAM_FRONT": 0.0, "CAM_FRONT_RIGHT": -55.0,
            "CAM_BACK_LEFT": 110.0, "CAM_BACK": 180.0, "CAM_BACK_RIGHT": -110.0}
# Camera axes (x right, y down, z forward) expressed in a forward-looking ego frame.
CAM_AXES = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
LIDAR2EGO = make_transform(yaw_to_quaternion(0.1), [0.9, 0.0, 1.8])


def texture(t: int, n: int) -> np.ndarray:
    """A smooth, distinct BGR texture per frame and camera: value at pixel centre (u, v).

    Periods of 50-80 px keep resampling errors well below a level while a one-pixel shift
    changes the values by several levels.
    """
    v, u = np.mgrid[0:HEIGHT, 0:WIDTH] + 0.5
    chans = [120 + 70 * np.sin(2 * np.pi * (u / 61.0 + v / 83.0) + n + 2 * t),
             120 + 70 * np.cos(2 * np.pi * (u / 53.0 - v / 71.0) + 0.5 * n),
             120 + 50 * np.sin(2 * np.pi * (v / 47.0) + t) + 50 * np.cos(2 * np.pi * u / 67.0)]
    return np.clip(np.stack(chans, axis=-1), 0, 255).round().astype(np.uint8)


def camera(cam: str, ego2global: np.ndarray, root, t: int, n: int) -> dict:
    focal = 80.0 + 5 * n
    K = np.array([[focal, 0.0, WIDTH / 2 + n], [0.0, focal, HEIGHT / 2 - n], [0.0, 0.0, 1.0]])
    yaw = np.deg2rad(CAM_YAWS[cam])
    sensor2ego = make_transform(yaw_to_quaternion(yaw) , [1.0 * np.cos(yaw), 0.5 * np.sin(yaw), 1.6])
    sensor2ego[:3, :3] = sensor2ego[:3, :3] @ CAM_AXES
    # Each camera has its own ego pose: a little further along than the lidar's.
    cam_ego2global = ego2global @ make_transform(yaw_to_quaternion(0.002 * n), [0.05 * n, 0.0, 0.0])
    path = f"samples/{cam}/f{t}.png"
    (root / path).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(root / path), texture(t, n))
    cam2ref = invert_transform(ego2global) @ cam_ego2global @ sensor2ego
    return dict(path=path, width=WIDTH, height=HEIGHT, intrinsic=K, sensor2ego=sensor2ego,
                ego2global=cam_ego2global, cam2ref=cam2ref, timestamp=0)


def make_scene(root, rng) -> tuple:
    """Two key frames (current, previous 0.5 s earlier, ego 4 m behind) with boxes all around."""
    angles = np.linspace(-np.pi, np.pi, 24, endpoint=False) + 0.05
    dist = rng.uniform(6.0, 20.0, len(angles))
    boxes = np.zeros((len(angles), 9))
    boxes[:, 0], boxes[:, 1] = dist * np.cos(angles), dist * np.sin(angles)
    boxes[:, 2] = rng.uniform(0.3, 1.2, len(angles))
    boxes[:, 3:6] = rng.uniform(0.5, 4.0, (len(angles), 3))
    boxes[:, 6] = rng.uniform(-np.pi, np.pi, len(angles))
    boxes[:, 7:9] = rng.normal(0, 3, (len(angles), 2))
    labels = np.arange(len(angles)) % len(CLASSES)
    poses = [make_transform(yaw_to_quaternion(0.3), [100.0, 50.0, 0.0]),
             make_transform(yaw_to_quaternion(0.25), [100.0 - 4 * np.cos(0.3), 50.0 - 4 * np.sin(0.3), 0.0])]
    frames = []
    for t, pose in enumerate(poses):
        lidar_path = root / f"samples/LIDAR_TOP/f{t}.pcd.bin"
        lidar_path.parent.mkdir(parents=True, exist_ok=True)
        frames.append(dict(
            token=f"tok{t}", scene_token="scene", timestamp=1_000_000 - 500_000 * t, ego2global=pose,
            lidar=dict(path=f"samples/LIDAR_TOP/f{t}.pcd.bin", sensor2ego=LIDAR2EGO),
            cams={cam: camera(cam, pose, root, t, n) for n, cam in enumerate(CAMERAS)},
            ann=dict(boxes=boxes, labels=labels, num_lidar_pts=np.arange(len(angles)) % 3,
                     num_radar_pts=np.zeros(len(angles), dtype=int))))
    return frames, [True, True]


@pytest.fixture()
def scene(tmp_path):
    frames, valid = make_scene(tmp_path, np.random.default_rng(0))
    return tmp_path, frames, valid


def load(root, frames, valid) -> dict:
    results = {"frames": frames, "frame_valid": valid, "sample_idx": 0}
    results = LoadMultiViewImages(data_root=str(root))(results)
    return LoadAnnotations3D()(results)


def bilinear(img: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Image (H, W, 3) sampled at pixel coordinates ``uv`` (P, 2), corner-origin convention."""
    maps = (uv - 0.5).astype(np.float32)
    out = cv2.remap(img.astype(np.float32), maps[:, None, 0].copy(), maps[:, None, 1].copy(), cv2.INTER_LINEAR)
    return out[:, 0]


def centre_pixels(results: dict, boxes: np.ndarray, t: int, n: int, margin: float = 2.0) -> tuple:
    """Pixels (P, 2) of box centres in camera n of frame t (docs/internals.md formula), and a mask
    of those in front of the camera and at least ``margin`` pixels inside the image."""
    cur2cam = np.linalg.inv(results["ref2cur"][t] @ results["cam2ref"][t, n])
    p = boxes[:, :3] @ cur2cam[:3, :3].T + cur2cam[:3, 3]
    pix = p @ (results["ida"][t, n] @ results["intrinsics"][t, n]).T
    uv = pix[:, :2] / np.clip(pix[:, 2:], 1e-6, None)
    h, w = results["img_shape"]
    inside = (p[:, 2] > 0.5) & (uv[:, 0] > margin) & (uv[:, 0] < w - margin) & (uv[:, 1] > margin) & \
        (uv[:, 1] < h - margin)
    return uv, inside


def content_errors(before: dict, after: dict) -> np.ndarray:
    """|after - before| image values at every box centre visible in both, over all frames/cameras."""
    errors = []
    for t in range(len(before["frames"])):
        for n in range(len(CAMERAS)):
            # Shrinking averages pixels: stay clear of the original's border by a few pixels.
            uv0, in0 = centre_pixels(before, before["gt_boxes"], t, n, margin=4.0)
            uv1, in1 = centre_pixels(after, after["gt_boxes"], t, n)
            ok = in0 & in1
            if ok.any():
                v0 = bilinear(before["img"][t, n], uv0[ok])
                v1 = bilinear(after["img"][t, n], uv1[ok])
                errors.append(np.abs(v1 - v0).max(axis=1))
    return np.concatenate(errors) if errors else np.zeros(0)


TRAIN_IDA = dict(final_dim=(64, 112), resize_lim=(0.45, 1.3), bot_pct_lim=(0.0, 0.2), rot_lim=(-10.0, 10.0),
                 rand_flip=True, is_train=True)
TRAIN_BDA = dict(rot_lim=(-30.0, 30.0), scale_lim=(0.9, 1.1), flip_dx_ratio=0.5, flip_dy_ratio=0.5)


@pytest.mark.parametrize("seed", range(6))
def test_box_centres_land_on_same_content_after_augmentation(scene, seed):
    root, frames, valid = scene
    before = load(root, frames, valid)
    np.random.seed(seed)
    after = ImageAug3D(**TRAIN_IDA)(load(root, frames, valid))
    after = BEVAug3D(**TRAIN_BDA)(after)
    errors = content_errors(before, after)
    assert len(errors) >= 10  # enough centres were visible to make the check meaningful
    assert np.median(errors) < 1.5 and errors.max() < 4.0, errors


@pytest.fixture(scope="module")
def loaded_scene(tmp_path_factory):
    root = tmp_path_factory.mktemp("scene")
    frames, valid = make_scene(root, np.random.default_rng(0))
    return load(root, frames, valid)


@settings(max_examples=40, deadline=None)
@given(resize=st.floats(0.4, 1.5), crop=st.tuples(st.integers(-10, 60), st.integers(-10, 40)), flip=st.booleans(),
       rotate=st.floats(-30, 30), bev_rotate=st.floats(-180, 180), bev_scale=st.floats(0.8, 1.2),
       flip_dx=st.booleans(), flip_dy=st.booleans())
def test_any_augmentation_keeps_box_centres_on_their_content(loaded_scene, resize, crop, flip, rotate, bev_rotate,
                                                             bev_scale, flip_dx, flip_dy):
    """Property form of the key test: arbitrary image and BEV augmentation parameters."""
    before = loaded_scene
    image_aug = ImageAug3D(final_dim=(64, 112))
    image_aug.sample_augmentation = lambda h, w: ida_matrix(resize, crop, flip, rotate, (64, 112))
    bev_aug = BEVAug3D()
    bev_aug.sample_bda = lambda: bda_matrix(bev_rotate, bev_scale, flip_dx, flip_dy)
    after = bev_aug(image_aug(dict(before)))
    errors = content_errors(before, after)
    assume(len(errors) >= 3)
    assert errors.max() < 4.0, errors


def test_misaligned_ida_is_detected(scene):
    """Control: a one-pixel error in ``ida`` breaks the content check above."""
    root, frames, valid = scene
    before = load(root, frames, valid)
    np.random.seed(1)
    after = ImageAug3D(**TRAIN_IDA)(load(root, frames, valid))
    after["ida"] = np.array([[1.0, 0, 1.0], [0, 1, 0], [0, 0, 1]]) @ after["ida"]
    errors = content_errors(before, after)
    assert np.median(errors) > 5.0


def test_same_image_augmentation_for_all_frames_of_a_camera(scene):
    root, frames, valid = scene
    np.random.seed(3)
    out = ImageAug3D(**TRAIN_IDA)(load(root, frames, valid))
    assert out["img"].shape == (2, 6, 64, 112, 3) and out["img_shape"] == (64, 112)
    np.testing.assert_allclose(out["ida"][0], out["ida"][1])
    assert not np.allclose(out["ida"][0, 0], out["ida"][0, 1])  # cameras draw independently


def test_test_mode_image_augmentation_is_bevdepth_centre_crop(scene):
    root, frames, valid = scene
    aug = ImageAug3D(final_dim=(64, 112), bot_pct_lim=(0.0, 0.2), is_train=False)
    out = aug(load(root, frames, valid))
    resize = max(64 / HEIGHT, 112 / WIDTH)  # 0.7
    crop_y = int((1 - 0.1) * HEIGHT * resize) - 64
    crop_x = int((WIDTH * resize - 112) / 2)
    expected = np.array([[resize, 0, -crop_x], [0, resize, -crop_y], [0, 0, 1]])
    np.testing.assert_allclose(out["ida"][1, 4], expected)


@pytest.mark.parametrize("channels", [3, 1])
@pytest.mark.parametrize("resize", [0.7, 1.2])  # with and without the pre-shrink
def test_warp_into_a_given_array_equals_the_returned_warp(channels, resize):
    img = np.random.default_rng(1).integers(0, 256, size=(HEIGHT, WIDTH, channels), dtype=np.uint8)
    a = ida_matrix(resize, (5, 3), True, 4.0, (48, 80))
    expected = warp_image(img, a, (48, 80)).reshape(48, 80, channels)
    out = np.full((2, 48, 80, channels), 9, dtype=np.uint8)
    assert np.shares_memory(warp_image(img, a, (48, 80), out=out[1]), out[1])  # written in place
    np.testing.assert_array_equal(out[1], expected)
    assert (out[0] == 9).all()


def test_ida_matrix_flip_and_rotation_by_hand():
    # Flip: pixel centre u = 0.5 of a 10-wide crop goes to 9.5; v unchanged.
    a = ida_matrix(1.0, (0, 0), True, 0.0, (4, 10))
    np.testing.assert_allclose(a @ [0.5, 1.5, 1], [9.5, 1.5, 1])
    # Scale 2 then crop at (3, 1): u = 4 -> 8 - 3 = 5.
    np.testing.assert_allclose(ida_matrix(2.0, (3, 1), False, 0.0, (4, 10)) @ [4, 2, 1], [5, 3, 1])
    # 90 degrees about the centre (5, 2) of a 10x4 image: the centre stays, a point right of it
    # moves up on screen (BEVDepth's sign).
    r = ida_matrix(1.0, (0, 0), False, 90.0, (4, 10))
    np.testing.assert_allclose(r @ [5, 2, 1], [5, 2, 1], atol=1e-12)
    np.testing.assert_allclose(r @ [6, 2, 1], [5, 1, 1], atol=1e-12)


def test_bev_augmentation_moves_boxes_cameras_and_ref2cur_consistently(scene):
    root, frames, valid = scene
    before = load(root, frames, valid)
    np.random.seed(7)
    after = BEVAug3D(**TRAIN_BDA)(load(root, frames, valid))
    bda = after["bda"]
    scale = np.cbrt(abs(np.linalg.det(bda[:3, :3])))
    b0, b1 = before["gt_boxes"], after["gt_boxes"]
    np.testing.assert_allclose(b1[:, :3], b0[:, :3] @ bda[:3, :3].T)
    np.testing.assert_allclose(b1[:, 3:6], b0[:, 3:6] * scale)
    np.testing.assert_allclose(b1[:, 7:9], b0[:, 7:9] @ bda[:2, :2].T, atol=1e-12)
    heading = np.stack([np.cos(b0[:, 6]), np.sin(b0[:, 6])], 1) @ bda[:2, :2].T
    np.testing.assert_allclose(np.cos(b1[:, 6] - np.arctan2(heading[:, 1], heading[:, 0])), 1.0)
    np.testing.assert_allclose(after["cam2ref"], bda @ before["cam2ref"])
    # A static point of frame 1's reference frame: augmented ref2cur maps bda(p) to bda(ref2cur p).
    p = np.array([3.0, -2.0, 1.0, 1.0])
    np.testing.assert_allclose(after["ref2cur"][1] @ bda @ p, bda @ before["ref2cur"][1] @ p)
    np.testing.assert_allclose(after["ref2cur"][0], np.eye(4), atol=1e-12)


def test_bda_matrix_by_hand():
    np.testing.assert_allclose(bda_matrix(90.0, 2.0, False, False)[:3, :3] @ [1, 0, 0], [0, 2, 0], atol=1e-12)
    np.testing.assert_allclose(bda_matrix(0.0, 1.0, True, True)[:3, :3], np.diag([-1, -1, 1]))
    np.testing.assert_allclose(BEVAug3D(rot_lim=(-40, 40), is_train=False).sample_bda(), np.eye(4))


def test_loading_geometry(scene):
    root, frames, valid = scene
    out = load(root, frames, valid)
    assert out["img"].shape == (2, 6, HEIGHT, WIDTH, 3) and out["img"].dtype == np.uint8
    np.testing.assert_array_equal(out["img"][1, 3], texture(1, 3))
    np.testing.assert_allclose(out["cam2ref"][1, 2], frames[1]["cams"][CAMERAS[2]]["cam2ref"])
    np.testing.assert_allclose(out["time_offsets"], [0.0, 0.5])
    # ref2cur of frame 1: ego 4 m behind along its heading, turned by -0.05 rad.
    expected = invert_transform(frames[0]["ego2global"]) @ frames[1]["ego2global"]
    np.testing.assert_allclose(out["ref2cur"][1], expected)
    np.testing.assert_allclose(out["ref2cur"][1][:3, 3], [-4.0, 0.0, 0.0], atol=1e-12)


def test_missing_image_names_file_and_sample(scene):
    root, frames, valid = scene
    (root / frames[1]["cams"]["CAM_BACK"]["path"]).unlink()
    with pytest.raises(FileNotFoundError, match=r"CAM_BACK/f1\.png.*tok1"):
        load(root, frames, valid)


def test_missing_info_fields_are_named(scene):
    root, frames, valid = scene
    del frames[1]["cams"]["CAM_FRONT"]["cam2ref"]
    with pytest.raises(KeyError, match=r"sample 'tok1': info field cams\.CAM_FRONT\.cam2ref is missing"):
        load(root, frames, valid)
    del frames[0]["ann"]["labels"]
    with pytest.raises(KeyError, match=r"sample 'tok0': info field ann\.labels is missing"):
        LoadAnnotations3D()({"frames": frames})
    del frames[0]["lidar"]["sensor2ego"]
    results = LoadMultiViewImages(data_root=str(root))({"frames": frames[:1], "frame_valid": [True]})
    with pytest.raises(KeyError, match=r"info field lidar\.sensor2ego is missing"):
        PointsToDepthTargets(data_root=str(root))(results)


def test_annotation_filters(scene):
    _, frames, _ = scene
    boxes = frames[0]["ann"]["boxes"].copy()
    boxes[0, 7:9] = np.nan
    boxes[1, 8] = np.nan
    frames[0]["ann"]["boxes"] = boxes
    results = lambda: {"frames": frames, "frame_valid": [True], "sample_idx": 0}  # noqa: E731
    zero = LoadAnnotations3D()(results())
    np.testing.assert_array_equal(zero["gt_boxes"][:2, 7:9], 0.0)
    assert len(zero["gt_boxes"]) == 24
    drop = LoadAnnotations3D(nan_velocity="drop")(results())
    assert len(drop["gt_boxes"]) == 22 and not np.isnan(drop["gt_boxes"]).any()
    keep = LoadAnnotations3D(nan_velocity="keep")(results())
    assert np.isnan(keep["gt_boxes"][0, 7]) and np.isnan(keep["gt_boxes"][1, 8])
    cars = LoadAnnotations3D(classes=("car", "bus"))(results())
    assert set(cars["gt_labels"].tolist()) == {0, 3} and len(cars["gt_labels"]) == 6
    with_points = LoadAnnotations3D(min_points=1)(results())
    assert len(with_points["gt_boxes"]) == 16
    with pytest.raises(ValueError, match="unknown classes.*'lorry'"):
        LoadAnnotations3D(classes=("lorry",))


def test_annotations_must_load_before_bev_augmentation(scene):
    root, frames, valid = scene
    results = LoadMultiViewImages(data_root=str(root))({"frames": frames, "frame_valid": valid, "sample_idx": 0})
    np.random.seed(0)
    results = BEVAug3D(rot_lim=(10, 20))(results)
    with pytest.raises(ValueError, match="before BEVAug3D"):
        LoadAnnotations3D()(results)


def write_points(path, points_ref: np.ndarray):
    """Write reference-frame points as a LIDAR_TOP .pcd.bin (float32 x5, in the lidar frame)."""
    xyz = points_ref @ invert_transform(LIDAR2EGO)[:3, :3].T + invert_transform(LIDAR2EGO)[:3, 3]
    pts = np.concatenate([xyz, np.ones((len(xyz), 1)), np.zeros((len(xyz), 1))], 1).astype(np.float32)
    pts.tofile(path)


def test_depth_targets_by_hand(scene):
    """A point 10 m ahead of CAM_FRONT, a farther one on the same pixel, one too close."""
    root, frames, valid = scene
    cam = frames[0]["cams"]["CAM_FRONT"]
    cam_pts = np.array([[0.3, 0.2, 10.0], [0.45, 0.3, 15.0], [0.0, 0.0, 0.5]])  # the last: too close
    ref_pts = cam_pts @ cam["cam2ref"][:3, :3].T + cam["cam2ref"][:3, 3]
    write_points(root / frames[0]["lidar"]["path"], ref_pts)
    write_points(root / frames[1]["lidar"]["path"], ref_pts[:0])
    out = PointsToDepthTargets(data_root=str(root))(load(root, frames, valid))
    n = CAMERAS.index("CAM_FRONT")
    assert out["depth_gt"].shape == (2, 6, HEIGHT, WIDTH)
    # f = 85, principal point (81, 47): u = 81 + 85 * 0.03 = 83.55, v = 47 + 85 * 0.02 = 48.7.
    row, col = 48, 83
    assert out["depth_gt"][0, n, row, col] == pytest.approx(10.0, abs=1e-5)
    assert np.count_nonzero(out["depth_gt"]) == 1


@pytest.mark.parametrize("seed", range(3))
def test_depth_targets_follow_augmentation(scene, seed):
    """Lidar points at box centres: after image and BEV augmentation each lands on its box's pixel."""
    root, frames, valid = scene
    for t in range(2):
        centres_t = np.linalg.inv(load(root, frames, valid)["ref2cur"][t]) @ np.c_[
            frames[0]["ann"]["boxes"][:, :3], np.ones(24)].T
        write_points(root / frames[t]["lidar"]["path"], centres_t[:3].T)
    np.random.seed(seed)
    results = BEVAug3D(**TRAIN_BDA)(ImageAug3D(**TRAIN_IDA)(load(root, frames, valid)))
    results = PointsToDepthTargets(data_root=str(root), min_depth=0.5)(results)
    hits = 0
    for t in range(2):
        for n in range(6):
            uv, inside = centre_pixels(results, results["gt_boxes"], t, n)
            cur2cam = np.linalg.inv(results["ref2cur"][t] @ results["cam2ref"][t, n])
            z = (results["gt_boxes"][:, :3] @ cur2cam[:3, :3].T + cur2cam[:3, 3])[:, 2]
            for k in np.flatnonzero(inside):
                got = results["depth_gt"][t, n, int(uv[k, 1]), int(uv[k, 0])]
                assert got == pytest.approx(z[k], rel=1e-5) or got < z[k]  # a nearer point may share it
                hits += got == pytest.approx(z[k], rel=1e-5)
    assert hits >= 10


def test_downsampled_depth_targets_are_the_min_pooled_per_pixel_map(synthetic_root):
    """downsample=s keeps each s x s patch's nearest point: the per-pixel map min-pooled, bit for bit,
    so the depth loss's one-hot targets are the same either way."""
    from dort_plugin.datasets.nuscenes_dataset import NuScenesDataset
    from dort_plugin.models.view_transformers import depth_targets

    def samples(downsample):
        pipeline = [dict(type="LoadMultiViewImages"), dict(type="LoadAnnotations3D"),
                    dict(type="ImageAug3D", final_dim=(96, 160), resize_lim=(0.8, 1.2), rot_lim=(-5, 5),
                         rand_flip=True), dict(type="BEVAug3D", **TRAIN_BDA),
                    dict(type="PointsToDepthTargets", downsample=downsample)]
        ds = NuScenesDataset(synthetic_root, synthetic_version(synthetic_root), "all", num_frames=2,
                             pipeline=pipeline)
        out = []
        for i in (0, 5):
            np.random.seed(i)
            out.append(ds[i]["depth_gt"])
        return out

    for full, pooled in zip(samples(1), samples(16)):
        assert full.shape == (2, 6, 96, 160) and pooled.shape == (2, 6, 6, 10) and pooled.dtype == np.float32
        patches = full.reshape(2, 6, 6, 16, 10, 16).swapaxes(3, 4).reshape(2, 6, 6, 10, 256)
        nearest = np.where(patches > 0, patches, np.inf).min(-1)
        expected = np.where(np.isfinite(nearest), nearest, 0.0).astype(np.float32)
        np.testing.assert_array_equal(pooled, expected)
        assert (pooled > 0).mean() > 0.2      # the lidar reaches many cells: the check compares values
        dbound = (1.0, 60.0, 0.5)
        assert torch.equal(depth_targets(torch.from_numpy(full).flatten(0, 1), 16, dbound),
                           depth_targets(torch.from_numpy(pooled).flatten(0, 1), 1, dbound))


def test_depth_targets_of_the_first_frames_only(scene):
    root, frames, valid = scene
    rng = np.random.default_rng(1)
    for t in range(2):   # a different cloud per frame, all around the ego
        write_points(root / frames[t]["lidar"]["path"], rng.uniform([-30, -30, -1], [30, 30, 3], (4000, 3)))
    every = PointsToDepthTargets(data_root=str(root))(load(root, frames, valid))["depth_gt"]
    first = PointsToDepthTargets(data_root=str(root), num_frames=1)(load(root, frames, valid))["depth_gt"]
    assert len(frames) > 1 and every.shape == (len(frames), *first.shape[1:]) and first.shape[0] == 1
    np.testing.assert_array_equal(first[0], every[0])
    assert np.count_nonzero(every[0]) > 100 and np.count_nonzero(every[1]) > 100
    assert not np.array_equal(every[0], every[1])
    many = PointsToDepthTargets(data_root=str(root), num_frames=5)(load(root, frames, valid))["depth_gt"]
    np.testing.assert_array_equal(many, every)   # more than the sample holds: all of them
    for bad in (0, -1, 1.0, True, "1"):
        with pytest.raises(ValueError, match="num_frames must be an integer >= 1 or None"):
            PointsToDepthTargets(num_frames=bad)


def test_depth_targets_downsample_must_divide_the_image(scene):
    root, frames, valid = scene
    for bad in (0, 2.0, True):
        with pytest.raises(ValueError, match="downsample must be an integer"):
            PointsToDepthTargets(downsample=bad)
    with pytest.raises(ValueError, match=r"downsample=7.*'tok0'.*96x160, not a multiple of 7"):
        PointsToDepthTargets(data_root=str(root), downsample=7)(load(root, frames, valid))
    # The hand test's points (pixel (48, 83) at 10 m, a farther one on it): cell (48 // 16, 83 // 16).
    cam = frames[0]["cams"]["CAM_FRONT"]
    cam_pts = np.array([[0.3, 0.2, 10.0], [0.45, 0.3, 15.0]])
    write_points(root / frames[0]["lidar"]["path"], cam_pts @ cam["cam2ref"][:3, :3].T + cam["cam2ref"][:3, 3])
    write_points(root / frames[1]["lidar"]["path"], cam_pts[:0])
    out = PointsToDepthTargets(data_root=str(root), downsample=16)(load(root, frames, valid))
    assert out["depth_gt"].shape == (2, 6, 6, 10)
    assert out["depth_gt"][0, CAMERAS.index("CAM_FRONT"), 3, 5] == pytest.approx(10.0, abs=1e-5)
    assert np.count_nonzero(out["depth_gt"]) == 1


def test_points_near_an_image_hold_every_point_the_exact_projection_keeps():
    """The cheap all-camera cull keeps a superset of what project_points keeps (and not much more)."""
    from dort_plugin.datasets.transforms.depth import _points_near_image
    from dort_plugin.structures.camera import project_points
    rng = np.random.default_rng(0)
    xyz = rng.uniform(-40, 40, (20000, 3))
    yaws = np.linspace(0, 2 * np.pi, 6, endpoint=False) + rng.normal(0, 0.1, 6)
    cam2ref = np.stack([_camera(y, rng) for y in yaws])
    K = np.tile(np.array([[400.0, 0, 200], [0, 400, 112], [0, 0, 1]]), (6, 1, 1))
    ida = np.stack([np.array([[s, 0, dx], [0, s, dy], [0, 0, 1]]) for s, dx, dy in rng.uniform(0.5, 1.2, (6, 3))])
    near = _points_near_image(xyz, K, cam2ref, ida, 400, 224)
    for n in range(6):
        _, _, mask = project_points(xyz, K[n], cam2ref[n], ida[n], image_size=(400, 224), min_depth=1.0)
        kept = np.flatnonzero(mask)
        assert len(kept) > 100 and np.isin(kept, near[n]).all()
        assert len(near[n]) < 1.1 * len(kept) + 50  # a one-pixel margin, not half of space


def _camera(yaw: float, rng) -> np.ndarray:
    """cam2ref of a camera looking along ``yaw`` in the ground plane (OpenCV axes), near the origin."""
    forward = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    right = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    down = np.array([0.0, 0.0, -1.0])
    t = np.eye(4)
    t[:3, :3] = np.stack([right, down, forward], axis=1)
    t[:3, 3] = rng.normal(0, 1, 3)
    return t


def test_depth_map_keeps_nearest_point_per_pixel():
    uv = np.array([[1.2, 0.7], [1.9, 0.1], [0.5, 2.5]])
    out = depth_map(uv, np.array([7.0, 3.0, 5.0]), 3, 2)
    np.testing.assert_array_equal(out, [[0, 3], [0, 0], [5, 0]])


@pytest.mark.parametrize("downsample", [1, 4])
def test_depth_map_equals_a_loop_over_the_points(downsample):
    # Many points per cell, float64 depths (as the projection gives them): each cell holds the
    # float32 of its nearest point's depth, the rest 0.
    rng = np.random.default_rng(0)
    uv = np.stack([rng.uniform(0, 16, 500), rng.uniform(0, 8, 500)], 1)
    depth = rng.uniform(1.0, 60.0, 500)
    expected = np.zeros((8 // downsample, 16 // downsample), dtype=np.float32)
    nearest = {}
    for (u, v), z in zip(uv, depth):
        cell = (int(v) // downsample, int(u) // downsample)
        nearest[cell] = min(nearest.get(cell, np.inf), z)
    for cell, z in nearest.items():
        expected[cell] = np.float32(z)
    out = depth_map(uv, depth, 8, 16, downsample)
    assert out.dtype == np.float32
    np.testing.assert_array_equal(out, expected)
    assert len(nearest) < len(depth) / 3              # cells shared by several points


def test_missing_lidar_names_file_and_sample(scene):
    root, frames, valid = scene
    with pytest.raises(FileNotFoundError, match=r"LIDAR_TOP/f0\.pcd\.bin.*tok0"):
        PointsToDepthTargets(data_root=str(root))(load(root, frames, valid))


def test_image_cache_reads_each_file_once_up_to_its_limit(scene, monkeypatch):
    root, frames, valid = scene
    reads = []
    real = loading.read_image
    monkeypatch.setattr(loading, "read_image", lambda path, what: (reads.append(path), real(path, what))[1])
    plain = LoadMultiViewImages(data_root=str(root))
    nbytes = HEIGHT * WIDTH * 3
    cached = LoadMultiViewImages(data_root=str(root), cache_mb=12.5 * nbytes / 2**20)  # room for 12 of 12
    results = {"frames": frames, "frame_valid": valid, "sample_idx": 0}
    first, second = cached(dict(results)), cached(dict(results))
    assert len(reads) == 12 and len(set(reads)) == 12  # the second sample read nothing
    expected = plain(dict(results))["img"]
    for out in (first, second):
        np.testing.assert_array_equal(out["img"], expected)
        assert out["img"].flags.writeable  # a copy: the cached images themselves stay read-only
    # A limit of 5 images keeps the first 5 and reads the other 7 every time.
    small = LoadMultiViewImages(data_root=str(root), cache_mb=5.5 * nbytes / 2**20)
    reads.clear()
    small(dict(results)), small(dict(results))
    assert len(reads) == 12 + 7 and small._cached_bytes == 5 * nbytes
    with pytest.raises(ValueError, match="cache_mb"):
        LoadMultiViewImages(cache_mb=-1)


@pytest.mark.parametrize("shape", [(2, 6, 64, 112, 3), (1, 5, 7, 1), (3, 4, 4), (2, 9, 11, 4)])
def test_uint8_channels_first_equals_numpys_transpose(shape):
    img = np.random.default_rng(0).integers(0, 256, size=shape, dtype=np.uint8)
    for src in (img, img[..., ::-1, :]):  # contiguous, and a view with negative strides
        expected = np.ascontiguousarray(np.moveaxis(src, -1, -3))
        out = uint8_channels_first(src)
        assert out.flags.c_contiguous and out.dtype == np.uint8
        np.testing.assert_array_equal(out, expected)


def test_pack_and_collate_give_the_batch_layout(scene):
    root, frames, valid = scene
    write_points(root / frames[0]["lidar"]["path"], np.array([[10.0, 0.0, 1.0]]))
    write_points(root / frames[1]["lidar"]["path"], np.array([[10.0, 0.0, 1.0]]))
    pipeline = [dict(type="LoadMultiViewImages", data_root=str(root)), dict(type="LoadAnnotations3D"),
                dict(type="ImageAug3D", **TRAIN_IDA), dict(type="BEVAug3D", **TRAIN_BDA),
                dict(type="PointsToDepthTargets", data_root=str(root)), dict(type="NormalizeMultiViewImages"),
                dict(type="PackDetInputs")]
    transforms = [TRANSFORMS.build(cfg) for cfg in pipeline]
    samples = []
    for i in range(2):
        results = {"frames": frames, "frame_valid": [True, i == 0], "sample_idx": i}
        for t in transforms:
            results = t(results)
        samples.append(results)
    batch = collate(samples)
    assert batch["img"].shape == (2, 2, 6, 3, 64, 112) and batch["img"].dtype == torch.float32
    for key, shape in [("intrinsics", (3, 3)), ("ida", (3, 3)), ("cam2ref", (4, 4))]:
        assert batch[key].shape == (2, 2, 6, *shape) and batch[key].dtype == torch.float32
    assert batch["ref2cur"].shape == (2, 2, 4, 4) and batch["bda"].shape == (2, 4, 4)
    assert batch["depth_gt"].shape == (2, 2, 6, 64, 112)
    assert batch["frame_valid"].tolist() == [[True, True], [True, False]]
    np.testing.assert_allclose(batch["time_offsets"], [[0, 0.5], [0, 0.5]])
    assert len(batch["gt_boxes"]) == 2 and batch["gt_boxes"][0].shape == (24, 9)
    assert batch["gt_labels"][0].dtype == torch.int64
    meta = batch["metas"][1]
    assert meta["sample_token"] == "tok0" and meta["sample_idx"] == 1
    np.testing.assert_allclose(meta["ego2global"], frames[0]["ego2global"])
    np.testing.assert_allclose(batch["bda"][1].numpy(), meta["bda"], atol=1e-6)
    assert meta["img_norm"]["to_rgb"]


def test_normalize_converts_bgr_to_rgb_then_standardises():
    img = np.zeros((1, 1, 2, 2, 3), dtype=np.uint8)
    img[..., 0], img[..., 2] = 10, 200  # B, R
    out = NormalizeMultiViewImages(mean=(100, 50, 20), std=(2, 1, 4))({"img": img})
    assert out["img"].dtype == np.float32
    np.testing.assert_allclose(out["img"][0, 0, 0, 0], [(200 - 100) / 2, (0 - 50) / 1, (10 - 20) / 4])


def test_collate_names_key_and_samples_on_shape_mismatch():
    a = {"img": torch.zeros(1, 6, 3, 4, 4), "metas": {"sample_token": "a"}}
    b = {"img": torch.zeros(1, 6, 3, 4, 5), "metas": {"sample_token": "b"}}
    with pytest.raises(ValueError, match=r"'img' differs.*'a'.*'b'"):
        collate([a, b])


def synthetic_version(root) -> str:
    return next(p.name for p in root.iterdir() if p.name.startswith("v1.0"))


def test_train_pipeline_on_synthetic_data_gives_the_batch_layout(synthetic_root):
    from dort_plugin.datasets.nuscenes_dataset import NuScenesDataset
    pipeline = [dict(type="LoadMultiViewImages"), dict(type="LoadAnnotations3D"),
                dict(type="ImageAug3D", final_dim=(96, 160), resize_lim=(0.8, 1.0), rand_flip=True),
                dict(type="BEVAug3D", **TRAIN_BDA), dict(type="PointsToDepthTargets"),
                dict(type="NormalizeMultiViewImages"), dict(type="PackDetInputs")]
    ds = NuScenesDataset(synthetic_root, synthetic_version(synthetic_root), "all", num_frames=3, pipeline=pipeline)
    np.random.seed(0)
    inside = next(i for i in range(len(ds)) if all(ds.get_frames(i)[1]))  # has two past frames
    batch = collate([ds[0], ds[inside]])
    assert batch["img"].shape == (2, 3, 6, 3, 96, 160)
    assert batch["depth_gt"].shape == (2, 3, 6, 96, 160)
    assert batch["frame_valid"][0].tolist() == [True, False, False]  # first sample of a scene
    assert batch["frame_valid"][1].all()
    depth = batch["depth_gt"][batch["depth_gt"] > 0]
    assert (batch["depth_gt"] > 0).flatten(3).any(-1).all()          # every image gets lidar depth
    assert depth.min() >= 1.0 and depth.max() < 120.0
    for boxes, labels in zip(batch["gt_boxes"], batch["gt_labels"]):
        assert boxes.shape[1] == 9 and len(boxes) == len(labels) > 0 and torch.isfinite(boxes).all()
    # The sample's ego moved: ref2cur of the previous frame is a real motion, identity at t = 0.
    torch.testing.assert_close(batch["ref2cur"][1, 0], torch.eye(4), atol=1e-5, rtol=0)
    assert batch["ref2cur"][1, 1, :2, 3].norm() > 0.5
    torch.testing.assert_close(batch["time_offsets"][1], torch.tensor([0.0, 0.5, 1.0]), atol=0.02, rtol=0)


def test_cbgs_on_the_synthetic_dataset(synthetic_root):
    from dort_plugin.datasets.nuscenes_dataset import NuScenesDataset
    from dort_plugin.datasets.samplers import CBGSSampler
    ds = NuScenesDataset(synthetic_root, synthetic_version(synthetic_root), "train")
    sampler = CBGSSampler(ds, seed=0, rank=0, world_size=1, shuffle=False)
    indices = np.array(list(sampler)).reshape(len(sampler.class_samples), sampler.draws_per_class)
    assert len(sampler.class_samples) == len(CLASSES)  # every synthetic scene holds all classes
    for c, draws in zip(sampler.class_samples, indices):  # one block of equal draws per class
        assert all(c in set(ds.infos[i]["ann"]["labels"].tolist()) for i in draws)
