"""Bird's-eye-view picture of boxes and tracks with velocity arrows (opencv).

The BEV image shows the x axis to the right and the y axis up (a map view of whatever frame the
boxes are in: a sample's reference frame, or global coordinates for a whole scene).
"""
from __future__ import annotations

import cv2
import numpy as np

from dort_plugin.structures.boxes import bev_corners
from dort_plugin.vis.colors import (
    CLASS_COLORS,
    EGO_COLOR,
    GRID_COLOR,
    GT_COLOR,
    PANEL_COLOR,
    PRED_COLOR,
    PROPOSAL_COLOR,
    TEXT_COLOR,
    track_color,
)
from dort_plugin.vis.legend import FONT

# Margins (pixels) that hold the metre axes: left and bottom carry the tick labels. The sums
# across and along are equal, so a square map stays square.
AXIS_MARGINS = dict(left=44, right=12, top=14, bottom=42)
SCALE_BAR_METRES = (1, 2, 5, 10, 20, 50, 100, 200, 500)


class BEVCanvas:
    """Pixel mapping of a BEV region ``extent = (xmin, xmax, ymin, ymax)`` at ``px_per_m``."""

    def __init__(self, extent, px_per_m: float):
        self.xmin, self.xmax, self.ymin, self.ymax = (float(e) for e in extent)
        if self.xmax <= self.xmin or self.ymax <= self.ymin:
            raise ValueError(f"draw_bev: empty extent {tuple(extent)}")
        self.scale = float(px_per_m)
        self.width = int(np.ceil((self.xmax - self.xmin) * self.scale))
        self.height = int(np.ceil((self.ymax - self.ymin) * self.scale))

    def pixels(self, xy: np.ndarray) -> np.ndarray:
        """Integer pixels (..., 2) of BEV points (..., 2)."""
        u = (xy[..., 0] - self.xmin) * self.scale
        v = (self.ymax - xy[..., 1]) * self.scale
        return np.round(np.stack([u, v], axis=-1)).astype(np.int32)


def auto_extent(boxes_list, margin: float = 5.0, min_half: float = 20.0) -> tuple:
    """A square extent around the origin and every box centre."""
    xy = np.concatenate([np.asarray(b, dtype=np.float64).reshape(-1, 9)[:, :2] for b in boxes_list] +
                        [np.zeros((1, 2))])
    lo, hi = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    centre = (lo + hi) / 2
    half = max(min_half, *(hi - lo) / 2)
    return centre[0] - half, centre[0] + half, centre[1] - half, centre[1] + half


def _tick_step(grid: float, scale: float, min_px: float = 38.0) -> float:
    """The smallest multiple of ``grid`` (x1, 2, 5, 10 ...) whose labels are ``min_px`` apart."""
    for mult in (1, 2, 5, 10, 20, 50, 100):
        if grid * mult * scale >= min_px:
            return grid * mult
    return grid * 100


