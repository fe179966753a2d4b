"""The 3D multi-object tracker: pre-processing, two-stage association, Kalman motion, life cycle.

The split follows SimpleTrack. Each frame:

1. NMS over every detection above ``low_score_threshold`` (``DetectionPreprocessor``);
2. the tracks' Kalman predictions are matched greedily to the detections scoring at least
   ``score_threshold`` (by Mahalanobis distance under the innovation covariance by default, or
   CenterPoint's velocity-compensated centre distance);
3. the tracks left unmatched are matched to the remaining low-score detections (ByteTrack's
   second stage: a weak detection may extend a track but never starts one);
4. unmatched high-score detections start tracks; tracks missed too often end.

Each output box carries its track's score, ``sum of the track's detection scores / (hits +
track_score_hits)``: a track's score rises as it is confirmed, so one-frame false tracks rank
below long ones even when detection scores carry no information (the devkit averages a track's
scores before ranking tracks for AMOTA).

Frames must arrive in time order within a scene; a new ``scene_token`` resets all tracks.
"""
from __future__ import annotations

import numpy as np

from dort_plugin.datasets.classes import CLASSES, TRACKING_CLASSES
from dort_plugin.registry import TASK_UTILS
from dort_plugin.structures.transforms import invert_transform
from dort_plugin.tracking.association import (
    detections_in_previous_frame,
    distance_matrix,
    greedy_match,
    mahalanobis_matrix,
)
from dort_plugin.tracking.class_params import DEFAULT_DISTANCE_GATES, per_class
from dort_plugin.tracking.life_cycle import LifeCycle, Tracks
from dort_plugin.tracking.preprocess import DetectionPreprocessor

FRAME_KEYS = ("sample_token", "scene_token", "timestamp", "ego2global", "boxes", "scores", "labels")
# Columns of a box that the Kalman filter measures: x, y, vx, vy.
MEASURED_COLUMNS = np.array([0, 1, 7, 8])
ASSOCIATIONS = ("mahalanobis", "distance")


def _check_range(values: np.ndarray, key: str, low: float, high: float, low_open=False):
    """Refuse tracked-class values outside ``[low, high]`` (``(low, high]`` if ``low_open``)."""
    values = np.asarray(values, dtype=np.float64)
    bad = ~np.isfinite(values) | (values <= low if low_open else values < low) | (values > high)
    if bad.any():
        bound = "(" if low_open else "["
        raise ValueError(f"tracker config '{key}' must lie in {bound}{low}, {high}], got "
                         f"{values[bad].tolist()}")


