import math

import numpy as np
import pytest
import torch

from dort_plugin.structures import transforms as tf
from dort_plugin.structures.boxes import (
    bev_corners,
    box_corners,
    check_boxes,
    limit_yaw,
    shift_boxes_in_time,
    transform_boxes,
)


def random_boxes(rng, n):
    boxes = np.zeros((n, 9))
    boxes[:, :3] = rng.uniform(-20, 20, (n, 3))
    boxes[:, 3:6] = rng.uniform(0.5, 5, (n, 3))
    boxes[:, 6] = rng.uniform(-math.pi, math.pi, n)
    boxes[:, 7:9] = rng.uniform(-10, 10, (n, 2))
    return boxes


def test_box_corners_hand_computed():
    # Centre (1, 2, 3), l=4 along the heading, w=2, h=1, heading +y (yaw = pi/2).
    box = np.array([[1.0, 2.0, 3.0, 4.0, 2.0, 1.0, math.pi / 2, 0.0, 0.0]])
    corners = box_corners(box)[0]
    # Front-left: 2 m ahead (+y), 1 m to the left (-x); rear-left, rear-right, front-right.
    bev = [[0.0, 4.0], [0.0, 0.0], [2.0, 0.0], [2.0, 4.0]]
    expected = np.array([[*p, 2.5] for p in bev] + [[*p, 3.5] for p in bev])
    np.testing.assert_allclose(corners, expected, atol=1e-12)
    np.testing.assert_allclose(bev_corners(box)[0], np.array(bev), atol=1e-12)


def test_bev_corners_counter_clockwise_and_consistent():
    boxes = random_boxes(np.random.default_rng(0), 30)
    bev = bev_corners(boxes)
    np.testing.assert_allclose(bev, box_corners(boxes)[:, :4, :2], atol=1e-12)
    x, y = bev[..., 0], bev[..., 1]
    signed_area = 0.5 * np.sum(x * np.roll(y, -1, 1) - np.roll(x, -1, 1) * y, axis=1)
    np.testing.assert_allclose(signed_area, boxes[:, 3] * boxes[:, 4], rtol=1e-12)


def test_numpy_and_torch_agree_and_keep_type():
    boxes = random_boxes(np.random.default_rng(1), 10)
    t = torch.tensor(boxes, dtype=torch.float32, requires_grad=True)
    out = box_corners(t)
    assert isinstance(out, torch.Tensor) and out.dtype == torch.float32
    np.testing.assert_allclose(out.detach().numpy(), box_corners(boxes), atol=1e-4)
    out.sum().backward()
    assert torch.isfinite(t.grad).all() and t.grad.abs().sum() > 0
    assert isinstance(box_corners(boxes), np.ndarray)


def test_transform_boxes_matches_transformed_corners():
    rng = np.random.default_rng(2)
    boxes = random_boxes(rng, 20)
    T = tf.make_transform(tf.yaw_to_quaternion(0.7), [3.0, -4.0, 1.5])
    out = transform_boxes(boxes, T)
    # Same corner order: the corners are defined relative to the heading.
    np.testing.assert_allclose(box_corners(out), tf.apply_transform(T, box_corners(boxes)),
                               atol=1e-9)
    # Velocity rotates without translating.
    vel = np.concatenate([boxes[:, 7:9], np.zeros((20, 1))], 1) @ T[:3, :3].T
    np.testing.assert_allclose(out[:, 7:9], vel[:, :2], atol=1e-12)
    assert np.all(out[:, 6] >= -math.pi) and np.all(out[:, 6] < math.pi)
    # Per-box transforms and torch inputs give the same result.
    per_box = transform_boxes(boxes, np.repeat(T[None], 20, 0))
    np.testing.assert_allclose(per_box, out, atol=1e-12)
    as_torch = transform_boxes(torch.tensor(boxes), torch.tensor(T))
    np.testing.assert_allclose(as_torch.numpy(), out, atol=1e-12)


def test_transform_boxes_composes_and_inverts():
    rng = np.random.default_rng(3)
    boxes = random_boxes(rng, 15)
    a = tf.make_transform(tf.yaw_to_quaternion(2.5), [10.0, 1.0, 0.0])
    b = tf.make_transform(tf.yaw_to_quaternion(-1.2), [0.0, 5.0, -2.0])
    np.testing.assert_allclose(transform_boxes(transform_boxes(boxes, a), b),
                               transform_boxes(boxes, b @ a), atol=1e-9)
    back = transform_boxes(transform_boxes(boxes, a), tf.invert_transform(a))
    np.testing.assert_allclose(back, boxes, atol=1e-9)


