"""Kalman filter and life cycle: behaviours the older tests left open (issue 22)."""
import numpy as np
import pytest

from dort_plugin.tracking.life_cycle import LifeCycle, Tracks
from dort_plugin.tracking.motion_model import ConstantVelocityKalman


def test_kalman_defaults_by_hand():
    kf = ConstantVelocityKalman()              # accel 3, pos 0.5, vel 1, init vel 2
    state, cov = kf.initiate(np.array([[1.0, 2.0, 3.0, 4.0]], dtype=np.float32), np.zeros(1, np.int64))
    assert state.dtype == np.float64
    # The state is the filter's own copy, never a view of the caller's detections.
    measured = np.array([[1.0, 2.0, 3.0, 4.0]])
    own, _ = kf.initiate(measured, np.zeros(1, np.int64))
    assert not np.shares_memory(own, measured)
    np.testing.assert_allclose(cov[0], np.diag([0.25, 1.0 + 4.0]))
    _, pred = kf.predict(state, cov, np.zeros(1, np.int64), 1.0)
    # F P F^T + 9 * [[1/4, 1/2], [1/2, 1]]
    np.testing.assert_allclose(pred[0], [[0.25 + 5.0 + 2.25, 5.0 + 4.5], [5.0 + 4.5, 5.0 + 9.0]])


def per_class_filter():
    """Class 0 and class 1 with different noises; every noise given per class."""
    return ConstantVelocityKalman(accel_std=np.array([1.0, 3.0]), pos_std=np.array([1.0, 2.0]),
                                  vel_std=np.array([0.5, 1.0]), init_vel_std=np.array([0.0, 1.0]))


def test_kalman_per_class_noises_in_every_step():
    kf, labels = per_class_filter(), np.array([1, 0])
    state, cov = kf.initiate(np.zeros((2, 4)), labels)
    np.testing.assert_allclose(cov, [np.diag([4.0, 1.0 + 1.0]), np.diag([1.0, 0.25])])
    # Per-class process noise: accel variance 9 for the class-1 track, 1 for the class-0 one.
    _, pred = kf.predict(state, cov, labels, 2.0)
    q = np.array([[4.0, 4.0], [4.0, 4.0]])                   # dt^4/4, dt^3/2, dt^2 at dt = 2
    f = np.array([[1.0, 2.0], [0.0, 1.0]])
    np.testing.assert_allclose(pred[0], f @ cov[0] @ f.T + 9.0 * q)
    np.testing.assert_allclose(pred[1], f @ cov[1] @ f.T + 1.0 * q)
    # Update of the uncorrelated initial covariance: per-axis gains p / (p + r) and v / (v + r_v).
    measured = np.array([[1.0, -1.0, 2.0, -2.0]] * 2)
    new_state, new_cov = kf.update(state, cov, measured, labels)
    g = [(4.0 / 8.0, 2.0 / 3.0), (1.0 / 2.0, 0.25 / 0.5)]  # (position, velocity) gains per track
    for i, (gp, gv) in enumerate(g):
        np.testing.assert_allclose(new_state[i], [gp, -gp, 2 * gv, -2 * gv])
        np.testing.assert_allclose(new_cov[i], np.diag([cov[i, 0, 0] * (1 - gp), cov[i, 1, 1] * (1 - gv)]))


def test_kalman_update_of_a_correlated_covariance_by_hand():
    # P = [[2, 1], [1, 3]], R = diag(1, 1): S = [[3, 1], [1, 4]], det 11, K = P S^-1.
    kf = ConstantVelocityKalman(pos_std=1.0, vel_std=1.0)
    cov = np.array([[[2.0, 1.0], [1.0, 3.0]]])
    s = np.array([[3.0, 1.0], [1.0, 4.0]])
    k = cov[0] @ np.linalg.inv(s)
    innovation = np.array([[1.0, 0.5], [-2.0, 0.0]])          # rows (position, velocity), cols (x, y)
    new_state, new_cov = kf.update(np.zeros((1, 4)), cov, innovation.reshape(1, 4), np.zeros(1, np.int64))
    np.testing.assert_allclose(new_state[0], (k @ innovation).reshape(4))
    np.testing.assert_allclose(new_cov[0], (np.eye(2) - k) @ cov[0])


def test_life_cycle_default_keeps_a_track_for_two_misses():
    life = LifeCycle()
    tracks = life.birth(np.array([3]), np.zeros((1, 4)), np.zeros((1, 2, 2)), np.array([0.7]))
    assert tracks.misses.tolist() == [0] and tracks.hits.tolist() == [1] and tracks.score_sum.tolist() == [0.7]
    assert tracks.labels.dtype == tracks.misses.dtype == tracks.hits.dtype == tracks.ids.dtype == np.int64
    for expected_misses in (1, 2):
        tracks = life.step(tracks, np.array([False]))
        assert tracks.misses.tolist() == [expected_misses]
    assert len(life.step(tracks, np.array([False]))) == 0


def test_life_cycle_zero_misses_and_matched_tracks_reset():
    life = LifeCycle(max_misses=0)                          # allowed: a track dies at its first miss
    tracks = life.birth(np.array([0, 0]), np.zeros((2, 4)), np.zeros((2, 2, 2)), np.ones(2))
    tracks.misses = np.array([0, 0])
    kept = life.step(tracks, np.array([True, False]))
    assert kept.ids.tolist() == [0] and kept.misses.tolist() == [0] and kept.hits.tolist() == [2]
    with pytest.raises(ValueError, match="'max_misses' must be an integer >= 0, got -1"):
        LifeCycle(max_misses=-1)


def test_tracks_select_and_extend_keep_every_field_in_step():
    a = Tracks(ids=np.array([1, 2]), labels=np.array([0, 4]), state=np.arange(8.0).reshape(2, 4),
               cov=np.arange(8.0).reshape(2, 2, 2), misses=np.array([0, 1]), hits=np.array([5, 6]),
               score_sum=np.array([0.5, 2.5]))
    b = a.select(np.array([False, True]))
    assert (b.ids.tolist(), b.labels.tolist(), b.misses.tolist(), b.hits.tolist(), b.score_sum.tolist()) == \
        ([2], [4], [1], [6], [2.5])
    np.testing.assert_array_equal(b.state, [[4.0, 5.0, 6.0, 7.0]])
    np.testing.assert_array_equal(b.cov, [[[4.0, 5.0], [6.0, 7.0]]])
    both = b.extend(a)
    assert both.ids.tolist() == [2, 1, 2] and both.hits.tolist() == [6, 5, 6] and both.state.shape == (3, 4)
    empty = Tracks()
    assert len(empty) == 0 and empty.state.shape == (0, 4) and empty.cov.shape == (0, 2, 2)


def test_track_ids_are_never_reused():
    life = LifeCycle()
    assert life.new_ids(2).tolist() == [0, 1]
    assert life.birth(np.array([0, 0]), np.zeros((2, 4)), np.zeros((2, 2, 2)), np.ones(2)).ids.tolist() == [2, 3]
    assert life.new_ids(0).tolist() == [] and life.new_ids(1).tolist() == [4]
