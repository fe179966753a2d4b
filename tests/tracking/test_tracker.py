import numpy as np
import pytest
from tracking_scenes import BARRIER, CAR, PEDESTRIAN, make_frames, run

from dort_plugin.registry import TASK_UTILS
from dort_plugin.tracking import Tracker

TIMES = np.arange(14) * 0.5  # 2 Hz keyframes


def assert_one_id_each(ids, objects):
    """Every object kept a single track id, and no two objects share one."""
    assert sorted(ids) == list(range(len(objects)))
    firsts = []
    for obj, track_ids in ids.items():
        assert len(set(track_ids)) == 1, f"object {obj} changed id: {track_ids}"
        firsts.append(track_ids[0])
    assert len(set(firsts)) == len(objects)


def test_crossing_trajectories_keep_ids():
    # Two cars on perpendicular roads pass the same point 0.25 s apart (at the frame where they
    # overlap, NMS removes the weaker one), two pedestrians pass each other 0.6 m apart head-on,
    # while the ego drives and turns.
    objects = [(CAR, (10.0, -30.0), (0.0, 8.0)), (CAR, (-22.0, 0.0), (8.0, 0.0)),
               (PEDESTRIAN, (20.0, 5.0), (1.5, 0.0)), (PEDESTRIAN, (29.0, 5.6), (-1.5, 0.0))]
    frames, owners = make_frames(objects, TIMES, noise=0.05)
    assert_one_id_each(run(Tracker(), frames, owners), objects)


def test_velocity_compensation_is_needed():
    # The same scene without velocity compensation: pedestrians walking 0.75 m per frame under
    # a 1 m gate, passing each other within it; a huge gate mis-assigns without compensation.
    objects = [(PEDESTRIAN, (20.0, 5.0), (1.5, 0.0)), (PEDESTRIAN, (29.0, 5.6), (-1.5, 0.0))]
    frames, owners = make_frames(objects, TIMES, noise=0.0)
    for frame in frames:
        frame["boxes"] = frame["boxes"].copy()
        frame["boxes"][:, 7:9] = 0.0  # a detector without velocities
    ids = run(Tracker(association="distance", distance_gates=10.0), frames, owners)
    assert any(len(set(v)) > 1 for v in ids.values())
    frames, owners = make_frames(objects, TIMES, noise=0.0)
    assert_one_id_each(run(Tracker(association="distance", distance_gates=10.0), frames, owners),
                       objects)


def test_occluded_trajectory_keeps_id_within_age_limit():
    objects = [(CAR, (0.0, 10.0), (7.0, 1.0)), (CAR, (5.0, -8.0), (-3.0, 0.0))]
    # Object 0 hidden for 2 consecutive frames (the allowed maximum).
    frames, owners = make_frames(objects, TIMES, visible=lambda f, i: not (i == 0 and f in (5, 6)),
                                 noise=0.05)
    ids = run(Tracker(max_misses=2), frames, owners)
    assert_one_id_each(ids, objects)
    assert len(ids[0]) == len(TIMES) - 2
    # Hidden for 3 frames: the track dies and the object comes back with a new id.
    frames, owners = make_frames(objects, TIMES,
                                 visible=lambda f, i: not (i == 0 and f in (5, 6, 7)))
    ids = run(Tracker(max_misses=2), frames, owners)
    assert len(set(ids[0])) == 2 and len(set(ids[1])) == 1


def test_any_detection_order_gives_the_same_tracks():
    rng = np.random.default_rng(3)
    objects = [(CAR, tuple(rng.uniform(-30, 30, 2)), tuple(rng.normal(0, 4, 2))) for _ in range(12)]
    objects += [(PEDESTRIAN, tuple(rng.uniform(-20, 20, 2)), tuple(rng.normal(0, 1, 2)))
                for _ in range(8)]
    frames, owners = make_frames(objects, TIMES, noise=0.2, seed=1)
    reference = run(Tracker(), frames, owners)
    for trial in range(3):
        shuffled, shuffled_owners = [], []
        for frame, owner in zip(frames, owners):
            perm = rng.permutation(len(owner))
            shuffled.append({**frame, **{k: frame[k][perm] for k in ("boxes", "scores", "labels")}})
            shuffled_owners.append(owner[perm])
        assert run(Tracker(), shuffled, shuffled_owners) == reference


def test_empty_frames_keep_tracks_alive_within_age_limit():
    objects = [(CAR, (0.0, 10.0), (5.0, 0.0)), (PEDESTRIAN, (8.0, -3.0), (0.0, 1.0))]
    frames, owners = make_frames(objects, TIMES[:8])
    tracker = Tracker(max_misses=2)
    first = tracker.update(frames[0])
    for f in (1, 2):  # two frames with no detections, one with only an untracked class
        empty = {**frames[f], "boxes": np.zeros((0, 9)), "scores": np.zeros(0),
                 "labels": np.zeros(0, np.int64)}
        out = tracker.update(empty if f == 1 else {**frames[f], "labels": np.full(2, BARRIER)})
        assert len(out["track_ids"]) == 0
        assert len(tracker.tracks) == 2
    back = tracker.update(frames[3])
    assert sorted(back["track_ids"]) == sorted(first["track_ids"])
    # Three empty frames in a row end every track.
    for f in (4, 5, 6):
        tracker.update({**frames[f], "boxes": np.zeros((0, 9)), "scores": np.zeros(0),
                        "labels": np.zeros(0, np.int64)})
    assert len(tracker.tracks) == 0
    assert set(tracker.update(frames[7])["track_ids"]).isdisjoint(first["track_ids"])


