"""Greedy non-maximum suppression: one greedy pass, and the three overlap tests built on it.

* :func:`circle_nms`: BEV centre distance under a radius (CenterPoint's heads);
* :func:`nms_bev`: class-aware rotated BEV IoU (the PGD head merging its cameras);
* :func:`class_nms_3d`: class-aware exact 3D IoU on numpy boxes (the tracker's pre-processing),
  one compiled loop: cheap IoU bounds decide most pairs, so the polygon clipping runs on a few
  and no IoU matrix is built.

All of them keep the best-scoring box and drop the lower-scoring ones it overlaps, then go on with
the next box still kept (:func:`greedy_keep`). :func:`canonical_order` is the score order that
does not depend on the input's order (the tracker's, and the tracking metric's for equal scores).
"""
from __future__ import annotations

import numpy as np
import torch

from dort_plugin.structures.iou import bev_iou, iou_3d_bounds_pair, iou_3d_pair
from dort_plugin.utils.jit import njit


def canonical_order(boxes: np.ndarray, scores: np.ndarray) -> np.ndarray:
    """Indices sorting detections by score descending, ties by x, y, z (order-independent).

    Args:
        boxes: (N, 9) numpy boxes.
        scores: (N,).
    """
    return np.lexsort((boxes[:, 2], boxes[:, 1], boxes[:, 0], -scores))


@njit
def greedy_keep(num: int, better: np.ndarray, worse: np.ndarray) -> np.ndarray:
    """The greedy pass of NMS over ``num`` boxes sorted by descending score.

    Args:
        num: number of boxes.
        better, worse: (P,) int arrays, pair ``k`` says that box ``better[k]`` suppresses box
            ``worse[k] > better[k]`` if it is kept; ``better`` ascending.

    Returns:
        (num,) bool mask of the kept boxes.
    """
    suppressed = np.zeros(num, dtype=np.bool_)
    # ``better`` ascends, so when a pair is reached its better box's own fate is already final.
    for k in range(len(better)):
        if not suppressed[better[k]]:
            suppressed[worse[k]] = True
    return ~suppressed


def greedy_suppress(overlap: torch.Tensor) -> torch.Tensor:
    """Greedy NMS over boxes sorted by descending score, from a dense overlap test.

    Args:
        overlap: ``(K, K)`` bool; row i marks the boxes that box i suppresses if it is kept.

    Returns:
        ``(K,)`` bool mask of the kept boxes (on ``overlap``'s device).
    """
    pairs = torch.triu(overlap, diagonal=1).nonzero().cpu().numpy()  # row-major: first column ascends
    keep = greedy_keep(len(overlap), np.ascontiguousarray(pairs[:, 0]), np.ascontiguousarray(pairs[:, 1]))
    return torch.from_numpy(keep).to(overlap.device)


def circle_nms(centers: torch.Tensor, scores: torch.Tensor, radius: torch.Tensor,
               labels: torch.Tensor | None = None) -> torch.Tensor:
    """Keep the best-scoring box and drop lower ones whose centre is closer than the radius.

    Args:
        centers: ``(K, 2)`` BEV centres ``x, y`` in metres.
        scores: ``(K,)``.
        radius: ``(K,)`` suppression radius of each box (metres; e.g. per class), or a scalar.
        labels: ``(K,)`` optional; if given, boxes only suppress boxes of the same label.

    Returns:
        ``(K',)`` long indices of the kept boxes, by decreasing score.
    """
    order = scores.argsort(descending=True)
    c = centers[order]
    r = torch.as_tensor(radius, dtype=c.dtype, device=c.device).expand(len(order))[order]
    close = torch.cdist(c, c) < r[:, None]  # row i: the boxes that box i would suppress
    if labels is not None:
        lab = labels[order]
        close &= lab[:, None] == lab[None, :]
    return order[greedy_suppress(close)]


def nms_bev(boxes: torch.Tensor, scores: torch.Tensor, labels: torch.Tensor,
            iou_thr: float) -> torch.Tensor:
    """Class-aware greedy NMS on rotated BEV IoU.

    Args:
        boxes: (K, 9); scores: (K,); labels: (K,).
        iou_thr: a box is suppressed by a higher-scoring box of its class with BEV IoU above this.

    Returns:
        (K',) int64 indices of the kept boxes, by descending score.
    """
    order = scores.argsort(descending=True)
    boxes, labels = boxes[order], labels[order]
    over = (bev_iou(boxes, boxes) > iou_thr) & (labels[:, None] == labels[None, :])
    return order[greedy_suppress(over)]


@njit
def _class_nms(boxes, labels, iou_threshold):
    # The textbook greedy walk, compiled: each kept box suppresses the worse boxes of its class
    # that it overlaps. The cheap IoU bounds decide most pairs (the upper bound is 0 once the
    # circumscribed circles are apart), the polygon clipping the rest.
    n = len(boxes)
    suppressed = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        if suppressed[i]:
            continue
        for j in range(i + 1, n):
            if suppressed[j] or labels[j] != labels[i]:
                continue
            lower, upper = iou_3d_bounds_pair(boxes[i], boxes[j])
            if lower > iou_threshold or (upper > iou_threshold
                                         and iou_3d_pair(boxes[i], boxes[j]) > iou_threshold):
                suppressed[j] = True
    return np.flatnonzero(~suppressed)


def class_nms_3d(boxes: np.ndarray, labels: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Greedy per-class NMS with the exact 3D IoU; boxes must be sorted by score descending.

    Args:
        boxes: (N, 9) sorted by score, best first.
        labels: (N,) class indices; boxes of different classes never suppress each other.
        iou_threshold: a box is dropped when its IoU with a better kept box exceeds this.

    Returns:
        (K,) indices of the kept boxes, ascending (i.e. still by score).
    """
    return _class_nms(np.ascontiguousarray(boxes, dtype=np.float64), np.ascontiguousarray(labels, dtype=np.int64),
                      float(iou_threshold))