def test_transform_boxes_flip_and_scale():
    box = np.array([[2.0, 3.0, 1.0, 4.0, 2.0, 1.5, 0.3, 1.0, 2.0]])
    flip_y = np.diag([1.0, -1.0, 1.0, 1.0])
    np.testing.assert_allclose(transform_boxes(box, flip_y),
                               [[2.0, -3.0, 1.0, 4.0, 2.0, 1.5, -0.3, 1.0, -2.0]], atol=1e-12)
    scale = np.diag([2.0, 2.0, 2.0, 1.0])
    np.testing.assert_allclose(transform_boxes(box, scale),
                               [[4.0, 6.0, 2.0, 8.0, 4.0, 3.0, 0.3, 2.0, 4.0]], atol=1e-12)


def test_extra_columns_are_carried():
    boxes = np.concatenate([random_boxes(np.random.default_rng(4), 3), np.arange(3.0)[:, None]], 1)
    out = transform_boxes(boxes, np.eye(4))
    np.testing.assert_allclose(out, boxes, atol=1e-12)


def test_limit_yaw_wraps_to_half_open_interval():
    yaw = np.array([-math.pi, math.pi, 3 * math.pi / 2, -7.0, 0.1])
    out = limit_yaw(yaw)
    np.testing.assert_allclose(out, [-math.pi, -math.pi, -math.pi / 2, -7.0 + 2 * math.pi, 0.1])
    np.testing.assert_allclose(limit_yaw(torch.tensor(yaw)).numpy(), out)


def test_yaw_quaternion_round_trip_one_and_many():
    yaw = np.linspace(-3.1, 3.1, 13)
    q = tf.yaw_to_quaternion(yaw)
    assert q.shape == (13, 4)
    np.testing.assert_allclose(q[5], [math.cos(yaw[5] / 2), 0.0, 0.0, math.sin(yaw[5] / 2)], atol=1e-15)
    np.testing.assert_allclose(tf.quaternion_yaw(3.0 * q), yaw, atol=1e-12)  # normalised first
    assert tf.quaternion_yaw(q[5]) == pytest.approx(yaw[5], abs=1e-12)
    # A tilted rotation: the yaw of the projected heading (the rotated +x axis), as the devkit.
    tilted = tf.quaternion_to_matrix(tf.yaw_to_quaternion(1.0)) @ tf.quaternion_to_matrix([0.99, 0.1, 0.05, 0.0])
    q_tilt = tf.matrix_to_quaternion(tilted)
    heading = tilted[:, 0]
    assert tf.quaternion_yaw(q_tilt) == pytest.approx(math.atan2(heading[1], heading[0]), abs=1e-12)
    assert tf.quaternion_yaw(q_tilt[None])[0] == pytest.approx(tf.quaternion_yaw(q_tilt), abs=1e-15)


def test_shift_boxes_in_time():
    box = np.array([[1.0, 2.0, 0.5, 4.0, 2.0, 1.5, 0.0, 3.0, -1.0]])
    np.testing.assert_allclose(shift_boxes_in_time(box, -0.5),
                               [[-0.5, 2.5, 0.5, 4.0, 2.0, 1.5, 0.0, 3.0, -1.0]])


def test_check_boxes_rejects_bad_shape():
    with pytest.raises(ValueError, match=r"\(N, 9\)"):
        check_boxes(np.zeros((3, 7)))


def test_shift_boxes_in_time_per_box_and_torch():
    boxes = random_boxes(np.random.default_rng(5), 4)
    dt = np.array([0.5, -1.0, 0.0, 2.0])
    out = shift_boxes_in_time(boxes, dt)
    np.testing.assert_allclose(out[:, :2], boxes[:, :2] + boxes[:, 7:9] * dt[:, None])
    np.testing.assert_array_equal(out[:, 2:], boxes[:, 2:])
    np.testing.assert_allclose(shift_boxes_in_time(torch.tensor(boxes), torch.tensor(dt)).numpy(),
                               out)
