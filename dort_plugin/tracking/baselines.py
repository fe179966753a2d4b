"""Reference trackers that ``benchmarks/bench_tracking.py`` compares :class:`Tracker` with.

Both are written from their papers' descriptions, with the :class:`Tracker` frame interface
(``update(frame) -> {boxes, scores, labels, track_ids, det_indices}``, ``reset()``):

* :class:`CenterPointTracker` (Yin et al., CVPR 2021, the public nuScenes tracker): no motion
  filter; each detection is moved back by its own velocity and matched greedily, best score
  first, to the closest track of its class within the class's distance gate; a track lives on
  ``max_age - 1`` unmatched frames and is output only when matched. Every detection above the
  (default zero) score threshold is tracked, with its own score.
* :class:`SimpleTrackTracker` (Pang et al., ECCV-W 2022, "SimpleTrack"): NMS, a Kalman filter
  (the project's constant-velocity filter over position and velocity), association by BEV GIoU
  with optimal (Hungarian) assignment, and two stages: detections above ``score_threshold`` match
  and give birth, those between ``low_score_threshold`` and it only extend unmatched tracks.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from dort_plugin.datasets.classes import CLASSES, TRACKING_CLASSES
from dort_plugin.structures.boxes import bev_corners
from dort_plugin.structures.iou import bev_iou_aligned
from dort_plugin.structures.transforms import invert_transform
from dort_plugin.tracking.class_params import DEFAULT_DISTANCE_GATES, per_class
from dort_plugin.tracking.motion_model import ConstantVelocityKalman
from dort_plugin.tracking.preprocess import DetectionPreprocessor
from dort_plugin.tracking.tracker import MEASURED_COLUMNS


def _output(token, boxes, scores, labels, ids, keep):
    return dict(sample_token=token, boxes=boxes, scores=scores, labels=labels, track_ids=ids,
                det_indices=keep)


def _as_arrays(frame):
    boxes = np.asarray(frame["boxes"], dtype=np.float64).reshape(-1, 9)
    return (boxes, np.asarray(frame["scores"], dtype=np.float64).reshape(-1),
            np.asarray(frame["labels"], dtype=np.int64).reshape(-1),
            np.asarray(frame["ego2global"], dtype=np.float64))


class _SceneState:
    """Scene bookkeeping shared by the baselines: ids, last frame time and pose."""

    def __init__(self):
        self._next_id = 0
        self.reset()

    def reset(self):
        self._scene = self._time = self._ego2global = None

    def new_ids(self, n):
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        return ids

    def begin(self, frame) -> bool:
        """True when the frame continues the current scene (tracks carry over)."""
        same = frame["scene_token"] == self._scene
        self._scene = frame["scene_token"]
        return same


class CenterPointTracker(_SceneState):
    """CenterPoint's greedy closest-distance tracker (see the module docstring).

    Args:
        classes: class names in label order.
        tracked_classes: tracked class names.
        distance_gates: per-class gate dict (m); CenterPoint's by default.
        max_age: a track is removed once it has gone ``max_age`` frames without a match.
        score_threshold: detections below are ignored.
    """

    def __init__(self, classes=CLASSES, tracked_classes=TRACKING_CLASSES, distance_gates=None,
                 max_age: int = 3, score_threshold: float = 0.0):
        self.classes = tuple(classes)
        self.tracked = np.array([c in tracked_classes for c in self.classes])
        self.gates = per_class(distance_gates or DEFAULT_DISTANCE_GATES, self.classes,
                               "distance_gates", tracked_classes)
        self.max_age, self.score_threshold = int(max_age), float(score_threshold)
        super().__init__()

    def reset(self):
        super().reset()
        self.xy = np.zeros((0, 2))
        self.labels = np.zeros(0, np.int64)
        self.ids = np.zeros(0, np.int64)
        self.vel = np.zeros((0, 2))
        self.age = np.zeros(0, np.int64)

    def update(self, frame: dict) -> dict:
        boxes, scores, labels, ego2global = _as_arrays(frame)
        if not self.begin(frame):
            self.reset()
            self._scene = frame["scene_token"]
        keep = np.flatnonzero(self.tracked[labels] & (scores >= self.score_threshold))
        keep = keep[np.argsort(-scores[keep], kind="stable")]
        boxes, scores, labels = boxes[keep], scores[keep], labels[keep]
        # Work in the global frame, as CenterPoint does: positions and velocities.
        rot = ego2global[:2, :2]
        xy = boxes[:, :2] @ rot.T + ego2global[:2, 3]
        vel = boxes[:, 7:9] @ rot.T
        ids = np.full(len(keep), -1, np.int64)
        matched = np.zeros(len(self.ids), bool)
        if len(self.ids) and len(keep):
            dt = (int(frame["timestamp"]) - self._time) * 1e-6
            back = xy - vel * dt
            dist = np.linalg.norm(back[:, None] - self.xy[None], axis=2)
            invalid = (labels[:, None] != self.labels[None]) | (dist > self.gates[labels][:, None])
            dist = np.where(invalid, np.inf, dist)
            for d in range(len(keep)):  # detections in score order, each takes its closest track
                row = np.where(matched, np.inf, dist[d])
                t = int(np.argmin(row))
                if np.isfinite(row[t]):
                    matched[t] = True
                    ids[d] = self.ids[t]
        if len(self.ids):
            dt = (int(frame["timestamp"]) - self._time) * 1e-6
            coast = ~matched & (self.age < self.max_age)
            coast_xy = self.xy[coast] + self.vel[coast] * dt
            coast_age = self.age[coast] + 1
        else:
            coast, coast_xy, coast_age = np.zeros(0, bool), np.zeros((0, 2)), np.zeros(0, np.int64)
        born = ids < 0
        ids[born] = self.new_ids(int(born.sum()))
        self.xy = np.concatenate([xy, coast_xy])
        self.vel = np.concatenate([vel, self.vel[coast]])
        self.labels = np.concatenate([labels, self.labels[coast]])
        self.ids = np.concatenate([ids, self.ids[coast]])
        self.age = np.concatenate([np.ones(len(ids), np.int64), coast_age])
        self._time = int(frame["timestamp"])
        return _output(frame["sample_token"], boxes, scores, labels, ids, keep)


def bev_giou_aligned(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """BEV generalised IoU (N,) of ``a[i]`` and ``b[i]`` (both (N, 9)).

    The enclosing area is that of the axis-aligned rectangle around both boxes' corners (a
    cheap upper bound of the convex hull's, so the GIoU is slightly lower than the exact one).
    """
    iou = bev_iou_aligned(a, b)
    area_a, area_b = a[:, 3] * a[:, 4], b[:, 3] * b[:, 4]
    inter = iou * (area_a + area_b) / (1.0 + iou)
    union = area_a + area_b - inter
    corners = np.concatenate([bev_corners(a), bev_corners(b)], axis=1)      # (N, 8, 2)
    extent = corners.max(axis=1) - corners.min(axis=1)
    enclosing = extent[:, 0] * extent[:, 1]
    return iou - (enclosing - union) / np.maximum(enclosing, 1e-9)


class SimpleTrackTracker(_SceneState):
    """SimpleTrack-style tracker: NMS, Kalman filter, GIoU + Hungarian, two stages.

    Args:
        classes, tracked_classes: as :class:`Tracker`.
        score_threshold: detections at or above start tracks and match in the first stage.
        low_score_threshold: detections between this and ``score_threshold`` only extend tracks.
        nms_iou_threshold: per-class 3D-IoU NMS.
        giou_threshold: a pair matches when its BEV GIoU exceeds this (SimpleTrack: -0.5).
        max_misses: a track unmatched more than this many frames in a row is removed.
    """

    def __init__(self, classes=CLASSES, tracked_classes=TRACKING_CLASSES, score_threshold=0.3,
                 low_score_threshold=0.1, nms_iou_threshold=0.1, giou_threshold=-0.5,
                 max_misses=2):
        self.classes = tuple(classes)
        labels = [self.classes.index(c) for c in tracked_classes]
        self.preprocess = DetectionPreprocessor(low_score_threshold, nms_iou_threshold, labels)
        self.score_threshold, self.giou_threshold = float(score_threshold), float(giou_threshold)
        self.max_misses = int(max_misses)
        self.motion = ConstantVelocityKalman()
        super().__init__()

    def reset(self):
        super().reset()
        self.boxes = np.zeros((0, 9))
        self.labels = np.zeros(0, np.int64)
        self.ids = np.zeros(0, np.int64)
        self.state, self.cov = np.zeros((0, 4)), np.zeros((0, 2, 2))
        self.misses = np.zeros(0, np.int64)

    def _match(self, det_boxes, det_labels, trk_boxes, trk_labels):
        """Hungarian matching on ``1 - GIoU`` within the threshold; (K, 2) index pairs."""
        if not len(det_boxes) or not len(trk_boxes):
            return np.zeros((0, 2), np.int64)
        di, ti = np.nonzero((det_labels[:, None] == trk_labels[None]) &
                            (np.linalg.norm(det_boxes[:, None, :2] - trk_boxes[None, :, :2],
                                            axis=2) < 10.0))
        cost = np.full((len(det_boxes), len(trk_boxes)), 1e6)
        if len(di):
            giou = bev_giou_aligned(det_boxes[di], trk_boxes[ti])
            ok = giou > self.giou_threshold
            cost[di[ok], ti[ok]] = 1.0 - giou[ok]
        rows, cols = linear_sum_assignment(cost)
        good = cost[rows, cols] < 1e6
        return np.stack([rows[good], cols[good]], 1)

    def update(self, frame: dict) -> dict:
        boxes, scores, labels, ego2global = _as_arrays(frame)
        if not self.begin(frame):
            self.reset()
            self._scene = frame["scene_token"]
        keep = self.preprocess(boxes, scores, labels)
        boxes, scores, labels = boxes[keep], scores[keep], labels[keep]
        ids = np.full(len(keep), -1, np.int64)
        high = scores >= self.score_threshold
        if len(self.ids):
            dt = (int(frame["timestamp"]) - self._time) * 1e-6
            prev2cur = invert_transform(ego2global) @ self._ego2global
            state, cov = self.motion.predict(self.state, self.cov, self.labels, dt)
            state, cov = self.motion.change_frame(state, cov, prev2cur)
            # The tracks' boxes predicted into the current frame (size and yaw carried over).
            pred = self.boxes.copy()
            pred[:, :2], pred[:, 7:9] = state[:, :2], state[:, 2:]
            pred[:, 6] += np.arctan2(prev2cur[1, 0], prev2cur[0, 0])
            matched = np.zeros(len(self.ids), bool)
            for stage in (high, ~high):
                dets = np.flatnonzero(stage)
                free = np.flatnonzero(~matched)
                pairs = self._match(boxes[dets], labels[dets], pred[free], self.labels[free])
                d, t = dets[pairs[:, 0]], free[pairs[:, 1]]
                ids[d] = self.ids[t]
                matched[t] = True
                state[t], cov[t] = self.motion.update(state[t], cov[t],
                                                      boxes[d][:, MEASURED_COLUMNS], labels[d])
                pred[t] = boxes[d]
                pred[t, :2], pred[t, 7:9] = state[t, :2], state[t, 2:]
            self.misses = np.where(matched, 0, self.misses + 1)
            alive = self.misses <= self.max_misses
            self.boxes, self.labels, self.ids = pred[alive], self.labels[alive], self.ids[alive]
            self.state, self.cov, self.misses = state[alive], cov[alive], self.misses[alive]
        born = (ids < 0) & high
        ids[born] = self.new_ids(int(born.sum()))
        state, cov = self.motion.initiate(boxes[born][:, MEASURED_COLUMNS], labels[born])
        self.boxes = np.concatenate([self.boxes, boxes[born]])
        self.labels = np.concatenate([self.labels, labels[born]])
        self.ids = np.concatenate([self.ids, ids[born]])
        self.state, self.cov = np.concatenate([self.state, state]), np.concatenate([self.cov, cov])
        self.misses = np.concatenate([self.misses, np.zeros(int(born.sum()), np.int64)])
        self._time, self._ego2global = int(frame["timestamp"]), ego2global
        out = ids >= 0
        return _output(frame["sample_token"], boxes[out], scores[out], labels[out], ids[out],
                       keep[out])