def test_first_frame_of_empty_scene():
    frames, _ = make_frames([(CAR, (0.0, 0.0), (1.0, 0.0))], TIMES[:1])
    out = Tracker().update({**frames[0], "boxes": np.zeros((0, 9)), "scores": np.zeros(0),
                            "labels": np.zeros(0, np.int64)})
    assert out["boxes"].shape == (0, 9) and out["track_ids"].shape == (0,)


def test_backwards_timestamp_raises_naming_the_sample():
    frames, _ = make_frames([(CAR, (0.0, 0.0), (1.0, 0.0))], TIMES[:3])
    tracker = Tracker()
    tracker.update(frames[0])
    tracker.update(frames[2])
    with pytest.raises(ValueError, match="scene-a-1"):
        tracker.update(frames[1])


def test_scene_change_resets_tracks():
    objects = [(CAR, (0.0, 10.0), (5.0, 0.0))]
    frames_a, _ = make_frames(objects, TIMES[:3], scene="scene-a")
    frames_b, _ = make_frames(objects, TIMES[:3], scene="scene-b")  # same place, earlier time
    tracker = Tracker()
    ids_a = [tracker.update(f)["track_ids"][0] for f in frames_a]
    ids_b = [tracker.update(f)["track_ids"][0] for f in frames_b]
    assert len(set(ids_a)) == 1 and len(set(ids_b)) == 1 and ids_a[0] != ids_b[0]


def test_output_fields_and_filters():
    objects = [(CAR, (0.0, 10.0), (5.0, 0.0)), (CAR, (0.3, 10.1), (5.0, 0.0)),
               (PEDESTRIAN, (0.0, 10.0), (0.0, 0.0)), (BARRIER, (5.0, 5.0), (0.0, 0.0)),
               (CAR, (20.0, 0.0), (0.0, 0.0))]
    frames, _ = make_frames(objects, TIMES[:1])
    frame = {**frames[0], "scores": np.array([0.9, 0.8, 0.7, 0.95, 0.2])}
    # Car 1 overlaps car 0 (suppressed), the pedestrian inside car 0 is another class (kept),
    # the barrier is not tracked, the last car scores below the start threshold (a low-score
    # detection only extends tracks, and there are none yet).
    tracker = Tracker(score_threshold=0.25, track_score_hits=1.0)
    out = tracker.update(frame)
    assert out["det_indices"].tolist() == [0, 2]
    np.testing.assert_array_equal(out["boxes"], frame["boxes"][[0, 2]])
    # A track's score: the sum of its detection scores over (hits + track_score_hits).
    np.testing.assert_allclose(out["scores"], [0.9 / 2, 0.7 / 2])
    later = tracker.update({**make_frames(objects, TIMES[1:2])[0][0],
                            "scores": np.array([0.5, 0.4, 0.3, 0.95, 0.2])})
    assert later["det_indices"].tolist() == [0, 2]
    np.testing.assert_allclose(later["scores"], [(0.9 + 0.5) / 3, (0.7 + 0.3) / 3])
    assert out["labels"].tolist() == [CAR, PEDESTRIAN] and out["track_ids"].dtype == np.int64


def test_per_class_config_and_registry():
    tracker = TASK_UTILS.build(dict(type="Tracker", score_threshold={"car": 0.5, "bicycle": 0.1,
                                    "bus": 0.3, "motorcycle": 0.3, "pedestrian": 0.3,
                                    "trailer": 0.3, "truck": 0.3},
                                    motion=dict(type="ConstantVelocityKalman", accel_std={
                                        c: 2.0 for c in Tracker().tracked_classes})))
    frames, _ = make_frames([(CAR, (0.0, 10.0), (5.0, 0.0)), (PEDESTRIAN, (5.0, 0.0), (0, 0))],
                            TIMES[:1])
    out = tracker.update({**frames[0], "scores": np.array([0.4, 0.4])})
    assert out["labels"].tolist() == [PEDESTRIAN]
    with pytest.raises(KeyError, match="score_threshold"):
        Tracker(score_threshold={"car": 0.5})
    with pytest.raises(KeyError, match="unknown classes"):
        Tracker(distance_gates={"tank": 3.0})


def test_bad_frame_errors_name_the_sample():
    frames, _ = make_frames([(CAR, (0.0, 10.0), (5.0, 0.0))], TIMES[:1])
    with pytest.raises(KeyError, match="scene-a-0"):
        Tracker().update({k: v for k, v in frames[0].items() if k != "ego2global"})
    with pytest.raises(ValueError, match="scene-a-0"):
        Tracker().update({**frames[0], "scores": np.zeros(3)})
