"""Six camera images tiled 2 x 3 with 3D boxes projected onto them (opencv)."""
from __future__ import annotations

import cv2
import numpy as np

from dort_plugin.structures.boxes import BOX_EDGES, box_corners
from dort_plugin.structures.camera import project_points
from dort_plugin.structures.transforms import apply_transform
from dort_plugin.vis.colors import GT_COLOR, PRED_COLOR, PROPOSAL_COLOR, TEXT_COLOR

NEAR = 0.1  # metres: edges are clipped at this depth so boxes beside the camera still draw
FRONT_FACE = (0, 3, 7, 4)  # corner indices of the box's +x face (boxes.CORNER_SIGNS)


def _clip_edges_to_near_plane(a: np.ndarray, b: np.ndarray) -> tuple:
    """Clip segments (E, 3) ``a``-``b`` in camera coordinates to ``z >= NEAR``; returns ends and mask."""
    za, zb = a[:, 2], b[:, 2]
    keep = (za >= NEAR) | (zb >= NEAR)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.clip((NEAR - za) / (zb - za), 0.0, 1.0)
    cut = (za < NEAR) | (zb < NEAR)
    a2 = np.where(((za < NEAR) & cut)[:, None], a + s[:, None] * (b - a), a)
    b2 = np.where(((zb < NEAR) & cut)[:, None], a + s[:, None] * (b - a), b)
    return a2, b2, keep


def draw_boxes_on_image(img: np.ndarray, boxes, cam: dict, color: tuple, thickness: int = 1) -> np.ndarray:
    """Draw boxes (M, 9) of the reference frame onto one camera image, in place.

    Args:
        img: (H, W, 3) uint8 BGR.
        boxes: (M, 9) reference-frame boxes.
        cam: ``intrinsic`` (3, 3) and ``cam2ref`` (4, 4) of this image, optional ``ida`` (3, 3)
            when ``img`` is augmented.
        color: BGR.
        thickness: line width in pixels.

    Returns:
        ``img``. The front face of each box gets its diagonals (the heading).
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 9)
    if not len(boxes):
        return img
    ref2cam = np.linalg.inv(np.asarray(cam["cam2ref"], dtype=np.float64))
    corners = apply_transform(ref2cam, box_corners(boxes))                          # (M, 8, 3)
    edges = np.array(BOX_EDGES + ((FRONT_FACE[0], FRONT_FACE[2]), (FRONT_FACE[1], FRONT_FACE[3])))
    a, b = corners[:, edges[:, 0]].reshape(-1, 3), corners[:, edges[:, 1]].reshape(-1, 3)
    a, b, keep = _clip_edges_to_near_plane(a, b)
    ends = np.stack([a[keep], b[keep]], axis=1)                                       # (E, 2, 3)
    uv, _, _ = project_points(ends, np.asarray(cam["intrinsic"], dtype=np.float64), ida=cam.get("ida"),
                              min_depth=NEAR / 2)
    h, w = img.shape[:2]
    for (u0, v0), (u1, v1) in uv:
        ok, p0, p1 = cv2.clipLine((0, 0, w, h), (int(round(u0)), int(round(v0))), (int(round(u1)), int(round(v1))))
        if ok:
            cv2.line(img, p0, p1, color, thickness, cv2.LINE_AA)
    return img


def draw_camera_tiles(images, cams, gt_boxes=None, pred_boxes=None, names=None, proposal_boxes=None) -> np.ndarray:
    """Six camera images tiled 2 x 3 (network camera order) with projected 3D boxes.

    Args:
        images: N (H, W, 3) uint8 BGR images (``classes.CAMERAS`` order: front row FL, F, FR; back
            row BL, B, BR).
        cams: N dicts with ``intrinsic`` (3, 3), ``cam2ref`` (4, 4) and optional ``ida`` (3, 3).
        gt_boxes: (M, 9) reference-frame ground truth, drawn green.
        pred_boxes: (K, 9) reference-frame predictions, drawn orange.
        names: N captions (e.g. camera names).
        proposal_boxes: (P, 9) the proposal detector's boxes, drawn violet between the two.

    Returns:
        (2 H, 3 W, 3) uint8 BGR picture (images are resized to the first one's size).
    """
    if len(images) != len(cams):
        raise ValueError(f"draw_camera_tiles: {len(images)} images but {len(cams)} cameras")
    h, w = images[0].shape[:2]
    tiles = []
    for n, (img, cam) in enumerate(zip(images, cams)):
        tile = np.ascontiguousarray(img, dtype=np.uint8).copy()
        if gt_boxes is not None:
            draw_boxes_on_image(tile, gt_boxes, cam, GT_COLOR, 1)
        if proposal_boxes is not None:
            draw_boxes_on_image(tile, proposal_boxes, cam, PROPOSAL_COLOR, 1)
        if pred_boxes is not None:
            draw_boxes_on_image(tile, pred_boxes, cam, PRED_COLOR, 1)
        if tile.shape[:2] != (h, w):
            tile = cv2.resize(tile, (w, h), interpolation=cv2.INTER_AREA)
        if names is not None:
            cv2.putText(tile, str(names[n]), (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, TEXT_COLOR, 1, cv2.LINE_AA)
        tiles.append(tile)
    cols = 3
    blank = np.zeros_like(tiles[0])
    tiles += [blank] * (-len(tiles) % cols)
    rows = [np.concatenate(tiles[i:i + cols], axis=1) for i in range(0, len(tiles), cols)]
    return np.concatenate(rows, axis=0)