@TASK_UTILS.register_module()
class Tracker:
    """Tracks the detections of consecutive frames; every threshold may be given per class.

    The defaults were chosen on the synthetic train split (``benchmarks/bench_tracking.py``,
    ``docs/results.md``).

    Args:
        classes: class names in label order.
        tracked_classes: the classes that are tracked (default: the 7 nuScenes tracking classes);
            detections of other classes are ignored.
        score_threshold: number or per-class dict in [0, 1]; detections at or above it match
            first and may start tracks.
        low_score_threshold: number in [0, min(score_threshold)]; detections between it and
            ``score_threshold`` only extend tracks left unmatched (second stage). Detections below
            it are dropped.
        nms_iou_threshold: per-class 3D-IoU NMS threshold in (0, 1] (None: no NMS).
        association: ``'mahalanobis'`` (gate on the Kalman innovation covariance) or
            ``'distance'`` (CenterPoint's velocity-compensated centre distance).
        mahalanobis_gate: largest squared Mahalanobis distance of a match (``'mahalanobis'``).
        distance_gates: number or per-class dict, the largest matching distance in metres
            (``'distance'``; CenterPoint's gates by default).
        max_misses: a track unmatched more than this many consecutive frames is removed.
        track_score_hits: prior hit count of a track's score (>= 0; 0: the mean detection score).
        motion: motion model config (``TASK_UTILS``); its noise values may be per-class dicts.
    """

    def __init__(self, classes=CLASSES, tracked_classes=TRACKING_CLASSES, score_threshold=0.3,
                 low_score_threshold=0.0, nms_iou_threshold=0.1, association="mahalanobis",
                 mahalanobis_gate=4.0, distance_gates=None, max_misses=3, track_score_hits=20.0,
                 motion=dict(type="ConstantVelocityKalman", accel_std=0.5, pos_std=0.8,
                             pos_rel_std=0.02, vel_std=0.5)):
        self.classes = tuple(classes)
        unknown = sorted(set(tracked_classes) - set(self.classes))
        if unknown:
            raise KeyError(f"tracker config 'tracked_classes' names unknown classes {unknown}")
        self.tracked_classes = tuple(tracked_classes)
        tracked_labels = [self.classes.index(c) for c in self.tracked_classes]
        self.score_thresholds = per_class(score_threshold, self.classes, "score_threshold",
                                          self.tracked_classes)
        _check_range(self.score_thresholds[tracked_labels], "score_threshold", 0.0, 1.0)
        self.low_score_threshold = float(low_score_threshold)
        _check_range(self.low_score_threshold, "low_score_threshold", 0.0,
                     float(np.min(self.score_thresholds[tracked_labels])))
        if nms_iou_threshold is not None:
            _check_range(nms_iou_threshold, "nms_iou_threshold", 0.0, 1.0, low_open=True)
        if association not in ASSOCIATIONS:
            raise ValueError(f"tracker config 'association' must be one of {ASSOCIATIONS}, "
                             f"got {association!r}")
        self.association = association
        self.mahalanobis_gate = float(mahalanobis_gate)
        _check_range(self.mahalanobis_gate, "mahalanobis_gate", 0.0, np.inf, low_open=True)
        self.gates = per_class(DEFAULT_DISTANCE_GATES if distance_gates is None else distance_gates,
                               self.classes, "distance_gates", self.tracked_classes)
        _check_range(self.gates[tracked_labels], "distance_gates", 0.0, np.inf, low_open=True)
        self.track_score_hits = float(track_score_hits)
        _check_range(self.track_score_hits, "track_score_hits", 0.0, np.inf)
        self.preprocess = DetectionPreprocessor(
            score_threshold=self.low_score_threshold, nms_iou_threshold=nms_iou_threshold,
            tracked_labels=tracked_labels)
        motion = {k: per_class(v, self.classes, f"motion.{k}", self.tracked_classes)
                  if isinstance(v, dict) else v for k, v in dict(motion).items()}
        self.motion = TASK_UTILS.build(motion)
        self.life_cycle = LifeCycle(max_misses)
        self.reset()

    def reset(self):
        """Forget every track (a scene change does this)."""
        self.tracks = Tracks()
        self._scene = None
        self._timestamp = None
        self._ego2global = self._global2ego = None
        self._sample_token = None

    def _check_frame(self, frame: dict):
        token = frame.get("sample_token", "?")
        missing = [k for k in FRAME_KEYS if k not in frame]
        if missing:
            raise KeyError(f"tracker frame of sample {token} lacks {missing}")
        boxes = np.asarray(frame["boxes"], dtype=np.float64)
        boxes = boxes.reshape(0, 9) if boxes.size == 0 else boxes
        scores = np.asarray(frame["scores"], dtype=np.float64).reshape(-1)
        labels = np.asarray(frame["labels"], dtype=np.int64).reshape(-1)
        ego2global = np.asarray(frame["ego2global"], dtype=np.float64)
        if boxes.ndim != 2 or boxes.shape[1] < 9 or not len(boxes) == len(scores) == len(labels):
            raise ValueError(f"sample {token}: boxes {boxes.shape}, scores {scores.shape} and "
                             f"labels {labels.shape} must be (N, 9), (N,), (N,)")
        if ego2global.shape != (4, 4):
            raise ValueError(f"sample {token}: ego2global must be 4x4, got {ego2global.shape}")
        if len(labels) and (labels.min() < 0 or labels.max() >= len(self.classes)):
            raise ValueError(f"sample {token}: labels outside [0, {len(self.classes)})")
        return token, boxes[:, :9], scores, labels, ego2global

    @staticmethod
    def centre_sigmas(frame: dict, token: str, n: int):
        """Per-detection centre standard deviation (N,) from the frame's optional ``sigmas``.

        ``sigmas`` is (N,) metres, or (N, A >= 2) per box attribute (DORT's predicted sigma of
        ``x, y, ...``), of which the ground-plane mean variance is used; NaN for a box without
        one (the range model then applies). None when absent.
        """
        if frame.get("sigmas") is None:
            return None
        sigmas = np.asarray(frame["sigmas"], dtype=np.float64)
        if sigmas.ndim == 2 and sigmas.shape[1] >= 2:
            sigmas = np.sqrt(0.5 * (sigmas[:, 0] ** 2 + sigmas[:, 1] ** 2))
        if sigmas.shape != (n,) or np.any(sigmas <= 0):
            raise ValueError(f"sample {token}: 'sigmas' must be (N,) or (N, A >= 2) positive "
                             f"standard deviations for N={n} boxes, got {sigmas.shape}")
        return sigmas

    def update(self, frame: dict) -> dict:
        """Track one frame.

        Args:
            frame: ``sample_token``, ``scene_token``, ``timestamp`` (int µs), ``ego2global``
                (4, 4), ``boxes`` (N, 9) reference-frame, ``scores`` (N,), ``labels`` (N,), and
                optionally ``sigmas`` (see :meth:`centre_sigmas`).

        Returns:
            dict with the tracked detections in canonical order (score descending): ``boxes``
            (K, 9), ``scores`` (K,) their tracks' scores, ``labels`` (K,), ``track_ids`` (K,)
            int64, and ``det_indices`` (K,), their indices in the input (detections that are
            filtered out, suppressed, of untracked classes, or low-score ones that extended no
            track are not returned).
        """
        token, boxes, scores, labels, ego2global = self._check_frame(frame)
        sigmas = self.centre_sigmas(frame, token, len(scores))
        timestamp = int(frame["timestamp"])
        if frame["scene_token"] != self._scene:
            self.reset()
            self._scene = frame["scene_token"]
        elif timestamp < self._timestamp:
            raise ValueError(f"sample {token}: timestamp {timestamp} goes back in time from sample "
                             f"{self._sample_token} ({self._timestamp}) in scene {self._scene}")

        # ``take`` rather than fancy indexing throughout: several times faster on these small
        # arrays, and the tracker runs at thousands of frames per second.
        keep = self.preprocess(boxes, scores, labels)
        boxes, scores, labels = boxes.take(keep, 0), scores.take(keep), labels.take(keep)
        measurements = boxes.take(MEASURED_COLUMNS, 1)
        pos_var = self.motion.position_var(measurements, labels,
                                           None if sigmas is None else sigmas.take(keep))
        high = scores >= self.score_thresholds.take(labels)
        track_ids = np.full(len(keep), -1, dtype=np.int64)
        out_scores = np.zeros(len(keep))

        global2ego = invert_transform(ego2global)
        if len(self.tracks):
            self._associate(boxes, scores, labels, high, measurements, pos_var, timestamp,
                            ego2global, global2ego, track_ids, out_scores)
        born = np.flatnonzero((track_ids < 0) & high)
        born_labels = labels.take(born)
        state, cov = self.motion.initiate(measurements.take(born, 0), born_labels, pos_var.take(born))
        births = self.life_cycle.birth(born_labels, state, cov, scores.take(born))
        track_ids[born] = births.ids
        out_scores[born] = births.score_sum / (1.0 + self.track_score_hits)
        self.tracks = self.tracks.extend(births)

        self._timestamp, self._sample_token = timestamp, token
        self._ego2global, self._global2ego = ego2global, global2ego
        out = np.flatnonzero(track_ids >= 0)
        return dict(sample_token=token, boxes=boxes.take(out, 0), scores=out_scores.take(out),
                    labels=labels.take(out), track_ids=track_ids.take(out), det_indices=keep.take(out))

    def _costs(self, boxes, labels, pos_var, track_xy, track_var, tracks, cur2prev, dt):
        """Association costs (K, T) of the detections against the tracks."""
        if self.association == "mahalanobis":
            return mahalanobis_matrix(boxes[:, :2], pos_var, labels, track_xy, track_var,
                                      tracks.labels, self.mahalanobis_gate)
        det_xy = detections_in_previous_frame(boxes, cur2prev, dt)
        return distance_matrix(det_xy, labels, tracks.state[:, :2], tracks.labels, self.gates)

    def _associate(self, boxes, scores, labels, high, measurements, pos_var, timestamp,
                   ego2global, global2ego, track_ids, out_scores):
        """Two-stage matching of the detections to the live tracks, the filter, track aging.

        Fills ``track_ids`` (K,) (-1 where unmatched) and ``out_scores`` (K,) in place.
        """
        tracks = self.tracks
        dt = (timestamp - self._timestamp) * 1e-6
        cur2prev = self._global2ego @ ego2global
        prev2cur = global2ego @ self._ego2global
        state, cov = self.motion.predict(tracks.state, tracks.cov, tracks.labels, dt)
        state, cov = self.motion.change_frame(state, cov, prev2cur)
        # Both stages in one greedy pass: high-score pairs first, then low-score ones.
        cost = self._costs(boxes, labels, pos_var, state[:, :2], cov[:, 0, 0], tracks, cur2prev, dt)
        det, trk = greedy_match(cost, scores, priority=~high).T
        matched = np.zeros(len(tracks), dtype=bool)
        matched[trk] = True
        state[trk], cov[trk] = self.motion.update(state.take(trk, 0), cov.take(trk, 0),
                                                  measurements.take(det, 0), labels.take(det),
                                                  pos_var.take(det))
        tracks.state, tracks.cov = state, cov
        score_sum = tracks.score_sum.take(trk) + scores.take(det)
        tracks.score_sum[trk] = score_sum
        track_ids[det] = tracks.ids.take(trk)
        out_scores[det] = score_sum / (tracks.hits.take(trk) + (1 + self.track_score_hits))
        self.tracks = self.life_cycle.step(tracks, matched)
