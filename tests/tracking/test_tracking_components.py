import math

import numpy as np
import pytest

from dort_plugin.structures.iou import iou_3d
from dort_plugin.structures.transforms import make_transform, yaw_to_quaternion
from dort_plugin.tracking.association import detections_in_previous_frame, distance_matrix, greedy_match
from dort_plugin.tracking.class_params import per_class
from dort_plugin.tracking.life_cycle import LifeCycle, Tracks
from dort_plugin.tracking.motion_model import ConstantVelocityKalman
from dort_plugin.tracking.preprocess import DetectionPreprocessor, class_nms_3d


def car(x, y, yaw=0.0, vx=0.0, vy=0.0, z=0.8):
    return [x, y, z, 4.0, 2.0, 1.5, yaw, vx, vy]


def test_greedy_match_goes_by_distance_not_list_order():
    # Detection 0 (best score, listed first) is 0.7 m from track 1 and 0.8 m from track 0;
    # detection 1 sits on track 1. Matching in list order would give 0-1 and 1-0.
    dist = np.array([[0.8, 0.7], [1.5, 0.0]])
    pairs = greedy_match(dist, np.array([0.9, 0.5]))
    assert sorted(map(tuple, pairs.tolist())) == [(0, 0), (1, 1)]


def test_greedy_match_ties_go_to_the_higher_score_and_gates_hold():
    dist = np.array([[1.0, np.inf], [1.0, np.inf]])
    assert greedy_match(dist, np.array([0.3, 0.8])).tolist() == [[1, 0]]
    assert greedy_match(np.full((2, 3), np.inf), np.ones(2)).shape == (0, 2)
    assert greedy_match(np.zeros((0, 3)), np.zeros(0)).shape == (0, 2)


def test_distance_matrix_class_aware_and_gated():
    det_xy = np.array([[0.0, 0.0], [10.0, 0.0]])
    track_xy = np.array([[3.0, 4.0], [10.5, 0.0], [0.0, 0.5]])
    gates = np.array([6.0, 1.0])
    dist = distance_matrix(det_xy, np.array([0, 1]), track_xy, np.array([0, 1, 1]), gates)
    expected = np.array([[5.0, np.inf, np.inf], [np.inf, 0.5, np.inf]])
    np.testing.assert_array_equal(dist, expected)


def test_detections_in_previous_frame_by_hand():
    # The ego moved 5 m forward and turned 90 degrees left; a detection 2 m ahead of it moving
    # at 4 m/s along its +x, 0.5 s later.
    cur2prev = make_transform(yaw_to_quaternion(math.pi / 2), [5.0, 0.0, 0.0])
    boxes = np.array([car(2.0, 0.0, vx=4.0)])
    # In the previous frame the detection was at (5, 2) minus 0.5 s * (0, 4).
    np.testing.assert_allclose(detections_in_previous_frame(boxes, cur2prev, 0.5), [[5.0, 0.0]],
                               atol=1e-12)


class FullKalman:
    """Textbook 4x4 Kalman filter of one track (the oracle for the factored filter)."""

    def __init__(self, x, pos_var, vel_var, accel_var):
        self.x, self.q = np.array(x, float), accel_var
        self.r = np.diag([pos_var] * 2 + [vel_var] * 2)
        self.p = self.r.copy()

    def predict(self, dt):
        f = np.eye(4)
        f[0, 2] = f[1, 3] = dt
        g = np.array([[dt * dt / 2, 0], [0, dt * dt / 2], [dt, 0], [0, dt]])
        self.x, self.p = f @ self.x, f @ self.p @ f.T + self.q * g @ g.T

    def rotate(self, a2b):
        g = np.kron(np.eye(2), a2b[:2, :2])
        self.x = g @ self.x + np.r_[a2b[:2, 3], 0, 0]
        self.p = g @ self.p @ g.T

    def update(self, z):
        k = self.p @ np.linalg.inv(self.p + self.r)
        self.x, self.p = self.x + k @ (z - self.x), (np.eye(4) - k) @ self.p


def test_kalman_equals_the_full_4x4_filter():
    rng = np.random.default_rng(0)
    kf = ConstantVelocityKalman(accel_std=1.5, pos_std=0.4, vel_std=0.8, init_vel_std=0.0)
    labels = np.zeros(1, np.int64)
    z0 = np.array([1.0, 2.0, 3.0, -1.0])
    state, cov = kf.initiate(z0[None], labels)
    oracle = FullKalman(z0, 0.16, 0.64, 2.25)
    for step in range(6):
        dt = 0.5 + 0.1 * step
        a2b = make_transform(yaw_to_quaternion(rng.uniform(-1, 1)), [*rng.normal(0, 3, 2), 0])
        state, cov = kf.predict(state, cov, labels, dt)
        state, cov = kf.change_frame(state, cov, a2b)
        oracle.predict(dt)
        oracle.rotate(a2b)
        z = oracle.x + rng.normal(0, 1, 4)
        state, cov = kf.update(state, cov, z[None], labels)
        oracle.update(z)
        np.testing.assert_allclose(state[0], oracle.x, atol=1e-10)
        np.testing.assert_allclose(np.kron(cov[0], np.eye(2)), oracle.p, atol=1e-10)


