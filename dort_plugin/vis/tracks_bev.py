"""Bird's-eye view of a scene's tracks over time: identities, trails, velocities, ID switches (opencv).

Every track id has its own colour (:func:`~dort_plugin.vis.colors.track_color`); its past
positions form a trail that fades into the past, its box is drawn where it was last seen, with an
arrow for its velocity. The ground truth lies underneath in thin grey, and a circled cross marks
each ID switch: a ground-truth object matched to a different track than the last time it was
matched (CLEAR MOT's definition).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from dort_plugin.vis.bev import BEVCanvas, add_bev_axes, draw_bev_boxes, draw_ego, draw_grid, draw_scale_bar
from dort_plugin.vis.colors import EGO_COLOR, ID_SWITCH_COLOR, TRACK_GT_COLOR, faded, track_color
from dort_plugin.vis.legend import FONT, LegendEntry, draw_id_switch, with_legend

MATCH_DISTANCE = 2.0  # metres between centres: the devkit's tracking threshold


@dataclass
class SceneFrame:
    """One key frame of a scene, in the picture's frame (e.g. the last sample's reference frame).

    Attributes:
        boxes: (K, 9) tracked boxes.
        track_ids: (K,) integer track ids (stable across frames).
        gt_boxes: (M, 9) ground truth.
        gt_ids: (M,) integer instance ids of the ground truth.
        ego_pose: ``(x, y, yaw)`` of the ego vehicle at this frame.
    """
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 9)))
    track_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    gt_boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 9)))
    gt_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    ego_pose: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        self.boxes = np.asarray(self.boxes, dtype=np.float64).reshape(-1, 9)
        self.track_ids = np.asarray(self.track_ids, dtype=np.int64).reshape(-1)
        self.gt_boxes = np.asarray(self.gt_boxes, dtype=np.float64).reshape(-1, 9)
        self.gt_ids = np.asarray(self.gt_ids, dtype=np.int64).reshape(-1)
        if len(self.boxes) != len(self.track_ids) or len(self.gt_boxes) != len(self.gt_ids):
            raise ValueError(f"SceneFrame: {len(self.boxes)} boxes but {len(self.track_ids)} track ids, "
                             f"{len(self.gt_boxes)} GT boxes but {len(self.gt_ids)} GT ids")


@dataclass(frozen=True)
class IdSwitch:
    """A ground-truth object ``gt_id`` that, at frame ``frame``, is matched to ``new_track``
    after having been matched to ``old_track``; ``xy`` is its centre then."""
    frame: int
    gt_id: int
    old_track: int
    new_track: int
    xy: tuple


def match_tracks_to_gt(frame: SceneFrame, max_distance: float = MATCH_DISTANCE) -> dict:
    """Greedy one-to-one matching, closest centres first, within ``max_distance`` metres.

    Returns:
        ``{gt_id: track_id}`` of the matched pairs.
    """
    if not len(frame.boxes) or not len(frame.gt_boxes):
        return {}
    dist = np.linalg.norm(frame.gt_boxes[:, None, :2] - frame.boxes[None, :, :2], axis=-1)   # (M, K)
    pairs = {}
    used_gt, used_track = set(), set()
    for flat in np.argsort(dist, axis=None, kind="stable"):
        g, k = np.unravel_index(flat, dist.shape)
        if dist[g, k] > max_distance:
            break
        if g in used_gt or k in used_track:
            continue
        used_gt.add(g)
        used_track.add(k)
        pairs[int(frame.gt_ids[g])] = int(frame.track_ids[k])
    return pairs


def find_id_switches(frames, max_distance: float = MATCH_DISTANCE) -> list:
    """Every :class:`IdSwitch` of a scene (frames in time order)."""
    last_track, switches = {}, []
    for t, frame in enumerate(frames):
        centres = {int(g): tuple(b[:2]) for g, b in zip(frame.gt_ids, frame.gt_boxes)}
        for gt_id, track_id in match_tracks_to_gt(frame, max_distance).items():
            old = last_track.get(gt_id)
            if old is not None and old != track_id:
                switches.append(IdSwitch(t, gt_id, old, track_id, centres[gt_id]))
            last_track[gt_id] = track_id
    return switches


def scene_extent(frames, margin: float = 5.0, min_size: float = 40.0) -> tuple:
    """``(xmin, xmax, ymin, ymax)`` around every box centre and ego position, at least ``min_size`` wide."""
    xy = [np.asarray([f.ego_pose[:2] for f in frames], dtype=np.float64)]
    xy += [f.boxes[:, :2] for f in frames] + [f.gt_boxes[:, :2] for f in frames]
    xy = np.concatenate(xy)
    lo, hi = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    centre, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, min_size / 2)
    return centre[0] - half[0], centre[0] + half[0], centre[1] - half[1], centre[1] + half[1]


def _trail_strength(t: int, num_frames: int) -> float:
    """Colour strength of something last seen at frame ``t``: 1 now, 0.2 at the first frame."""
    return 0.2 + 0.8 * t / max(num_frames - 1, 1)


def _draw_gt(img, canvas: BEVCanvas, frames) -> None:
    history = {}
    for t, frame in enumerate(frames):
        for g, b in zip(frame.gt_ids, frame.gt_boxes):
            history.setdefault(int(g), []).append(b)
    for boxes in history.values():
        path = canvas.pixels(np.asarray(boxes)[:, :2])
        if len(path) > 1:
            cv2.polylines(img, [path.reshape(-1, 1, 2)], False, TRACK_GT_COLOR, 1, cv2.LINE_AA)
        draw_bev_boxes(img, canvas, np.asarray(boxes[-1:]), [TRACK_GT_COLOR], 1, arrows=False)


def _draw_tracks(img, canvas: BEVCanvas, frames) -> int:
    history = {}
    for t, frame in enumerate(frames):
        for k, b in zip(frame.track_ids, frame.boxes):
            history.setdefault(int(k), []).append((t, b))
    num_frames = len(frames)
    for track_id, seen in history.items():
        color = track_color(track_id)
        points = canvas.pixels(np.asarray([b[:2] for _, b in seen]))
        for (t, _), p, q in zip(seen[1:], points[:-1], points[1:]):
            cv2.line(img, tuple(int(c) for c in p), tuple(int(c) for c in q),
                     faded(color, _trail_strength(t, num_frames)), 2, cv2.LINE_AA)
        for (t, _), p in zip(seen, points):
            cv2.circle(img, tuple(int(c) for c in p), 2, faded(color, _trail_strength(t, num_frames)), -1)
        t_last, box = seen[-1]
        last_color = faded(color, _trail_strength(t_last, num_frames))
        draw_bev_boxes(img, canvas, box[None], [last_color], 1, arrows=True)
        if t_last == num_frames - 1:
            u, v = canvas.pixels(box[:2])
            cv2.putText(img, str(track_id), (int(u) + 6, int(v) - 6), FONT, 0.35, color, 1, cv2.LINE_AA)
    return len(history)


def draw_tracks_bev(frames, score_thr: float | None = None, max_side: int = 1000, grid: float = 10.0,
                    track_label: str = "track (one colour per id)") -> np.ndarray:
    """The scene's tracks up to its last frame ("now") with axes, scale bar and a legend.

    Args:
        frames: :class:`SceneFrame` items in time order, all in the picture's frame.
        score_thr: the tracker's input score threshold, stated in the legend's corner.
        max_side: the longer side of the map in pixels.
        grid: grid spacing in metres.
        track_label: legend text of the coloured tracks.

    Returns:
        (H, W, 3) uint8 BGR picture.
    """
    if not frames:
        raise ValueError("draw_tracks_bev: no frames")
    extent = scene_extent(frames)
    px_per_m = min(12.0, max_side / max(extent[1] - extent[0], extent[3] - extent[2]))
    canvas = BEVCanvas(extent, px_per_m)
    img = np.zeros((canvas.height, canvas.width, 3), np.uint8)
    if grid > 0:
        draw_grid(img, canvas, grid)
    _draw_gt(img, canvas, frames)
    ego = canvas.pixels(np.asarray([f.ego_pose[:2] for f in frames], dtype=np.float64))
    for p in ego[:-1]:  # dots, not a line: the ego's path must not read as a grey GT trail
        cv2.circle(img, tuple(int(c) for c in p), 2, EGO_COLOR, -1, cv2.LINE_AA)
    num_tracks = _draw_tracks(img, canvas, frames)
    switches = find_id_switches(frames)
    for s in switches:
        draw_id_switch(img, canvas.pixels(np.asarray(s.xy)), ID_SWITCH_COLOR, radius=7)
    draw_ego(img, canvas, frames[-1].ego_pose)
    draw_scale_bar(img, canvas)
    entries = [LegendEntry(track_label, tuple(track_color(k) for k in range(4)), "palette"),
               LegendEntry("past positions, fading with age", track_color(0), "trail"),
               LegendEntry("velocity (1 s ahead)", track_color(1), "arrow")]
    if any(len(f.gt_boxes) for f in frames):
        entries += [LegendEntry("ground truth (trail, last box)", TRACK_GT_COLOR, "box"),
                    LegendEntry("ID switch: a GT object changes track", ID_SWITCH_COLOR, "cross")]
    entries.append(LegendEntry("ego now (dots: its past positions)", EGO_COLOR, "triangle"))
    note = f"{len(frames)} frames, {num_tracks} tracks"
    if any(len(f.gt_boxes) for f in frames):
        note += f", {len(switches)} ID switches"
    if score_thr is not None:
        note += f", score >= {score_thr:.2f}"
    return with_legend(add_bev_axes(img, canvas, grid), entries, note)