def add_bev_axes(img: np.ndarray, canvas: BEVCanvas, grid: float) -> np.ndarray:
    """The BEV map inside margins that carry its axes: ticks and labels in metres (x below, y left).

    Args:
        img: (canvas.height, canvas.width, 3) map drawn on ``canvas``.
        canvas: its pixel mapping.
        grid: grid spacing in metres; ticks fall on grid lines (every line, or every k-th when the
            labels would collide).

    Returns:
        (top + H + bottom, left + W + right, 3) uint8 picture; the map starts at (left, top).
    """
    m = AXIS_MARGINS
    out = np.full((m["top"] + canvas.height + m["bottom"], m["left"] + canvas.width + m["right"], 3), PANEL_COLOR,
                  np.uint8)
    out[m["top"]:m["top"] + canvas.height, m["left"]:m["left"] + canvas.width] = img
    step = _tick_step(grid if grid > 0 else 10.0, canvas.scale)
    y_axis = m["top"] + canvas.height
    for x in np.arange(np.ceil(canvas.xmin / step) * step, canvas.xmax + 1e-9, step):
        u = m["left"] + int(canvas.pixels(np.array([x, 0.0]))[0])
        cv2.line(out, (u, y_axis), (u, y_axis + 4), TEXT_COLOR, 1)
        label = f"{x:g}"
        cv2.putText(out, label, (u - len(label) * 4, y_axis + 16), FONT, 0.35, TEXT_COLOR, 1, cv2.LINE_AA)
    for y in np.arange(np.ceil(canvas.ymin / step) * step, canvas.ymax + 1e-9, step):
        v = m["top"] + int(canvas.pixels(np.array([0.0, y]))[1])
        cv2.line(out, (m["left"] - 5, v), (m["left"] - 1, v), TEXT_COLOR, 1)
        label = f"{y:g}"
        cv2.putText(out, label, (m["left"] - 6 - len(label) * 7, v + 4), FONT, 0.35, TEXT_COLOR, 1, cv2.LINE_AA)
    cv2.rectangle(out, (m["left"] - 1, m["top"] - 1), (m["left"] + canvas.width, y_axis), TEXT_COLOR, 1)
    cv2.putText(out, "x (m)", (m["left"] + canvas.width // 2 - 16, y_axis + 34), FONT, 0.42, TEXT_COLOR, 1,
                cv2.LINE_AA)
    cv2.putText(out, "y (m)", (2, m["top"] - 3), FONT, 0.38, TEXT_COLOR, 1, cv2.LINE_AA)
    return out


def draw_scale_bar(img: np.ndarray, canvas: BEVCanvas) -> None:
    """A bar of a round length (1, 2, 5, 10 ... m, 40 to 120 pixels) in the bottom-left corner, in place."""
    metres = next((s for s in SCALE_BAR_METRES if s * canvas.scale >= 40), SCALE_BAR_METRES[-1])
    length = int(round(metres * canvas.scale))
    x0, y0 = 8, canvas.height - 10
    cv2.rectangle(img, (x0 - 4, y0 - 20), (x0 + length + 4, y0 + 5), PANEL_COLOR, -1)
    cv2.line(img, (x0, y0), (x0 + length, y0), TEXT_COLOR, 2)
    for x in (x0, x0 + length):
        cv2.line(img, (x, y0 - 4), (x, y0 + 3), TEXT_COLOR, 1)
    cv2.putText(img, f"{metres} m", (x0, y0 - 7), FONT, 0.38, TEXT_COLOR, 1, cv2.LINE_AA)


def draw_ego(img: np.ndarray, canvas: BEVCanvas, pose=None, label: bool = True) -> None:
    """The ego vehicle as a white triangle pointing along its heading, labelled 'ego', in place.

    Args:
        pose: ``(x, y, yaw)`` in the map's frame (default: the origin heading +x, i.e. the ego of
            a sample's reference frame).
    """
    x, y, yaw = (0.0, 0.0, 0.0) if pose is None else pose
    tri = np.array([[2.5, 0.0], [-1.5, 1.2], [-1.5, -1.2]]) @ np.array(
        [[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]]) + [x, y]
    px = canvas.pixels(tri)
    cv2.fillPoly(img, [px.reshape(-1, 1, 2)], EGO_COLOR, cv2.LINE_AA)
    if label:
        u, v = px.min(axis=0)
        cv2.putText(img, "ego", (int(u) - 2, int(v) - 5), FONT, 0.38, EGO_COLOR, 1, cv2.LINE_AA)


def draw_grid(img: np.ndarray, canvas: BEVCanvas, step: float) -> None:
    """Grid lines every ``step`` metres, in place."""
    for x in np.arange(np.ceil(canvas.xmin / step) * step, canvas.xmax, step):
        u = canvas.pixels(np.array([x, 0.0]))[0]
        cv2.line(img, (int(u), 0), (int(u), canvas.height - 1), GRID_COLOR, 1)
    for y in np.arange(np.ceil(canvas.ymin / step) * step, canvas.ymax, step):
        v = canvas.pixels(np.array([0.0, y]))[1]
        cv2.line(img, (0, int(v)), (canvas.width - 1, int(v)), GRID_COLOR, 1)


def draw_bev_boxes(img, canvas: BEVCanvas, boxes: np.ndarray, colors, thickness: int, arrows: bool) -> None:
    """Box outlines (thick front edge) and, with ``arrows``, velocity arrows (1 s of motion), in place."""
    corners = canvas.pixels(bev_corners(boxes))                     # (M, 4, 2), 0 and 3 at the front
    for box, poly, color in zip(boxes, corners, colors):
        cv2.polylines(img, [poly.reshape(-1, 1, 2)], True, color, thickness, cv2.LINE_AA)
        cv2.line(img, tuple(int(c) for c in poly[0]), tuple(int(c) for c in poly[3]), color, thickness + 1,
                 cv2.LINE_AA)
        if arrows and np.isfinite(box[7:9]).all() and np.hypot(box[7], box[8]) > 0.2:
            start = canvas.pixels(box[:2])
            end = canvas.pixels(box[:2] + box[7:9])                 # where it will be in 1 s
            cv2.arrowedLine(img, tuple(int(c) for c in start), tuple(int(c) for c in end), color, 1,
                            cv2.LINE_AA, tipLength=0.25)


def draw_bev(boxes=None, labels=None, track_ids=None, gt_boxes=None, extent=None, px_per_m: float = 6.0,
             grid: float = 10.0, ego_pose=None, axes: bool = False, proposal_boxes=None) -> np.ndarray:
    """BEV picture of boxes (e.g. all tracked boxes of a scene in one frame) and their tracks.

    Box outlines are thick on the front edge; an arrow shows the velocity (the displacement in
    one second). With ``track_ids``, each track has its own colour and the centres of a track are
    joined in the order the rows are given (pass the scene's frames in time order).

    Args:
        boxes: (K, 9) predictions or tracks; coloured by track, else by class, else orange.
        labels: (K,) class indices (colours when there are no track ids).
        track_ids: (K,) integer track ids.
        gt_boxes: (M, 9) ground truth, drawn green underneath.
        proposal_boxes: (P, 9) the proposal detector's boxes, drawn violet between the GT and ``boxes``.
        extent: ``(xmin, xmax, ymin, ymax)`` metres (default: around the origin and all boxes).
        px_per_m: resolution.
        grid: grid spacing in metres (0: none).
        ego_pose: optional ``(x, y, yaw)`` of the ego to mark (default: the origin, heading +x).
        axes: put the map inside margins with metre axes (:func:`add_bev_axes`); without, pixel
            ``(0, 0)`` is the corner ``(xmin, ymax)``.

    Returns:
        (H, W, 3) uint8 BGR image; the map carries a scale bar and the labelled ego marker.
    """
    boxes = np.zeros((0, 9)) if boxes is None else np.asarray(boxes, dtype=np.float64).reshape(-1, 9)
    gt = np.zeros((0, 9)) if gt_boxes is None else np.asarray(gt_boxes, dtype=np.float64).reshape(-1, 9)
    canvas = BEVCanvas(extent if extent is not None else auto_extent([boxes, gt]), px_per_m)
    img = np.zeros((canvas.height, canvas.width, 3), dtype=np.uint8)
    if grid > 0:
        draw_grid(img, canvas, grid)
    draw_bev_boxes(img, canvas, gt, [GT_COLOR] * len(gt), 1, arrows=True)
    if proposal_boxes is not None:
        proposals = np.asarray(proposal_boxes, dtype=np.float64).reshape(-1, 9)
        draw_bev_boxes(img, canvas, proposals, [PROPOSAL_COLOR] * len(proposals), 1, arrows=True)
    if track_ids is not None:
        track_ids = np.asarray(track_ids).reshape(-1)
        colors = [track_color(t) for t in track_ids]
        for tid in np.unique(track_ids):
            path = canvas.pixels(boxes[track_ids == tid, :2])
            if len(path) > 1:
                cv2.polylines(img, [path.reshape(-1, 1, 2)], False, track_color(tid), 1, cv2.LINE_AA)
    elif labels is not None:
        colors = [CLASS_COLORS[int(c)] for c in np.asarray(labels).reshape(-1)]
    else:
        colors = [PRED_COLOR] * len(boxes)
    draw_bev_boxes(img, canvas, boxes, colors, 1, arrows=True)
    draw_ego(img, canvas, ego_pose)
    draw_scale_bar(img, canvas)
    return add_bev_axes(img, canvas, grid) if axes else img