def test_kalman_predict_by_hand():
    kf = ConstantVelocityKalman(accel_std=2.0, pos_std=1.0, vel_std=2.0, init_vel_std=0.0)
    labels = np.zeros(2, np.int64)
    state, cov = kf.initiate(np.array([[0.0, 0.0, 2.0, -1.0], [5.0, 5.0, 0.0, 0.0]]), labels)
    np.testing.assert_allclose(cov[0], np.diag([1.0, 4.0]))
    state, cov = kf.predict(state, cov, labels, 0.5)
    np.testing.assert_allclose(state[0], [1.0, -0.5, 2.0, -1.0])
    # Var(x + 0.5 v) = 1 + 0.25 * 4, Cov(x, v) = 0.5 * 4, plus 4 * (dt^4/4, dt^3/2, dt^2).
    np.testing.assert_allclose(cov[0], [[2.0 + 0.0625, 2.0 + 0.25], [2.0 + 0.25, 4.0 + 1.0]])
    # Measuring the predicted state changes nothing but shrinks the covariance.
    new_state, new_cov = kf.update(state, cov, state.copy(), labels)
    np.testing.assert_allclose(new_state, state)
    assert np.all(np.linalg.eigvalsh(cov - new_cov) >= -1e-12)
    moved, _ = kf.change_frame(state, cov, make_transform(yaw_to_quaternion(math.pi / 2),
                                                          [10.0, 0.0, 0.0]))
    np.testing.assert_allclose(moved[0], [10.5, 1.0, 1.0, 2.0], atol=1e-12)


def test_kalman_per_class_noise():
    kf = ConstantVelocityKalman(pos_std=np.array([1.0, 3.0]), vel_std=1.0, init_vel_std=0.0)
    _, cov = kf.initiate(np.zeros((2, 4)), np.array([1, 0]))
    np.testing.assert_allclose(cov[:, 0, 0], [9.0, 1.0])


def test_class_nms_3d():
    boxes = np.array([car(0, 0), car(0.5, 0), car(0.5, 0, z=3.0), car(10, 0), car(0.2, 0.1)])
    labels = np.array([0, 0, 0, 0, 1])
    # Box 1 overlaps box 0 (IoU 0.78); box 2 sits above it; box 4 is another class.
    assert class_nms_3d(boxes, labels, 0.1).tolist() == [0, 2, 3, 4]
    # A suppressed box suppresses nothing: 0 kills 1, 1 would have killed 2, 2 survives.
    chain = np.array([car(0, 0), car(2.5, 0), car(5.0, 0)])
    assert class_nms_3d(chain, np.zeros(3, np.int64), 0.1).tolist() == [0, 2]


def test_class_nms_3d_equals_the_definition_on_random_boxes():
    # Dense exact 3D IoU and the textbook greedy walk against the compiled candidates and bounds
    # (clusters of near-duplicates of two classes: most pairs decided by the bounds, some not).
    rng = np.random.default_rng(7)
    for trial in range(20):
        centres = rng.uniform(-6, 6, (6, 2))
        n = 40
        boxes = np.zeros((n, 9))
        boxes[:, :2] = centres[rng.integers(0, 6, n)] + rng.normal(0, 0.8, (n, 2))
        boxes[:, 2] = rng.normal(0.8, 0.3, n)
        boxes[:, 3:6] = rng.uniform([1.0, 0.6, 0.8], [5.0, 2.5, 2.0], (n, 3))
        boxes[:, 6] = rng.uniform(-np.pi, np.pi, n)
        labels = rng.integers(0, 2, n)
        threshold = (0.1, 0.3)[trial % 2]
        over = (iou_3d(boxes, boxes) > threshold) & (labels[:, None] == labels[None, :])
        keep = np.zeros(n, dtype=bool)
        for i in range(n):
            keep[i] = not any(keep[k] and over[k, i] for k in range(i))
        assert class_nms_3d(boxes, labels, threshold).tolist() == np.flatnonzero(keep).tolist(), trial


def test_preprocessor_threshold_classes_and_canonical_order():
    boxes = np.array([car(0, 0), car(20, 0), car(40, 0), car(60, 0)])
    scores = np.array([0.3, 0.9, 0.2, 0.9])
    pre = DetectionPreprocessor(score_threshold=0.25, tracked_labels=[0, 2])
    labels = np.array([0, 0, 0, 1])
    assert pre(boxes, scores, labels).tolist() == [1, 0]
    assert pre(boxes[::-1], scores[::-1], labels[::-1]).tolist() == [2, 3]


def test_life_cycle_ages_and_removes():
    life = LifeCycle(max_misses=1)
    tracks = life.birth(np.array([0, 1, 2]), np.zeros((3, 4)), np.zeros((3, 2, 2)),
                        np.array([0.9, 0.5, 0.2]))
    assert tracks.ids.tolist() == [0, 1, 2] and tracks.hits.tolist() == [1, 1, 1]
    assert tracks.score_sum.tolist() == [0.9, 0.5, 0.2]
    tracks = life.step(tracks, np.array([True, False, False]))
    assert tracks.misses.tolist() == [0, 1, 1]
    tracks = life.step(tracks, np.array([False, True, False]))
    assert tracks.ids.tolist() == [0, 1] and tracks.hits.tolist() == [2, 2]
    assert life.new_ids(2).tolist() == [3, 4]
    assert len(Tracks().extend(tracks)) == 2
    with pytest.raises(ValueError):
        LifeCycle(-1)


def test_per_class_values():
    classes = ("car", "bus", "barrier")
    np.testing.assert_array_equal(per_class(2.0, classes, "k"), [2.0, 2.0, 2.0])
    out = per_class({"car": 1.0, "bus": 3.0}, classes, "k", required=("car", "bus"))
    assert out[:2].tolist() == [1.0, 3.0] and math.isnan(out[2])
    with pytest.raises(KeyError, match="'k'.*bus"):
        per_class({"car": 1.0}, classes, "k", required=("car", "bus"))
