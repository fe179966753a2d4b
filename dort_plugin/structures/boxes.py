"""3D boxes ``(N, 9)``: ``x, y, z, l, w, h, yaw, vx, vy`` (see ``docs/conventions.md``).

``x, y, z`` is the gravity centre, ``l`` lies along the heading, ``w`` across it, ``h`` vertical,
``yaw`` is counter-clockwise about +z from +x, ``vx, vy`` are m/s in the frame's axes. Every
function accepts a numpy array or a torch tensor and returns the same type (torch results are
differentiable and stay on the input's device). Extra columns beyond the nine are carried along.
"""
from __future__ import annotations

import math

import numpy as np

from dort_plugin.structures.backend import as_float, as_like, namespace
from dort_plugin.utils.precision import float32

# Column indices of the box layout.
X, Y, Z, L, W, H, YAW, VX, VY = range(9)
BOX_DIM = 9

# Unit-box corner signs along (length, width, height). Bottom face 0-3 then top face 4-7, each
# counter-clockwise seen from above, starting at the front-left corner:
#   0 front-left, 1 rear-left, 2 rear-right, 3 front-right (bottom); 4-7 the same on top.
# The front face (+x of the box) is 0, 3, 7, 4; edges are i-(i+1)%4 on each face and i-(i+4).
CORNER_SIGNS = (
    (0.5, 0.5, -0.5), (-0.5, 0.5, -0.5), (-0.5, -0.5, -0.5), (0.5, -0.5, -0.5),
    (0.5, 0.5, 0.5), (-0.5, 0.5, 0.5), (-0.5, -0.5, 0.5), (0.5, -0.5, 0.5),
)
_CORNER_SIGNS = np.array(CORNER_SIGNS)
_BEV_SIGNS = _CORNER_SIGNS[:4, :2]
# Edges of the box as corner-index pairs (for drawing): bottom, top, verticals.
BOX_EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4),
             (0, 4), (1, 5), (2, 6), (3, 7))


def check_boxes(boxes, name: str = "boxes"):
    """Return ``boxes`` as a float array, raising if it is not ``(N, >=9)``."""
    boxes = as_float(boxes)
    if boxes.ndim != 2 or boxes.shape[1] < BOX_DIM:
        raise ValueError(f"{name} must have shape (N, {BOX_DIM}), got {tuple(boxes.shape)}")
    return boxes


def limit_yaw(yaw, offset: float = 0.5, period: float = 2 * math.pi):
    """Wrap angles into ``[-offset * period, (1 - offset) * period)``; the default is [-pi, pi).

    Args:
        yaw: angles (...,) in radians, numpy or torch.
    """
    xp = namespace(yaw)
    return yaw - xp.floor(yaw / period + offset) * period


def rotate_bev(xy, angle):
    """BEV vectors ``xy`` (..., 2) turned counter-clockwise by ``angle`` radians (broadcast against
    ``xy[..., 0]``); numpy or torch."""
    xp = namespace(xy)
    cos, sin = xp.cos(angle), xp.sin(angle)
    return xp.stack([xy[..., 0] * cos - xy[..., 1] * sin, xy[..., 0] * sin + xy[..., 1] * cos], axis=-1)


def _place_bev(local, boxes):
    """Offsets (N, K, 2) in each box's own axes rotated by its yaw and moved to its BEV centre."""
    return rotate_bev(local, boxes[:, YAW][:, None]) + boxes[:, None, X:Y + 1]


def box_corners(boxes):
    """Corners (N, 8, 3) of boxes (N, 9), in the order of ``CORNER_SIGNS``.

    Bottom face 0-3 then top face 4-7, each counter-clockwise seen from above starting at the
    front-left corner.
    """
    boxes = check_boxes(boxes)
    xp = namespace(boxes)
    local = as_like(_CORNER_SIGNS, boxes)[None] * boxes[:, None, L:H + 1]   # (N, 8, 3)
    z = local[..., 2:] + boxes[:, None, Z:Z + 1]
    return xp.concatenate([_place_bev(local, boxes), z], axis=-1)


