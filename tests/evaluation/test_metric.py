"""NuScenesMetric on in-memory predictions against ground truth from info dicts."""
import math

import numpy as np
import pytest

from dort_plugin.datasets.classes import CLASSES, DEFAULT_ATTRIBUTE, TRACKING_CLASSES
from dort_plugin.evaluation.gt import SampleIndex, gt_table
from dort_plugin.evaluation.table import filter_boxes
from dort_plugin.registry import METRICS
from dort_plugin.structures.boxes import transform_boxes
from dort_plugin.structures.transforms import invert_transform


def make_infos(n_scenes=2, frames=5, seed=0):
    """Scenes with one moving object of every class; ego poses turn and move."""
    rng = np.random.default_rng(seed)
    infos = []
    for s in range(n_scenes):
        start = rng.uniform(-20, 20, (len(CLASSES), 2))
        vel = rng.normal(0, 1.5, (len(CLASSES), 2))
        size, heading = rng.uniform(1, 4, (len(CLASSES), 3)), rng.uniform(-3, 3, len(CLASSES))
        for f in range(frames):
            yaw = 0.3 * s + 0.1 * f
            c, si = math.cos(yaw), math.sin(yaw)
            ego2global = np.array([[c, -si, 0, 300 + 5 * f], [si, c, 0, -100.0 * s], [0, 0, 1, 0], [0, 0, 0, 1]])
            # Straight-line motion in the global frame, seen from the sample's reference frame.
            world = np.c_[start + vel * 0.5 * f + ego2global[:2, 3], np.ones(len(CLASSES)), size, heading, vel]
            boxes = transform_boxes(world, invert_transform(ego2global))
            infos.append({
                "token": f"s{s}f{f}", "scene_token": f"scene{s}", "timestamp": 10**15 + s * 10**8 + f * 500_000,
                "ego2global": ego2global,
                "ann": {"boxes": boxes, "labels": np.arange(len(CLASSES)), "names": list(CLASSES),
                        "attributes": [DEFAULT_ATTRIBUTE[c] for c in CLASSES],
                        "instance_tokens": [f"inst{s}-{k}" for k in range(len(CLASSES))],
                        "tokens": [f"ann{s}-{f}-{k}" for k in range(len(CLASSES))],
                        "num_lidar_pts": np.full(len(CLASSES), 3), "num_radar_pts": np.zeros(len(CLASSES), int),
                        "visibility": ["4"] * len(CLASSES)},
            })
    return infos


def perfect_predictions(infos):
    return [{"sample_token": i["token"], "boxes": i["ann"]["boxes"], "scores": np.full(len(CLASSES), 0.8),
             "labels": i["ann"]["labels"], "track_ids": np.arange(len(CLASSES))} for i in infos]


def test_perfect_predictions_score_one():
    infos = make_infos()
    metric = METRICS.build(dict(type="NuScenesMetric", tracking=True))
    out = metric.evaluate(perfect_predictions(infos), infos)
    assert out["mAP"] == pytest.approx(1.0)
    assert out["NDS"] == pytest.approx(1.0)
    for name in ("mATE", "mASE", "mAOE", "mAVE", "mAAE"):
        assert out[name] == pytest.approx(0.0, abs=1e-9)
    assert out["tracking/AMOTA"] == pytest.approx(1.0)
    assert out["tracking/AMOTP"] == pytest.approx(0.0, abs=1e-9)
    assert out["tracking/IDS"] == 0 and out["tracking/FP"] == 0 and out["tracking/FN"] == 0
    assert out["tracking/TP"] == len(TRACKING_CLASSES) * len(infos)
    # The full devkit-schema summaries are kept.
    assert set(metric.summaries["detection"]) >= {"label_aps", "mean_dist_aps", "mean_ap", "label_tp_errors",
                                                  "tp_errors", "tp_scores", "nd_score", "eval_time", "cfg", "meta"}


