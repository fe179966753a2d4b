"""The second (low-score) association stage, Mahalanobis gating and the config checks."""
import numpy as np
import pytest
from tracking_scenes import CAR, PEDESTRIAN, make_frames, run

from dort_plugin.tracking import Tracker
from dort_plugin.tracking.association import greedy_match, mahalanobis_matrix

TIMES = np.arange(10) * 0.5


def test_low_score_stage_keeps_an_id_the_one_stage_tracker_loses():
    # A car whose detections score 0.3 for frames 3..6 (four frames, e.g. half occluded): below
    # the start threshold 0.5. One stage drops them, the track dies after 3 misses and the car
    # comes back with a new id; the second stage lets them extend the track.
    objects = [(CAR, (0.0, 10.0), (6.0, 0.5)), (CAR, (5.0, -12.0), (-4.0, 0.0))]
    frames, owners = make_frames(objects, TIMES, noise=0.05)
    for f in range(3, 7):
        frames[f] = {**frames[f], "scores": np.array([0.3, 0.9])}
    settings = dict(score_threshold=0.5, max_misses=3, track_score_hits=0.0)
    one_stage = run(Tracker(low_score_threshold=0.5, **settings), frames, owners)
    assert len(set(one_stage[0])) == 2 and len(one_stage[0]) == len(TIMES) - 4
    two_stage = run(Tracker(low_score_threshold=0.1, **settings), frames, owners)
    assert len(set(two_stage[0])) == 1 and len(two_stage[0]) == len(TIMES)
    assert set(two_stage[0]).isdisjoint(two_stage[1])


def test_low_score_detections_never_start_tracks():
    frames, _ = make_frames([(CAR, (0.0, 10.0), (6.0, 0.0))], TIMES[:3])
    tracker = Tracker(score_threshold=0.5, low_score_threshold=0.1)
    for frame in frames:
        assert len(tracker.update({**frame, "scores": np.array([0.3])})["track_ids"]) == 0
    assert len(tracker.tracks) == 0


def test_mahalanobis_matrix_by_hand():
    # Detection 0 is 3 m from track 0 with variances 4 + 1: d^2 = 9 / 5 = 1.8 <= 4, accepted.
    # Detection 1 is 1 m from track 1 with variances 0.01 + 0.01: d^2 = 1 / 0.02 = 50, refused;
    # a 1 m pedestrian distance gate (CenterPoint's) would accept it and refuse the first.
    det_xy, track_xy = np.array([[3.0, 0.0], [10.0, 1.0]]), np.array([[0.0, 0.0], [10.0, 0.0]])
    d2 = mahalanobis_matrix(det_xy, np.array([4.0, 0.01]), np.array([1, 1]), track_xy,
                            np.array([1.0, 0.01]), np.array([1, 1]), gate=4.0)
    assert d2[0, 0] == pytest.approx(1.8)
    assert np.isinf(d2[1, 1]) and np.isinf(d2[0, 1]) and np.isinf(d2[1, 0])
    other_class = mahalanobis_matrix(det_xy[:1], np.array([4.0]), np.array([2]), track_xy[:1],
                                     np.array([1.0]), np.array([1]), gate=4.0)
    assert np.isinf(other_class).all()


def _pedestrian_frames(offset, sigma):
    """A standing pedestrian seen twice; the second detection ``offset`` m away with ``sigma``."""
    frames, _ = make_frames([(PEDESTRIAN, (10.0, 5.0), (0.0, 0.0))], TIMES[:2])
    second = {**frames[1], "boxes": frames[1]["boxes"].copy(), "sigmas": np.array([sigma])}
    second["boxes"][0, 1] += offset
    return [{**frames[0], "sigmas": np.array([0.1])}, second]


def test_mahalanobis_gate_uses_the_predicted_uncertainty():
    # Motion noise small, so the track's own variance is small and the detections' sigma decides.
    settings = dict(mahalanobis_gate=4.0, motion=dict(type="ConstantVelocityKalman", accel_std=0.1,
                                                      vel_std=0.1, init_vel_std=0.1))
    # Distant (2.5 m, beyond a 1 m pedestrian gate) but uncertain (sigma 2 m): the same track.
    tracker = Tracker(**settings)
    ids = [tracker.update(f)["track_ids"].tolist() for f in _pedestrian_frames(2.5, 2.0)]
    assert ids[0] == ids[1]
    # Near (0.8 m, inside a 1 m pedestrian gate) but confident (sigma 0.1 m): a new track.
    tracker = Tracker(**settings)
    ids = [tracker.update(f)["track_ids"].tolist() for f in _pedestrian_frames(0.8, 0.1)]
    assert ids[0] != ids[1]
    # CenterPoint's distance gate decides the other way round in both cases.
    for offset, same in ((2.5, False), (0.8, True)):
        tracker = Tracker(association="distance")
        ids = [tracker.update(f)["track_ids"].tolist() for f in _pedestrian_frames(offset, 1.0)]
        assert (ids[0] == ids[1]) == same


