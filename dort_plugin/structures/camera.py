"""Pinhole projection of points and boxes into (augmented) camera images, numpy or torch.

Cameras follow OpenCV (x right, y down, z forward = depth). Pixels are ``(u, v)`` with ``u``
along the width and the origin at the top-left pixel's *corner*: pixel ``(j, i)`` covers
``[j, j + 1) x [i, i + 1)``, so a point is inside a ``W x H`` image when ``0 <= u < W`` and
``0 <= v < H``. The network's intrinsics are ``ida @ K`` (see ``docs/conventions.md``).
"""
from __future__ import annotations

from dort_plugin.structures.backend import as_float, as_like, namespace
from dort_plugin.structures.boxes import box_corners, check_boxes
from dort_plugin.utils.precision import float32

DEFAULT_MIN_DEPTH = 1e-3  # metres: points closer than this (or behind) are not projectable


@float32
def augmented_intrinsics(K, ida=None):
    """Intrinsics ``ida @ K`` (..., 3, 3) of the augmented image (``K`` itself without ``ida``)."""
    return K if ida is None else as_like(ida, K) @ K


@float32
def project_points(points, K, cam2ref=None, ida=None, image_size=None,
                   min_depth: float = DEFAULT_MIN_DEPTH):
    """Project 3D points to pixels.

    Args:
        points: (..., P, 3) points in the camera frame, or in the reference frame when
            ``cam2ref`` is given.
        K: (..., 3, 3) intrinsics of the original image (leading dims broadcast with ``points``').
        cam2ref: optional (..., 4, 4) camera -> reference transform (``bda`` may be applied; any
            invertible affine transform works).
        ida: optional (..., 3, 3) image augmentation (original -> augmented pixels).
        image_size: optional ``(width, height)`` of the (augmented) image for the inside mask.
        min_depth: depth (m) below which a point counts as behind the camera.

    Returns:
        uv: (..., P, 2) pixel coordinates (depth clamped at ``min_depth`` so they stay finite).
        depth: (..., P) camera z.
        mask: (..., P) bool, depth > ``min_depth`` and (with ``image_size``) inside the image.
    """
    points = as_float(points)
    xp = namespace(points)
    K = augmented_intrinsics(as_like(K, points), ida)
    if points.shape[-1] != 3 or K.shape[-2:] != (3, 3):
        raise ValueError(f"points must be (..., 3) and K (..., 3, 3), got {tuple(points.shape)} "
                         f"and {tuple(K.shape)}")
    if cam2ref is not None:
        ref2cam = xp.linalg.inv(as_like(cam2ref, points))
        points = points @ ref2cam[..., :3, :3].swapaxes(-1, -2) + ref2cam[..., None, :3, 3]
    depth = points[..., 2]
    pix = points @ K.swapaxes(-1, -2)                                    # (..., P, 3)
    uv = pix[..., :2] / xp.clip(depth, min_depth, None)[..., None]
    mask = depth > min_depth
    if image_size is not None:
        width, height = image_size
        mask = mask & (uv[..., 0] >= 0) & (uv[..., 0] < width) & (uv[..., 1] >= 0) & \
            (uv[..., 1] < height)
    return uv, depth, mask


def project_boxes(boxes, K, cam2ref=None, ida=None, image_size=None,
                  min_depth: float = DEFAULT_MIN_DEPTH):
    """Project the corners of boxes (N, 9) into one camera.

    Args:
        boxes: (N, 9) in the reference frame (camera frame without ``cam2ref``).
        K, cam2ref, ida, image_size, min_depth: as in :func:`project_points`, for one camera
            (``K`` (3, 3), ``cam2ref`` (4, 4), ``ida`` (3, 3)).

    Returns:
        uv: (N, 8, 2) corner pixels, corner order of ``boxes.CORNER_SIGNS``.
        depth: (N, 8) corner depths.
        visible: (N,) bool, every corner in front of the camera and (with ``image_size``) at
            least one corner inside the image.
    """
    corners = box_corners(check_boxes(boxes))                           # (N, 8, 3)
    uv, depth, inside = project_points(corners, K, cam2ref, ida, image_size, min_depth)
    xp = namespace(uv)
    visible = xp.all(depth > min_depth, axis=-1) & xp.any(inside, axis=-1)
    return uv, depth, visible