def test_shifted_predictions_give_hand_computed_errors():
    infos = make_infos()
    preds = perfect_predictions(infos)
    for p in preds:
        p["boxes"] = p["boxes"] + np.array([0.7, 0, 0, 0, 0, 0, 0.2, 0, 0])  # 0.7 m and 0.2 rad off
    out = METRICS.build(dict(type="NuScenesMetric")).evaluate(preds, infos)
    assert out["mATE"] == pytest.approx(0.7)
    assert out["mAOE"] == pytest.approx(0.2)
    # Matched at 1, 2 and 4 m but not at 0.5 m: AP 0.75 for every class.
    assert out["mAP"] == pytest.approx(0.75)


def test_empty_predictions_give_zeros():
    infos = make_infos()
    out = METRICS.build(dict(type="NuScenesMetric", tracking=True)).evaluate([], infos)
    assert out["mAP"] == 0.0 and out["NDS"] == 0.0
    assert out["tracking/AMOTA"] == 0.0 and out["tracking/AMOTP"] == 2.0
    assert out["tracking/RECALL"] == 0.0


def test_filters_drop_far_and_empty_ground_truth():
    infos = make_infos(n_scenes=1, frames=1)
    ann = infos[0]["ann"]
    ann["boxes"][0, :2] = [49.0, 0.0]  # car within 50 m: kept
    ann["boxes"][1, :2] = [0.0, 51.0]  # truck beyond 50 m: dropped
    ann["boxes"][5, :2] = [0.0, 30.5]  # barrier beyond 30 m: dropped
    ann["num_lidar_pts"][3] = 0        # bus without points: dropped
    index = SampleIndex(infos)
    kept = filter_boxes(gt_table(infos), index.ego_translation, {c: 50 if c in ("car", "truck", "bus") else 30
                                                                 for c in CLASSES}, CLASSES)
    assert sorted(CLASSES[i] for i in kept.label) == sorted(set(CLASSES) - {"truck", "barrier", "bus"})


def test_corrected_interpolation_is_an_option():
    infos = make_infos()
    preds = perfect_predictions(infos)
    for p in preds[1:4]:  # a hole of three frames in scene 0 for every track: filled by interpolation
        p["boxes"], p["scores"], p["labels"], p["track_ids"] = np.zeros((0, 9)), [], [], []
    devkit = METRICS.build(dict(type="NuScenesMetric", tracking=True)).evaluate(preds, infos)
    linear = METRICS.build(dict(type="NuScenesMetric", tracking=True, interpolation="linear")).evaluate(preds, infos)
    # Straight-line motion: the corrected interpolation recovers the boxes exactly; the devkit's
    # inverted weights put frames 1 and 3 where the object is at frames 3 and 1.
    assert linear["tracking/AMOTA"] == pytest.approx(1.0)
    assert linear["tracking/FP"] == 0 and linear["tracking/MOTP"] == pytest.approx(0.0, abs=1e-9)
    assert devkit["tracking/FP"] > 0 and devkit["tracking/AMOTA"] < 0.9


def test_result_files_are_written_and_evaluate_the_same(tmp_path):
    from dort_plugin.evaluation.metric import evaluate_tracking_table
    from dort_plugin.evaluation.submission import load_submission
    infos = make_infos()
    preds = perfect_predictions(infos)
    for p in preds:
        p["boxes"] = p["boxes"] + np.array([0.4, -0.3, 0, 0, 0, 0, 0.1, 0.5, 0])
    metric = METRICS.build(dict(type="NuScenesMetric", tracking=True, result_file=str(tmp_path / "res.json")))
    out = metric.evaluate(preds, infos)
    table, meta = load_submission(tmp_path / "res_tracking.json", [i["token"] for i in infos], tracking=True)
    again = evaluate_tracking_table(table, infos, meta)
    assert again["amota"] == pytest.approx(out["tracking/AMOTA"], abs=1e-9)
    assert again["motp"] == pytest.approx(0.5, abs=1e-9)  # sqrt(0.4^2 + 0.3^2)
    assert (tmp_path / "res.json").is_file()