def bev_corners(boxes):
    """Bird's-eye-view corners (N, 4, 2) of boxes (N, 9), counter-clockwise from front-left."""
    boxes = check_boxes(boxes)
    local = as_like(_BEV_SIGNS, boxes)[None] * boxes[:, None, L:W + 1]     # (N, 4, 2)
    return _place_bev(local, boxes)


@float32
def transform_boxes(boxes, transform):
    """Boxes (N, 9) mapped by a 4x4 transform: centre, yaw, velocity (and size) together.

    The centre is transformed as a point, the velocity as a vector (rotation only, no
    translation), the yaw as the heading of the transformed +l axis. A similarity (``bda`` with
    scale or flip) scales the sizes and velocities and mirrors the yaw; the z axis is assumed to
    stay vertical (small pitch and roll of ego poses are projected onto the ground, as the
    nuScenes devkit does with quaternion yaws).

    Args:
        boxes: (N, 9) (extra columns are copied).
        transform: (4, 4) or (N, 4, 4) ``a2b`` matrix; numpy or torch, converted to ``boxes``'
            type, dtype and device.

    Returns:
        (N, 9) boxes in frame ``b``, same type as ``boxes``.
    """
    boxes = check_boxes(boxes)
    xp = namespace(boxes)
    t = as_like(transform, boxes)
    if t.shape[-2:] != (4, 4):
        raise ValueError(f"transform must be 4x4 (or N x 4 x 4), got {tuple(t.shape)}")
    rot = t[..., :3, :3]
    rot = rot if rot.ndim == 3 else rot[None]                          # (N or 1, 3, 3)
    trans = t[..., :3, 3]
    trans = trans if trans.ndim == 2 else trans[None]                  # (N or 1, 3)

    # Centre, heading (+l), across (+w) and velocity as rows, rotated in one product.
    cos, sin = xp.cos(boxes[:, YAW]), xp.sin(boxes[:, YAW])
    zero = xp.zeros_like(cos)
    vectors = xp.reshape(xp.stack([boxes[:, X], boxes[:, Y], boxes[:, Z], cos, sin, zero,
                                   -sin, cos, zero, boxes[:, VX], boxes[:, VY], zero], axis=-1),
                         (-1, 4, 3))                                   # (N, 4, 3)
    rotated = vectors @ rot.swapaxes(-1, -2)
    centre = rotated[:, 0] + trans
    heading, across, vel = rotated[:, 1], rotated[:, 2], rotated[:, 3]
    up = rot[:, :, 2]                                                  # image of +z

    def norm(v):
        return xp.sqrt((v * v).sum(-1))

    yaw = limit_yaw(xp.arctan2(heading[:, 1], heading[:, 0]))
    sizes = [boxes[:, L] * norm(heading), boxes[:, W] * norm(across), boxes[:, H] * norm(up)]
    columns = [centre[:, 0], centre[:, 1], centre[:, 2], *sizes, yaw, vel[:, 0], vel[:, 1]]
    out = xp.stack(columns, axis=-1)
    if boxes.shape[1] > BOX_DIM:
        out = xp.concatenate([out, boxes[:, BOX_DIM:]], axis=1)
    return out


def shift_boxes_in_time(boxes, dt):
    """Boxes moved by their own velocity over ``dt`` seconds (constant velocity, conventions).

    Args:
        boxes: (N, 9).
        dt: seconds, scalar or (N,); negative moves back in time (``centre - v * |dt|``).
    """
    boxes = check_boxes(boxes)
    xp = namespace(boxes)
    dt = as_like(dt, boxes)
    dt = dt[:, None] if dt.ndim else dt
    return xp.concatenate([boxes[:, X:Y + 1] + boxes[:, VX:VY + 1] * dt, boxes[:, Z:]], axis=1)
