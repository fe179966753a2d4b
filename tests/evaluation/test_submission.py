"""The one conversion to the nuScenes submission format, and reading result files back."""
import json
import math

import numpy as np
import pytest
import torch

from dort_plugin.datasets.classes import CLASSES
from dort_plugin.evaluation.submission import (
    SubmissionError,
    attribute_names,
    load_submission,
    prediction_to_records,
    predictions_to_submission,
    predictions_to_table,
    submission_to_table,
    table_to_reference_boxes,
    write_submission,
)


def ego_pose(yaw, tx, ty, tz=0.0):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0, tx], [s, c, 0, ty], [0, 0, 1, tz], [0, 0, 0, 1.0]])


def info(token, yaw=0.0, tx=0.0, ty=0.0):
    return {"token": token, "ego2global": ego_pose(yaw, tx, ty)}


def test_record_is_hand_computed_global_box():
    # Ego at (100, 200) facing +y (yaw 90 deg): ego +x is global +y, ego +y is global -x.
    pred = {"sample_token": "a", "boxes": torch.tensor([[10.0, 2.0, 1.0, 4.0, 2.0, 1.5, 0.0, 3.0, 0.0]]),
            "scores": torch.tensor([0.9]), "labels": torch.tensor([CLASSES.index("car")])}
    (rec,) = prediction_to_records(pred, ego_pose(math.pi / 2, 100.0, 200.0))
    assert rec["translation"] == pytest.approx([100 - 2.0, 200 + 10.0, 1.0])
    assert rec["size"] == pytest.approx([2.0, 4.0, 1.5])                 # [w, l, h]
    assert rec["rotation"] == pytest.approx([math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)])
    assert rec["velocity"] == pytest.approx([0.0, 3.0])                  # global axes
    assert rec["detection_name"] == "car" and rec["detection_score"] == pytest.approx(0.9)
    assert rec["attribute_name"] == "vehicle.parked"                     # the class default


def test_speed_attributes_follow_mmdet3d():
    names = ["car", "car", "bicycle", "pedestrian", "pedestrian", "bus", "barrier"]
    vel = np.array([[1.0, 0], [0.1, 0], [0, 0.5], [0.3, 0], [0, 0], [0, 0], [2, 0]])
    assert attribute_names(names, vel, "speed") == [
        "vehicle.moving", "vehicle.parked", "cycle.with_rider", "pedestrian.moving",
        "pedestrian.standing", "vehicle.stopped", ""]


def test_at_most_500_boxes_highest_scores_kept():
    n = 600
    boxes = np.tile([1.0, 1, 0, 4, 2, 1.5, 0, 0, 0], (n, 1))
    pred = {"sample_token": "a", "boxes": boxes, "scores": np.arange(n) / n, "labels": np.zeros(n, int)}
    recs = prediction_to_records(pred, np.eye(4))
    assert len(recs) == 500
    assert recs[0]["detection_score"] == pytest.approx((n - 1) / n)
    assert min(r["detection_score"] for r in recs) == pytest.approx(100 / n)


def test_tracking_records_drop_non_tracking_classes():
    labels = [CLASSES.index(c) for c in ("car", "barrier", "pedestrian")]
    pred = {"sample_token": "a", "boxes": np.tile([1.0, 1, 0, 4, 2, 1.5, 0, 0, 0], (3, 1)),
            "scores": [0.5, 0.9, 0.7], "labels": labels, "track_ids": [7, 8, 9]}
    recs = prediction_to_records(pred, np.eye(4), tracking=True)
    assert [(r["tracking_name"], r["tracking_id"]) for r in recs] == [("pedestrian", "9"), ("car", "7")]


def test_tracking_drops_untracked_boxes_detection_keeps_them():
    # TrackerHook marks the boxes it did not use (NMS, score threshold) with track id -1.
    car = CLASSES.index("car")
    pred = {"sample_token": "a", "boxes": np.tile([1.0, 1, 0, 4, 2, 1.5, 0, 0, 0], (4, 1)),
            "scores": [0.9, 0.8, 0.7, 0.6], "labels": [car] * 4,
            "track_ids": torch.tensor([-1, 5, -1, 2])}
    recs = prediction_to_records(pred, np.eye(4), tracking=True)
    assert [(r["tracking_id"], r["tracking_score"]) for r in recs] == [("5", pytest.approx(0.8)),
                                                                      ("2", pytest.approx(0.6))]
    table = predictions_to_table([pred], [info("a")], tracking=True)
    assert sorted(table.track_names) == ["2", "5"] and len(table.score) == 2
    assert len(prediction_to_records(pred, np.eye(4))) == 4
    assert len(predictions_to_table([pred], [info("a")]).score) == 4


