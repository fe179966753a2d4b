"""Detection pre-processing before association: score threshold and per-class 3D-IoU NMS.

The kept detections come back in a canonical order (score descending, then position), so the
tracker's result does not depend on the order of the input list.
"""
from __future__ import annotations

import numpy as np

from dort_plugin.registry import TASK_UTILS
from dort_plugin.structures.nms import canonical_order, class_nms_3d


@TASK_UTILS.register_module()
class DetectionPreprocessor:
    """Score threshold, class selection and per-class 3D-IoU NMS.

    Args:
        score_threshold: detections scoring below this are dropped.
        nms_iou_threshold: per-class 3D-IoU NMS threshold (None disables NMS).
        tracked_labels: class indices that are tracked (None: all).
    """

    def __init__(self, score_threshold: float = 0.25, nms_iou_threshold: float | None = 0.1,
                 tracked_labels=None):
        self.score_threshold = float(score_threshold)
        self.nms_iou_threshold = nms_iou_threshold
        self.tracked_labels = None if tracked_labels is None else np.asarray(tracked_labels)
        if self.tracked_labels is not None:  # lookup table: faster than np.isin per frame
            self._tracked = np.zeros(self.tracked_labels.max() + 1, dtype=bool)
            self._tracked[self.tracked_labels] = True

    def __call__(self, boxes: np.ndarray, scores: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """Indices (K,) of the detections to track, in canonical order (score descending).

        Args:
            boxes: (N, 9) float64.
            scores: (N,).
            labels: (N,) int.
        """
        keep = scores >= self.score_threshold
        if self.tracked_labels is not None:
            keep &= self._tracked[np.minimum(labels, len(self._tracked) - 1)] & \
                (labels < len(self._tracked))
        idx = np.flatnonzero(keep)
        idx = idx.take(canonical_order(boxes.take(idx, 0), scores.take(idx)))
        if self.nms_iou_threshold is not None and len(idx) > 1:
            idx = idx.take(class_nms_3d(boxes.take(idx, 0), labels.take(idx), self.nms_iou_threshold))
        return idx
