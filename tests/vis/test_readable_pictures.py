"""Pictures that read on their own: legends, metre axes and scale bar, tracks with identities and ID switches."""
from __future__ import annotations

import numpy as np
import pytest

from dort_plugin.vis.bev import AXIS_MARGINS, BEVCanvas, add_bev_axes, draw_bev, draw_scale_bar
from dort_plugin.vis.colors import ID_SWITCH_COLOR, PANEL_COLOR, TEXT_COLOR, faded, track_color
from dort_plugin.vis.legend import LegendEntry, legend_strip, with_legend
from dort_plugin.vis.tracks_bev import SceneFrame, draw_tracks_bev, find_id_switches, match_tracks_to_gt


def near(img, color, tol=40) -> np.ndarray:
    return np.abs(img.astype(int) - color).sum(-1) < tol


def box(x, y, l=1.0, w=1.0, vx=0.0, vy=0.0):
    return np.array([[x, y, 0.0, l, w, 1.5, 0.0, vx, vy]])


def test_legend_shows_each_entry_and_wraps_when_narrow():
    entries = [LegendEntry("ground truth", (60, 200, 60)), LegendEntry("DORT", (40, 140, 255)),
               LegendEntry("ego", (255, 255, 255), "triangle")]
    wide = legend_strip(800, entries, note="score >= 0.30")
    assert wide.shape[1] == 800 and near(wide, (60, 200, 60)).any() and near(wide, (40, 140, 255)).any()
    narrow = legend_strip(160, entries)
    assert narrow.shape[0] > wide.shape[0]           # three entries do not fit in one row of 160 px
    img = np.zeros((50, 800, 3), np.uint8)
    out = with_legend(img, entries)
    assert out.shape == (50 + wide.shape[0], 800, 3) and (out[:50] == 0).all()
    with pytest.raises(ValueError, match="marker 'star'"):
        LegendEntry("x", (0, 0, 0), "star")


def test_bev_axes_ticks_land_on_grid_metres():
    canvas = BEVCanvas((0, 40, -20, 20), 10.0)                   # 400 x 400 map
    out = add_bev_axes(np.zeros((400, 400, 3), np.uint8), canvas, grid=10.0)
    m = AXIS_MARGINS
    assert out.shape == (m["top"] + 400 + m["bottom"], m["left"] + 400 + m["right"], 3)
    below = out[m["top"] + 401:m["top"] + 404]                   # the tick marks under the map
    ticks = np.flatnonzero(near(below, TEXT_COLOR).any(axis=0)) - m["left"]
    assert {0, 100, 200, 300, 400} <= set(ticks.tolist())        # x = 0, 10, 20, 30, 40 m
    left = out[:, m["left"] - 5:m["left"] - 1]
    rows = np.flatnonzero(near(left, TEXT_COLOR).any(axis=1)) - m["top"]
    assert {0, 100, 200, 300} <= set(rows.tolist())             # y = 20, 10, 0, -10 m


def test_scale_bar_has_the_length_it_states():
    canvas = BEVCanvas((0, 40, 0, 40), 10.0)
    img = np.zeros((400, 400, 3), np.uint8)
    draw_scale_bar(img, canvas)                                   # 5 m is the first >= 40 px: 50 px
    row = near(img[400 - 10], TEXT_COLOR)
    assert row[8:59].all() and not row[60:].any()


def test_draw_bev_axes_keeps_the_map_inside_the_margins():
    plain = draw_bev(box(10.0, 5.0), labels=[3], extent=(0, 20, 0, 20), px_per_m=10)
    framed = draw_bev(box(10.0, 5.0), labels=[3], extent=(0, 20, 0, 20), px_per_m=10, axes=True)
    m = AXIS_MARGINS
    np.testing.assert_array_equal(framed[m["top"]:m["top"] + 200, m["left"]:m["left"] + 200], plain)
    assert (framed[0, 0] == PANEL_COLOR).all()


def scene_with_a_switch():
    """One GT object driving +x at 1 m per frame, tracked as id 1, then (from frame 2) as id 2;
    a second object far away keeps id 5 (no switch); frame 1 misses the first object."""
    frames = []
    for t in range(4):
        gt = np.concatenate([box(float(t), 0.0, vx=2.0), box(20.0, 10.0)])
        tracks = [(1 if t < 2 else 2, box(t + 0.3, 0.2, vx=2.0)), (5, box(20.2, 10.0))]
        if t == 1:
            tracks = tracks[1:]
        frames.append(SceneFrame(np.concatenate([b for _, b in tracks]), [k for k, _ in tracks], gt, [0, 1],
                                 ego_pose=(-5.0 + t, -5.0, 0.0)))
    return frames


def test_id_switch_where_a_gt_object_changes_track():
    frames = scene_with_a_switch()
    assert match_tracks_to_gt(frames[0]) == {0: 1, 1: 5}
    far = SceneFrame(box(5.0, 0.0), [9], box(0.0, 0.0), [0])
    assert match_tracks_to_gt(far) == {}                         # 5 m apart: beyond the 2 m gate
    switches = find_id_switches(frames)
    assert len(switches) == 1
    s = switches[0]
    assert (s.frame, s.gt_id, s.old_track, s.new_track) == (2, 0, 1, 2) and s.xy == (2.0, 0.0)


def test_tracks_picture_colours_identities_fades_trails_and_marks_switches():
    frames = scene_with_a_switch()
    img = draw_tracks_bev(frames, score_thr=0.3, max_side=600)
    for track_id in (1, 2, 5):
        assert near(img, track_color(track_id), 30).sum() > 10, track_id
    # Positions fade with age: track 2's dot of frame 2 (of 0..3) at 0.2 + 0.8 * 2/3 of its colour,
    # track 1, last seen at frame 0, at 0.2.
    assert near(img, faded(track_color(2), 0.2 + 0.8 * 2 / 3), 12).any()
    assert near(img, faded(track_color(1), 0.2), 12).any()
    assert near(img, ID_SWITCH_COLOR, 10).sum() > 20               # the mark (and the legend's)
    with pytest.raises(ValueError, match="no frames"):
        draw_tracks_bev([])
    with pytest.raises(ValueError, match="2 boxes but 1 track ids"):
        SceneFrame(np.zeros((2, 9)), [1])
