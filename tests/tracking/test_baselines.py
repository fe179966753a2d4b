"""The reference trackers of benchmarks/bench_tracking.py."""
import numpy as np
import pytest
from tracking_scenes import CAR, PEDESTRIAN, make_frames, run

from dort_plugin.tracking.baselines import CenterPointTracker, SimpleTrackTracker, bev_giou_aligned

TIMES = np.arange(10) * 0.5


def test_bev_giou_by_hand():
    box = lambda x, y, l, w, yaw=0.0: [x, y, 0.0, l, w, 1.0, yaw, 0.0, 0.0]  # noqa: E731
    a = np.array([box(0, 0, 1, 1), box(0, 0, 2, 2), box(0, 0, 1, 1)])
    b = np.array([box(2, 0, 1, 1), box(0.5, 0, 2, 2), box(0, 0, 1, 1, np.pi / 2)])
    # 1 m apart: IoU 0, enclosing 3 x 1, union 2 -> -1/3. Shifted by 0.5 m: intersection 3,
    # union 5 = enclosing 2.5 x 2 -> 3/5. A square turned by 90 degrees: the same box -> 1.
    np.testing.assert_allclose(bev_giou_aligned(a, b), [-1 / 3, 3 / 5, 1.0], atol=1e-9)


@pytest.mark.parametrize("make", [CenterPointTracker, SimpleTrackTracker])
def test_baselines_keep_ids_of_separate_objects(make):
    objects = [(CAR, (0.0, 10.0), (6.0, 0.5)), (CAR, (5.0, -12.0), (-4.0, 0.0)),
               (PEDESTRIAN, (12.0, 3.0), (1.0, 0.0))]
    frames, owners = make_frames(objects, TIMES, noise=0.05)
    ids = run(make(), frames, owners)
    assert all(len(set(v)) == 1 and len(v) == len(TIMES) for v in ids.values())
    assert len({v[0] for v in ids.values()}) == 3


def test_centerpoint_max_age_and_gate():
    # Hidden 2 frames: kept (max_age 3); hidden 3 frames: a new id.
    objects = [(CAR, (0.0, 10.0), (6.0, 0.0))]
    for hidden, n_ids in (((4, 5), 1), ((4, 5, 6), 2)):
        frames, owners = make_frames(objects, TIMES, visible=lambda f, i: f not in hidden)
        assert len(set(run(CenterPointTracker(), frames, owners)[0])) == n_ids
    # A pedestrian 1.5 m off its back-warped position is beyond its 1 m gate.
    frames, owners = make_frames([(PEDESTRIAN, (12.0, 3.0), (0.0, 0.0))], TIMES[:2])
    frames[1] = {**frames[1], "boxes": frames[1]["boxes"] + [[0, 1.5, 0, 0, 0, 0, 0, 0, 0]]}
    assert len(set(run(CenterPointTracker(), frames, owners)[0])) == 2