def test_reference_boxes_invert_the_submission_conversion():
    rng = np.random.default_rng(1)
    pose = ego_pose(2.5, 300.0, -40.0, 1.2)
    boxes = np.c_[rng.normal(0, 20, (6, 3)), rng.uniform(0.5, 5, (6, 3)), rng.uniform(-3.1, 3.1, (6, 1)),
                  rng.normal(0, 3, (6, 2))]
    pred = {"sample_token": "a", "boxes": boxes, "scores": np.linspace(0.9, 0.4, 6),
            "labels": np.zeros(6, int)}
    table = predictions_to_table([pred], [{"token": "a", "ego2global": pose}])
    back = table_to_reference_boxes(table, np.arange(6), pose)
    np.testing.assert_allclose(back[:, [0, 1, 2, 3, 4, 5, 7, 8]], boxes[:, [0, 1, 2, 3, 4, 5, 7, 8]], atol=1e-9)
    np.testing.assert_allclose(np.cos(back[:, 6] - boxes[:, 6]), 1.0, atol=1e-12)
    # By hand: ego at (300, -40) with yaw 2.5; a global box at the ego position is at the origin.
    table.translation[0] = [300.0, -40.0, 1.2]
    table.size[0], table.yaw[0], table.velocity[0] = [1.0, 3.0, 2.0], 2.5, [math.cos(2.5), math.sin(2.5)]
    np.testing.assert_allclose(table_to_reference_boxes(table, [0], pose)[0],
                               [0, 0, 0, 3.0, 1.0, 2.0, 0, 1.0, 0], atol=1e-9)


def test_file_round_trip_equals_in_memory_table(tmp_path):
    rng = np.random.default_rng(0)
    infos = [info("a", 0.3, 10, 20), info("b", -2.0, -5, 7)]
    preds = [{"sample_token": t, "boxes": np.c_[rng.normal(0, 10, (5, 3)), rng.uniform(1, 3, (5, 3)),
                                               rng.uniform(-3, 3, (5, 1)), rng.normal(0, 2, (5, 2))],
              "scores": rng.random(5), "labels": rng.integers(0, 10, 5), "track_ids": np.arange(5) + 10 * k}
             for k, t in enumerate(["a", "b"])]
    for tracking in (False, True):
        path = write_submission(tmp_path / f"r{tracking}.json", predictions_to_submission(preds, infos, tracking))
        table, meta = load_submission(path, ["a", "b"], tracking)
        direct = predictions_to_table(preds, infos, tracking)
        assert meta["use_camera"] is True
        for name in ("sample", "translation", "size", "velocity", "label", "score", "attribute"):
            np.testing.assert_allclose(getattr(table, name), getattr(direct, name), atol=1e-9)
        np.testing.assert_allclose(np.cos(table.yaw - direct.yaw), 1.0, atol=1e-12)
        if tracking:
            assert [table.track_names[i] for i in table.track] == [direct.track_names[i] for i in direct.track]


def record(**overrides):
    rec = {"sample_token": "a", "translation": [1.0, 2.0, 3.0], "size": [2.0, 4.0, 1.5],
           "rotation": [1.0, 0.0, 0.0, 0.0], "velocity": [0.0, 0.0], "detection_name": "car",
           "detection_score": 0.5, "attribute_name": "vehicle.parked"}
    rec.update(overrides)
    return rec


@pytest.mark.parametrize("results, message", [
    ({"zzz": [record(sample_token="zzz")]}, "unknown sample token 'zzz'"),
    ({"a": [record(translation=[1.0, float("nan"), 0.0])]}, "sample a box 0: field 'translation'"),
    ({"a": [record(), record(detection_score=float("nan"))]}, "sample a box 1: field 'detection_score'"),
    ({"a": [record(detection_name="lorry")]}, "sample a box 0: field 'detection_name' 'lorry'"),
    ({"a": [record(size=[1.0, 0.0, 1.0])]}, "sample a box 0: field 'size' must be positive"),
    ({"a": [record(attribute_name="flying")]}, "field 'attribute_name' 'flying'"),
    ({"a": [record(velocity=[1.0])]}, "field 'velocity' must be a list of 2"),
    ({"a": [record(rotation=[0.0, 0.0, 0.0, 0.0])]}, "sample a box 0: field 'rotation' is a zero"),
    ({"a": [record(detection_score="high")]}, "sample a box 0: field 'detection_score' must be a finite"),
    ({"a": [record()] * 501}, "sample a: 501 boxes, at most 500"),
])
def test_bad_records_name_sample_and_field(results, message):
    with pytest.raises(SubmissionError, match=message.replace("(", r"\(").replace("[", r"\[")):
        submission_to_table(results, ["a", "b"])


def test_malformed_files_are_reported(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(SubmissionError, match="bad.json: cannot read"):
        load_submission(bad, ["a"])
    bad.write_text(json.dumps({"meta": {}, "results": []}))
    with pytest.raises(SubmissionError, match="field 'results'"):
        load_submission(bad, ["a"])


def test_bad_predictions_name_sample_and_field():
    good = {"sample_token": "a", "boxes": np.ones((1, 9)), "scores": [0.5], "labels": [0]}
    with pytest.raises(SubmissionError, match="unknown sample token 'x'"):
        predictions_to_table([{**good, "sample_token": "x"}], [info("a")])
    with pytest.raises(SubmissionError, match="sample a: field 'boxes' of box 0 is not finite"):
        predictions_to_table([{**good, "boxes": np.full((1, 9), np.nan)}], [info("a")])
    with pytest.raises(SubmissionError, match="sample a: field 'labels'"):
        predictions_to_table([{**good, "labels": [10]}], [info("a")])
    with pytest.raises(SubmissionError, match="sample a: tracking needs the field 'track_ids'"):
        predictions_to_table([good], [info("a")], tracking=True)
    with pytest.raises(SubmissionError, match="sample a: field 'track_ids' repeats"):
        predictions_to_table([{**good, "boxes": np.ones((2, 9)), "scores": [0.1, 0.2], "labels": [0, 0],
                               "track_ids": [3, 3]}], [info("a")], tracking=True)
