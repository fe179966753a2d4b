"""Detection-to-track association costs and the greedy one-to-one matching.

Two costs:

* :func:`mahalanobis_matrix` (the tracker's default): the squared Mahalanobis distance between a
  detection's centre and the track's Kalman prediction, under the innovation covariance
  ``S = P + R`` (the track's predicted position variance plus the detection's measurement
  variance). A far match is accepted when the track or the detection is uncertain (a distant
  camera detection, a track that coasted), a near one is refused when both are confident.
* :func:`distance_matrix`, CenterPoint's: each current detection is moved into the previous
  frame's reference frame (ego poses) and back in time by its own velocity, then compared in BEV
  with the tracks' positions at the previous frame, within a per-class distance gate.

Pairs of different classes are impossible. Matching is greedy in ascending cost over all pairs
(not in detection-list order, the CenterPoint tracker's known flaw), ties going to the
higher-scoring detection.
"""
from __future__ import annotations

import numpy as np

from dort_plugin.structures.boxes import shift_boxes_in_time
from dort_plugin.structures.transforms import apply_transform
from dort_plugin.utils.jit import njit


def detections_in_previous_frame(boxes: np.ndarray, cur2prev: np.ndarray, dt: float) -> np.ndarray:
    """BEV centres (N, 2) where the detections were at the previous frame.

    Args:
        boxes: (N, 9) current reference frame.
        cur2prev: (4, 4) current reference frame -> previous reference frame.
        dt: seconds between the frames (>= 0).
    """
    # Back in time in the current frame (the conventions' order), then a point transform.
    return apply_transform(cur2prev, shift_boxes_in_time(boxes, -dt)[:, :3])[:, :2]


def distance_matrix(det_xy: np.ndarray, det_labels: np.ndarray, track_xy: np.ndarray,
                    track_labels: np.ndarray, gates: np.ndarray) -> np.ndarray:
    """BEV L2 distances (D, T), ``inf`` across classes and beyond the detection class's gate.

    Args:
        det_xy: (D, 2) detection centres (previous frame, back in time).
        det_labels: (D,) class indices.
        track_xy: (T, 2) track centres at the previous frame.
        track_labels: (T,).
        gates: (C,) maximum matching distance per class (m).
    """
    dx = det_xy[:, None, 0] - track_xy[None, :, 0]
    dy = det_xy[:, None, 1] - track_xy[None, :, 1]
    dist = np.sqrt(dx * dx + dy * dy)
    allowed = (det_labels[:, None] == track_labels[None, :]) & (dist <= gates[det_labels][:, None])
    return np.where(allowed, dist, np.inf)


def mahalanobis_matrix(det_xy: np.ndarray, det_var: np.ndarray, det_labels: np.ndarray,
                       track_xy: np.ndarray, track_var: np.ndarray, track_labels: np.ndarray,
                       gate: float) -> np.ndarray:
    """Squared Mahalanobis distances (D, T), ``inf`` across classes and beyond ``gate``.

    The position noise is isotropic in the ground plane (the Kalman filter's form), so ``S`` is
    ``s * I2`` and ``d^2 = |det - track|^2 / s`` with ``s = det_var + track_var``.

    Args:
        det_xy: (D, 2) detection centres, current frame.
        det_var: (D,) per-axis variance of each detection's centre.
        det_labels: (D,) class indices.
        track_xy: (T, 2) predicted track centres, current frame.
        track_var: (T,) per-axis variance of each prediction.
        track_labels: (T,).
        gate: largest accepted squared distance (chi-square with 2 degrees of freedom: 9.21 keeps
            99 % of true matches).
    """
    return _mahalanobis(np.ascontiguousarray(det_xy, dtype=np.float64), np.asarray(det_var, dtype=np.float64),
                        np.asarray(det_labels, dtype=np.int64), np.ascontiguousarray(track_xy, dtype=np.float64),
                        np.asarray(track_var, dtype=np.float64), np.asarray(track_labels, dtype=np.int64),
                        float(gate))


@njit
def _mahalanobis(det_xy, det_var, det_labels, track_xy, track_var, track_labels, gate):
    # A compiled loop: the array version costs ten (D, T) operations, and most pairs are of
    # different classes, which the loop skips.
    cost = np.full((len(det_xy), len(track_xy)), np.inf)
    for i in range(len(det_xy)):
        for j in range(len(track_xy)):
            if det_labels[i] != track_labels[j]:
                continue
            dx, dy = det_xy[i, 0] - track_xy[j, 0], det_xy[i, 1] - track_xy[j, 1]
            d2 = (dx * dx + dy * dy) / (det_var[i] + track_var[j])
            if d2 <= gate:  # False for NaN too
                cost[i, j] = d2
    return cost


@njit
def _greedy_pairs(cost, det_scores, priority):
    d_count, t_count = cost.shape
    flat = np.flatnonzero(np.isfinite(cost.ravel()))   # the finite pairs, row-major
    di, ti = flat // t_count, flat % t_count
    # The loop's order by successive stable sorts, the least significant key first: track, then
    # detection score (descending), cost, stage; equal keys keep the row-major order.
    order = np.argsort(ti, kind="mergesort")
    order = order[np.argsort(-det_scores[di[order]], kind="mergesort")]
    order = order[np.argsort(cost.ravel()[flat[order]], kind="mergesort")]
    order = order[np.argsort(priority[di[order]], kind="mergesort")]
    free_d, free_t = np.ones(d_count, np.bool_), np.ones(t_count, np.bool_)
    pairs = np.empty((min(d_count, t_count), 2), np.int64)
    count = 0
    for k in order:
        d, t = di[k], ti[k]
        if free_d[d] and free_t[t]:
            free_d[d], free_t[t] = False, False
            pairs[count, 0], pairs[count, 1] = d, t
            count += 1
    return pairs[:count]


def greedy_match(cost: np.ndarray, det_scores: np.ndarray, priority=None) -> np.ndarray:
    """Greedy one-to-one matching in ascending cost, ties by detection score (descending).

    Exactly the loop "take the cheapest pair whose detection and track are both free", over the
    pairs ordered by (stage, cost, -score, track, detection); compiled (a loop of dependent steps).

    Args:
        cost: (D, T) costs, ``inf`` for impossible pairs.
        det_scores: (D,).
        priority: optional (D,) integer stage of each detection; every pair of a lower stage goes
            before any of a higher one (the two-stage association in one pass).

    Returns:
        (K, 2) int array of ``(detection, track)`` pairs, in the loop's order.
    """
    cost = np.ascontiguousarray(cost, dtype=np.float64)
    priority = np.zeros(len(cost), np.int64) if priority is None else np.asarray(priority, dtype=np.int64)
    return _greedy_pairs(cost, np.asarray(det_scores, dtype=np.float64), priority)
