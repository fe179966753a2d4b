"""Depth targets: key-frame LIDAR_TOP points projected into every augmented image (BEVDepth)."""
from __future__ import annotations

import os

import numpy as np

from dort_plugin.datasets.transforms.loading import info_field, resolve_path
from dort_plugin.registry import TRANSFORMS
from dort_plugin.structures.camera import project_points
from dort_plugin.structures.transforms import apply_transform

POINT_DIMS = 5  # nuScenes .pcd.bin: x, y, z, intensity, ring index (float32)


def load_lidar_points(path: str, token) -> np.ndarray:
    """Points (P, 5) float32 of a nuScenes ``.pcd.bin`` file; errors name the file and sample."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: LIDAR_TOP points of sample {token!r} are missing")
    raw = np.fromfile(path, dtype=np.float32)
    if raw.size % POINT_DIMS:
        raise ValueError(f"{path}: {raw.size} float32 values is not a multiple of {POINT_DIMS} "
                         f"(sample {token!r}); expected x, y, z, intensity, ring per point")
    return raw.reshape(-1, POINT_DIMS)


def depth_map(uv: np.ndarray, depth: np.ndarray, height: int, width: int, downsample: int = 1) -> np.ndarray:
    """Sparse depth image (H / s, W / s) float32: the nearest point per ``s x s`` patch of pixels
    (per pixel for ``s = 1``), 0 where there is none.

    Args:
        uv: (P, 2) pixel coordinates of points already inside the image.
        depth: (P,) their depths.
        height, width: the image size, multiples of ``downsample``.
        downsample: patch size ``s``. The nearest depth of a patch is the minimum of its pixels'
            nearest depths, so this equals min-pooling the ``s = 1`` map over the patches (as
            ``depth_loss`` does), bit for bit: rounding to float32 keeps the order.
    """
    h, w = height // downsample, width // downsample
    cols = np.floor(uv[:, 0]).astype(np.int64) // downsample
    rows = np.floor(uv[:, 1]).astype(np.int64) // downsample
    # An unbuffered minimum per cell (about 14x faster than sorting the points by cell and depth).
    # Rounding each depth to float32 first gives the rounded minimum: rounding keeps the order.
    out = np.full(h * w, np.inf, dtype=np.float32)
    np.minimum.at(out, rows * w + cols, np.asarray(depth, dtype=np.float32))
    out[out == np.inf] = 0.0
    return out.reshape(h, w)


def _points_near_image(xyz: np.ndarray, K: np.ndarray, cam2ref: np.ndarray, ida: np.ndarray,
                       width: int, height: int, margin: float = 1.0) -> list:
    """Per camera, the indices of the points that may project inside its image.

    One matrix product projects the points into every camera at once (``ida @ K @ ref2cam``, a
    different order of operations than :func:`project_points`), and a point is kept when it lies
    ``margin`` pixels or less outside the image and in front of the camera: a superset of the
    points :func:`project_points` keeps, which then runs on a sixth of the points instead of all.

    Args:
        xyz: (P, 3) reference-frame points; K, ida: (N, 3, 3); cam2ref: (N, 4, 4).
    """
    proj = (ida @ K) @ np.linalg.inv(cam2ref)[:, :3, :]                 # (N, 3, 4)
    # (N, 3, P): each camera's u, v, z rows contiguous, so the tests below stream through memory.
    # The offset is added in place: no second (3N, P) array (on a fresh allocation its page faults
    # cost more than the product).
    pix = proj[:, :, :3].reshape(-1, 3) @ xyz.T
    pix += proj[:, :, 3].reshape(-1, 1)
    pix = pix.reshape(len(proj), 3, -1)
    near = []
    for u_pix, v_pix, z in pix:              # z: camera depth (the last rows of ida and K are 0, 0, 1)
        # Inside without dividing by z: -margin <= u / z < width + margin, for z > 0.
        keep = np.flatnonzero(z > 0)
        u_pix, v_pix, z = u_pix.take(keep), v_pix.take(keep), z.take(keep)
        inside = (u_pix >= -margin * z) & (u_pix < (width + margin) * z) & \
            (v_pix >= -margin * z) & (v_pix < (height + margin) * z)
        near.append(keep[inside])
    return near


@TRANSFORMS.register_module()
class PointsToDepthTargets:
    """``depth_gt`` (T', N, H / s, W / s) float32: camera depth (metres) of each frame's lidar points.

    Each frame's key-frame points go lidar -> that frame's reference frame (the lidar's ego) ->
    ``bda`` -> camera via the augmented ``cam2ref``, then to pixels by ``ida @ K``; the nearest
    point wins a pixel. Must run after ``ImageAug3D`` (and after or before ``BEVAug3D``: the
    ``bda`` cancels out).

    ``downsample=s`` keeps the nearest point of each ``s x s`` patch, as mmdet3d's BEVDet
    ``PointToMultiViewDepth(downsample)`` does: at the depth net's stride that is the map the depth
    loss min-pools to (``LSSViewTransformer.loss`` takes either), so the targets are the same
    while the loader builds, and hands to the step, ``s^2`` times fewer pixels.

    Args:
        data_root: dataset root the info paths are relative to (default: ``results['data_root']``).
        min_depth: ignore points closer than this (metres; BEVDepth uses 1 m, the ego's body).
        max_depth: ignore points farther than this (``None``: no limit).
        downsample: patch size ``s`` of the map (1: per pixel); the image size must be a multiple.
        num_frames: targets for the first ``T'`` frames only (the current one first; ``None``: all
            ``T``). BEVDepth supervises the depth of the current frame alone when it runs the past
            frames without gradients (``detach_past``, the default), as the official BEVDepth
            projects the lidar into the key frame's images only: the shipped pipelines set 1, which
            halves this transform's work for two frames and changes no loss.
    """

    def __init__(self, data_root: str | None = None, min_depth: float = 1.0, max_depth: float | None = None,
                 downsample: int = 1, num_frames: int | None = None):
        if isinstance(downsample, bool) or not isinstance(downsample, int) or downsample < 1:
            raise ValueError(f"PointsToDepthTargets: downsample must be an integer >= 1, got {downsample!r}")
        if num_frames is not None and (isinstance(num_frames, bool) or not isinstance(num_frames, int)
                                       or num_frames < 1):
            raise ValueError(f"PointsToDepthTargets: num_frames must be an integer >= 1 or None, got {num_frames!r}")
        self.data_root = data_root
        self.min_depth = float(min_depth)
        self.max_depth = max_depth
        self.downsample = downsample
        self.num_frames = num_frames

    def __call__(self, results: dict) -> dict:
        height, width = results["img_shape"]
        s = self.downsample
        if height % s or width % s:
            raise ValueError(f"PointsToDepthTargets(downsample={s}): the augmented image of sample "
                             f"{results['frames'][0].get('token')!r} is {height}x{width}, not a multiple of {s}")
        bda = results["bda"]
        frames = results["frames"][:self.num_frames]
        out = np.zeros((len(frames), results["cam2ref"].shape[1], height // s, width // s), dtype=np.float32)
        for t, info in enumerate(frames):
            path = info_field(info, "lidar", "path")
            lidar2ref = np.asarray(info_field(info, "lidar", "sensor2ego"), dtype=np.float64)
            points = load_lidar_points(resolve_path(results, path, self.data_root), info.get("token"))
            xyz = apply_transform(bda @ lidar2ref, points[:, :3])
            K, cam2ref, ida = results["intrinsics"][t], results["cam2ref"][t], results["ida"][t]
            for n, idx in enumerate(_points_near_image(xyz, K, cam2ref, ida, width, height)):
                # The exact projection, on the few points that may fall in this image.
                uv, depth, mask = project_points(xyz[idx], K[n], cam2ref[n], ida[n],
                                                 image_size=(width, height), min_depth=self.min_depth)
                if self.max_depth is not None:
                    mask &= depth <= self.max_depth
                out[t, n] = depth_map(uv[mask], depth[mask], height, width, s)
        results["depth_gt"] = out
        return results

    def __repr__(self):
        return (f"PointsToDepthTargets(data_root={self.data_root!r}, min_depth={self.min_depth}, "
                f"max_depth={self.max_depth}, downsample={self.downsample}, num_frames={self.num_frames})")
