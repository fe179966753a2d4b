"""Greedy non-maximum suppression: one greedy pass, and the three overlap tests built on it.

* :func:`circle_nms`: BEV centre distance under a radius (CenterPoint's heads);
* :func:`nms_bev`: class-aware rotated BEV IoU (the PGD head merging its cameras);
* :func:`class_nms_3d`: class-aware exact 3D IoU on numpy boxes (the tracker's pre-processing),
  which tests only the candidate pairs whose BEV circles meet, so that a frame of hundreds of
  boxes does not build a dense IoU matrix.

All of them keep the best-scoring box and drop the lower-scoring ones it overlaps, then go on with
the next box still kept (:func:`greedy_keep`). :func:`canonical_order` is the score order that
does not depend on the input's order (the tracker's, and the tracking metric's for equal scores).
"""
from __future__ import annotations

import numpy as np
import torch

from dort_plugin.structures.iou import bev_iou, close_pairs, iou_3d_aligned, iou_3d_bounds_of, overlap_stats

# Metres between classes for class-aware tests by position offsets: far beyond any box or gate
# ((1e6 m)^2 over a variance of up to 1e10 m^2 still exceeds any Mahalanobis gate).
CLASS_OFFSET = 1e6


def canonical_order(boxes: np.ndarray, scores: np.ndarray) -> np.ndarray:
    """Indices sorting detections by score descending, ties by x, y, z (order-independent).

    Args:
        boxes: (N, 9) numpy boxes.
        scores: (N,).
    """
    return np.lexsort((boxes[:, 2], boxes[:, 1], boxes[:, 0], -scores))


def greedy_keep(num: int, better: np.ndarray, worse: np.ndarray) -> np.ndarray:
    """The greedy pass of NMS over ``num`` boxes sorted by descending score.

    Args:
        num: number of boxes.
        better, worse: (P,) int arrays, pair ``k`` says that box ``better[k]`` suppresses box
            ``worse[k] > better[k]`` if it is kept; ``better`` ascending.

    Returns:
        (num,) bool mask of the kept boxes.
    """
    suppressed = np.zeros(num, dtype=bool)
    # ``better`` ascends, so when a pair is reached its better box's own fate is already final.
    for i, j in zip(better.tolist(), worse.tolist()):
        if not suppressed[i]:
            suppressed[j] = True
    return ~suppressed


def greedy_suppress(overlap: torch.Tensor) -> torch.Tensor:
    """Greedy NMS over boxes sorted by descending score, from a dense overlap test.

    Args:
        overlap: ``(K, K)`` bool; row i marks the boxes that box i suppresses if it is kept.

    Returns:
        ``(K,)`` bool mask of the kept boxes (on ``overlap``'s device).
    """
    pairs = torch.triu(overlap, diagonal=1).nonzero().cpu().numpy()  # row-major: first column ascends
    keep = greedy_keep(len(overlap), pairs[:, 0], pairs[:, 1])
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


def class_nms_3d(boxes: np.ndarray, labels: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Greedy per-class NMS with the exact 3D IoU; boxes must be sorted by score descending.

    Args:
        boxes: (N, 9) sorted by score, best first.
        labels: (N,) class indices; boxes of different classes never suppress each other.
        iou_threshold: a box is dropped when its IoU with a better kept box exceeds this.

    Returns:
        (K,) indices of the kept boxes, ascending (i.e. still by score).
    """
    # BEV candidates suffice: a pair without vertical overlap gets IoU 0 below. Each class is
    # moved CLASS_OFFSET metres along x (as torchvision's batched NMS does): boxes of different
    # classes never meet, without a (N, N) label comparison.
    stats = overlap_stats(boxes)                                       # (6, N)
    x = boxes[:, 0] + CLASS_OFFSET * labels
    better, worse, d2 = close_pairs(x, boxes[:, 1], stats[1], x, boxes[:, 1], stats[1])
    tri = np.flatnonzero(better < worse)                               # still row-major
    better, worse, d2 = better.take(tri), worse.take(tri), d2.take(tri)
    if len(better):
        # Circle bounds decide most pairs; the exact IoU runs on the undecided rest only.
        # (``take``: several times faster than fancy indexing on these few pairs.)
        lower, upper = iou_3d_bounds_of(stats.take(better, 1), stats.take(worse, 1),
                                        np.sqrt(d2))
        over = lower > iou_threshold
        undecided = np.flatnonzero(~over & (upper > iou_threshold))
        if len(undecided):
            over[undecided] = iou_3d_aligned(boxes.take(better.take(undecided), 0),
                                             boxes.take(worse.take(undecided), 0)) > iou_threshold
        better, worse = better[over], worse[over]  # still ascending ``better``
    return np.flatnonzero(greedy_keep(len(boxes), better, worse))