@pytest.mark.parametrize("size", [8, 40])  # few pairs and many
def test_greedy_match_equals_the_pair_loop(size):
    rng = np.random.default_rng(size)
    for trial in range(50):
        d, t = rng.integers(0, size, 2)
        cost = np.round(rng.uniform(0, 3, (d, t)), 1)  # rounded: many ties
        cost[rng.random((d, t)) < 0.4] = np.inf
        scores = np.round(rng.uniform(0, 1, d), 1)
        priority = rng.integers(0, 2, d)
        # The reference loop: pairs by (stage, cost, -score, track), each taken if both free.
        pairs = [(priority[i], cost[i, j], -scores[i], j, i) for i in range(d) for j in range(t)
                 if np.isfinite(cost[i, j])]
        used_d, used_t, expected = set(), set(), []
        for _, _, _, j, i in sorted(pairs, key=lambda p: (p[0], p[1], p[2], p[3], p[4])):
            if i not in used_d and j not in used_t:
                used_d.add(i), used_t.add(j), expected.append((i, j))
        got = greedy_match(cost, scores, priority)
        assert list(map(tuple, got.tolist())) == expected, trial  # the loop's pairs, in its order


@pytest.mark.parametrize("settings, key", [
    (dict(score_threshold=-0.1), "score_threshold"),
    (dict(score_threshold={"car": 1.5, "truck": 0.3, "bus": 0.3, "trailer": 0.3,
                           "pedestrian": 0.3, "motorcycle": 0.3, "bicycle": 0.3}),
     "score_threshold"),
    (dict(low_score_threshold=-0.2), "low_score_threshold"),
    (dict(score_threshold=0.2, low_score_threshold=0.3), "low_score_threshold"),
    (dict(distance_gates=-1.0), "distance_gates"),
    (dict(distance_gates={"car": 0.0, "truck": 4.0, "bus": 4.0, "trailer": 4.0,
                          "pedestrian": 1.0, "motorcycle": 4.0, "bicycle": 4.0}),
     "distance_gates"),
    (dict(mahalanobis_gate=0.0), "mahalanobis_gate"),
    (dict(mahalanobis_gate=float("nan")), "mahalanobis_gate"),
    (dict(nms_iou_threshold=-0.1), "nms_iou_threshold"),
    (dict(nms_iou_threshold=1.5), "nms_iou_threshold"),
    (dict(max_misses=-1), "max_misses"),
    (dict(max_misses=1.5), "max_misses"),
    (dict(track_score_hits=-1.0), "track_score_hits"),
    (dict(association="iou"), "association"),
    (dict(motion=dict(type="ConstantVelocityKalman", accel_std=-1.0)), "motion.accel_std"),
    (dict(motion=dict(type="ConstantVelocityKalman", pos_std=0.0)), "motion.pos_std"),
])
def test_nonsense_settings_are_refused_naming_the_key(settings, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        Tracker(**settings)


def test_bad_sigmas_name_the_sample():
    frames = _pedestrian_frames(0.0, 1.0)
    with pytest.raises(ValueError, match="scene-a-0.*sigmas"):
        Tracker().update({**frames[0], "sigmas": np.array([-1.0])})


def test_nan_sigmas_fall_back_to_the_range_model():
    # Boxes a detector did not refine carry NaN: they get pos_std + pos_rel_std * range.
    frames = _pedestrian_frames(1.5, 1.0)
    plain = [{k: v for k, v in f.items() if k != "sigmas"} for f in frames]
    nan = [{**f, "sigmas": np.full((1, 9), np.nan)} for f in plain]
    tracker_a, tracker_b = Tracker(), Tracker()
    for a, b in zip(plain, nan):
        out_a, out_b = tracker_a.update(a), tracker_b.update(b)
        np.testing.assert_array_equal(out_a["track_ids"], out_b["track_ids"])
    np.testing.assert_allclose(tracker_a.tracks.cov, tracker_b.tracks.cov)
    var = Tracker().motion.position_var(np.array([[30.0, 40.0, 0, 0]]), np.array([PEDESTRIAN]))
    assert var[0] == pytest.approx((0.8 + 0.02 * 50.0) ** 2)
