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
from dort_plugin.structures.nms import CLASS_OFFSET
from dort_plugin.structures.transforms import apply_transform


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
    # Each class is moved CLASS_OFFSET metres along x (as torchvision's batched NMS does), so
    # pairs of different classes land far beyond any gate without a (D, T) label comparison.
    dx = (det_xy[:, 0] + CLASS_OFFSET * det_labels)[:, None] - (track_xy[:, 0] + CLASS_OFFSET * track_labels)
    dy = det_xy[:, 1, None] - track_xy[:, 1]
    d2 = dx * dx
    d2 += dy * dy
    d2 /= det_var[:, None] + track_var
    d2[~(d2 <= gate)] = np.inf  # NaN too
    return d2


# Below this many candidate pairs (the usual case: gated costs leave about one per detection)
# a plain loop over the sorted pairs beats the array rounds, whose every step costs a few µs.
LOOP_PAIRS = 128


def greedy_match(cost: np.ndarray, det_scores: np.ndarray, priority=None) -> np.ndarray:
    """Greedy one-to-one matching in ascending cost, ties by detection score (descending).

    Exactly the loop "take the cheapest pair whose detection and track are both free". With many
    candidate pairs it runs without the loop over pairs: a pair that is the cheapest of both its
    row and its column among the remaining pairs is the one the loop would take, so rounds of such
    mutual minima (on the pairs' ranks, which break ties) remove all of the loop's pairs, usually
    in one or two rounds.

    Args:
        cost: (D, T) costs, ``inf`` for impossible pairs.
        det_scores: (D,).
        priority: optional (D,) integer stage of each detection; every pair of a lower stage goes
            before any of a higher one (the two-stage association in one pass).

    Returns:
        (K, 2) int array of ``(detection, track)`` pairs, in the loop's order.
    """
    flat = np.isfinite(cost).ravel().nonzero()[0]   # the finite pairs, row-major
    if not len(flat):
        return np.zeros((0, 2), dtype=np.int64)
    di = flat // cost.shape[1]
    ti = flat - di * cost.shape[1]
    keys = (ti, -det_scores.take(di), cost.take(flat))
    order = np.lexsort(keys if priority is None else keys + (np.take(priority, di),))
    if len(order) <= LOOP_PAIRS:
        return _pair_loop(di.take(order), ti.take(order), cost.shape)
    unused = len(order)
    rank = np.full(cost.shape, unused, dtype=np.int64)
    rank[di[order], ti[order]] = np.arange(len(order))
    rows = np.arange(cost.shape[0])
    found = []
    while True:
        best_track = rank.argmin(axis=1)
        row_min = rank[rows, best_track]
        mutual = (row_min < unused) & (rank.min(axis=0)[best_track] == row_min)
        if not mutual.any():
            break
        d = np.flatnonzero(mutual)
        t = best_track[d]
        found.append(np.stack([row_min[d], d, t], axis=1))
        rank[d, :] = unused
        rank[:, t] = unused
    found = np.concatenate(found)
    return found[np.argsort(found[:, 0])][:, 1:]


def _pair_loop(dets: np.ndarray, tracks: np.ndarray, shape: tuple) -> np.ndarray:
    """The greedy loop itself over pairs already in order: (K, 2) ``(detection, track)``.

    A pair alone in its row and its column is taken whatever the order (nothing competes for
    it), so only the contested pairs go through the Python loop: with gated costs, few do.
    """
    lone = (np.bincount(dets, minlength=shape[0]).take(dets) == 1) & \
        (np.bincount(tracks, minlength=shape[1]).take(tracks) == 1)
    contested = np.flatnonzero(~lone)
    if len(contested):
        used_d, used_t = set(), set()
        for k, d, t in zip(contested.tolist(), dets.take(contested).tolist(),
                           tracks.take(contested).tolist()):
            if d not in used_d and t not in used_t:
                used_d.add(d)
                used_t.add(t)
                lone[k] = True
    taken = np.flatnonzero(lone)                      # in the loop's order
    return np.stack([dets.take(taken), tracks.take(taken)], axis=1)
