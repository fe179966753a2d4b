import json

import numpy as np
import pytest
import torch
from tracking_scenes import BARRIER, CAR, PEDESTRIAN, make_frames

from dort_plugin.evaluation.submission import read_submission
from dort_plugin.registry import HOOKS
from dort_plugin.structures.boxes import transform_boxes

OBJECTS = [(CAR, (0.0, 10.0), (5.0, 0.0)), (PEDESTRIAN, (8.0, -3.0), (0.0, 1.0)),
           (BARRIER, (3.0, 3.0), (0.0, 0.0))]


def batches(frames, batch_size=2):
    """Runner-style (data_batch, outputs) pairs: metas plus float32 prediction tensors."""
    for start in range(0, len(frames), batch_size):
        chunk = frames[start:start + batch_size]
        metas = [{k: f[k] for k in ("sample_token", "scene_token", "timestamp")}
                 | {"ego2global": torch.tensor(f["ego2global"])} for f in chunk]
        outputs = [dict(boxes=torch.tensor(f["boxes"], dtype=torch.float32),
                        scores=torch.tensor(f["scores"], dtype=torch.float32),
                        labels=torch.tensor(f["labels"]), sample_token=f["sample_token"])
                   for f in chunk]
        yield dict(metas=metas), outputs


def test_hook_attaches_track_ids_and_keeps_official_records(tmp_path):
    frames, _ = make_frames(OBJECTS, np.arange(4) * 0.5)
    out_file = tmp_path / "trk.json"
    hook = HOOKS.build(dict(type="TrackerHook", tracker=dict(max_misses=2, track_score_hits=1.0),
                            out_file=str(out_file)))
    hook.before_test(None)
    predictions = []
    for i, (data_batch, outputs) in enumerate(batches(frames)):
        hook.after_test_iter(None, i, data_batch, outputs)
        predictions.extend(outputs)
    hook.after_test_epoch(None, {})

    car_ids = {int(p["track_ids"][0]) for p in predictions}
    ped_ids = {int(p["track_ids"][1]) for p in predictions}
    assert len(car_ids) == 1 and len(ped_ids) == 1 and car_ids != ped_ids
    assert all(int(p["track_ids"][2]) == -1 for p in predictions)  # barriers are not tracked
    assert all(p["track_ids"].dtype == torch.int64 for p in predictions)

    written = read_submission(out_file)
    assert sorted(written["results"]) == sorted(f["sample_token"] for f in frames)
    for k, (frame, pred) in enumerate(zip(frames, predictions)):
        records = written["results"][frame["sample_token"]]
        assert [r["tracking_name"] for r in records] == ["car", "pedestrian"]
        assert {r["tracking_id"] for r in records} == {str(i) for i in car_ids | ped_ids}
        # Global boxes: the reference-frame detection mapped by the sample's ego pose.
        expected = transform_boxes(frame["boxes"][:2].astype(np.float32).astype(np.float64),
                                   frame["ego2global"])
        np.testing.assert_allclose([r["translation"] for r in records], expected[:, :3], atol=1e-4)
        # Track scores: k + 1 equal detection scores over (k + 1 hits + 1), untracked boxes 0.
        track_scores = frame["scores"][:2] * (k + 1) / (k + 2)
        np.testing.assert_allclose([r["tracking_score"] for r in records], track_scores, atol=1e-6)
        np.testing.assert_allclose(pred["track_scores"].numpy(), [*track_scores, 0.0], atol=1e-6)
    assert json.loads(out_file.read_text())["meta"]["use_camera"] is True


def test_before_test_resets_between_runs():
    frames, _ = make_frames(OBJECTS, np.arange(2) * 0.5)
    hook = HOOKS.build(dict(type="TrackerHook"))
    for _ in range(2):  # a second test run starts over at the same (earlier) timestamps
        hook.before_test(None)
        for i, (data_batch, outputs) in enumerate(batches(frames)):
            hook.after_test_iter(None, i, data_batch, outputs)
        assert len(hook.submission()["results"]) == 2


def noise_free_expectation(infos, order, class_range, max_misses):
    """TP, FN and IDS per class that ground truth as proposals must score, from visibility alone.

    The devkit drops ground-truth boxes without points or outside the class range, then
    interpolates every ground-truth track over its gaps (``create_tracks``); predicted tracks are
    interpolated the same way. The proposals are the boxes with points (``min_points=1``), so a
    track that survives a gap (at most ``max_misses`` frames) covers the interpolated ground
    truth there, while a longer gap leaves it unmatched (FN) and the object comes back under a
    new id (IDS). So noise-free proposals do not reach AMOTA 1 when an object hides longer.
    """
    frames_of = {}  # (scene, instance) -> [(frame, has points, evaluated)]
    for frame, i in enumerate(order):
        info, ann = infos[i], infos[i]["ann"]
        pose = np.asarray(info["ego2global"])
        centres = np.asarray(ann["boxes"]).reshape(-1, 9)[:, :3] @ pose[:3, :3].T + pose[:3, 3]
        dist = np.linalg.norm(centres[:, :2] - pose[:2, 3], axis=1)  # the devkit's ego distance
        for k, name in enumerate(ann["names"]):
            if name in class_range:
                pts = ann["num_lidar_pts"][k] + ann["num_radar_pts"][k] > 0
                frames_of.setdefault((info["scene_token"], ann["instance_tokens"][k], name), []).append(
                    (frame, pts, pts and dist[k] < class_range[name]))
    expected = {name: dict(tp=0, fn=0, ids=0) for name in class_range}
    for (_, _, name), frames in frames_of.items():
        evaluated = [f for f, _, e in frames if e]
        if not evaluated:
            continue
        # The tracker's segments: runs of detected frames split by gaps longer than max_misses.
        segment, covered = 0, {}
        detected = [(f, e) for f, p, e in frames if p]
        for k, (f, e) in enumerate(detected):
            segment += k > 0 and f - detected[k - 1][0] > max_misses + 1
            if e:
                covered.setdefault(segment, []).append(f)
        owner = {f: seg for seg, fs in covered.items() for f in range(fs[0], fs[-1] + 1)}
        gt_frames = range(evaluated[0], evaluated[-1] + 1)
        owners = [owner[f] for f in gt_frames if f in owner]
        switches = sum(a != b for a, b in zip(owners, owners[1:]))
        expected[name]["tp"] += len(owners) - switches  # motmetrics: a switch is no match
        expected[name]["fn"] += len(gt_frames) - len(owners)
        expected[name]["ids"] += switches
    return expected


def test_runner_with_tracker_hook_and_tracking_metric_on_noise_free_proposals(synthetic_root, tmp_path):
    """``dort test --track``'s loop: TrackerHook, then NuScenesMetric(tracking=True) on its
    predictions (boxes the hook did not track carry id -1 and are left out), on ground truth as
    proposals: no false positives, and exactly the misses and id switches that the objects'
    visibility implies (see :func:`noise_free_expectation`)."""
    from pathlib import Path

    import dort_plugin.datasets  # noqa: F401  (registers the dataset and transforms)
    import dort_plugin.models  # noqa: F401  (registers NoisyGTProposals)
    from dort_plugin.engine.runner import Runner
    from dort_plugin.evaluation.metric import evaluate_tracking_table
    from dort_plugin.evaluation.submission import default_meta, predictions_to_table, submission_to_table
    from dort_plugin.evaluation.tracking import TRACKING_CONFIG
    from dort_plugin.tracking.offline import sample_order
    from registry import Config

    cfg = Config.fromfile(str(Path(__file__).resolve().parents[2]
                              / "configs/noisy_gt/noisy_gt_synthetic.py"))
    dataset = cfg.test_dataloader.dataset
    dataset.update(root=str(synthetic_root), info_file=None)
    dataset.pipeline = [dict(t, final_dim=(112, 192)) if t["type"] == "ImageAug3D" else dict(t)
                        for t in dataset.pipeline]
    cfg.model.update(center_std=0.0, depth_std=0.0, depth_rel_std=0.0, size_std=0.0, yaw_std=0.0,
                     velocity_std=0.0, drop_rate=0.0, false_rate=0.0)
    out_file = tmp_path / "trk.json"
    max_misses = 2
    # Equal track scores (track_score_hits=0: the mean detection score, all 0.95 here), so the
    # devkit's best-MOTA threshold keeps every track and the counts below are exact.
    cfg.custom_hooks = [dict(type="TrackerHook", tracker=dict(max_misses=max_misses,
                                                              track_score_hits=0.0),
                             out_file=str(out_file))]
    runner = Runner(cfg, work_dir=str(tmp_path), device="cpu", progress=False)
    metrics = runner.test(evaluator_cfg=dict(type="NuScenesMetric", tracking=True))
    summary = runner.last_evaluator.summaries["tracking"]
    assert any((p["track_ids"] < 0).any() for p in runner.last_results)  # barriers, cones

    infos = runner.last_dataset.infos
    results = read_submission(out_file)["results"]
    from_file = evaluate_tracking_table(
        submission_to_table(results, [info["token"] for info in infos], tracking=True), infos,
        default_meta())
    # The in-memory predictions with their track scores are the written submission.
    in_memory = evaluate_tracking_table(predictions_to_table(
        [dict(p, scores=p["track_scores"]) for p in runner.last_results], infos, tracking=True),
        infos, default_meta())
    for key in ("amota", "amotp", "recall", "motar", "tp", "fp", "fn", "ids", "frag"):
        assert in_memory[key] == pytest.approx(from_file[key], nan_ok=True), key
    assert metrics["tracking/AMOTA"] == pytest.approx(summary["amota"])
    summary = from_file  # NuScenesMetric ranks by detection scores (see test_metric_reads_...)

    order = sample_order(infos)
    expected = noise_free_expectation(infos, order, TRACKING_CONFIG["class_range"], max_misses)
    assert sum(e["fn"] for e in expected.values()) > 0, "the fixture lost its long occlusion"
    per_class = summary["label_metrics"]
    assert summary["fp"] == 0
    for name, e in expected.items():
        got = {key: per_class[key][name] for key in ("tp", "fn", "ids")}
        assert got == e, name
        if e["tp"] and not e["fn"]:
            assert per_class["amota"][name] == pytest.approx(1.0), name
    assert summary["amota"] < 1.0

    # Each object keeps its id except across a gap longer than the age limit.
    seen = {}  # instance token -> [(frame index, track id)]
    for frame, i in enumerate(order):
        info = infos[i]
        gt = np.asarray(info["ann"]["boxes"]).reshape(-1, 9)
        for rec in results[info["token"]]:
            local = np.linalg.inv(info["ego2global"]) @ np.r_[rec["translation"], 1.0]
            nearest = int(np.argmin(np.linalg.norm(gt[:, :2] - local[:2], axis=1)))
            assert np.linalg.norm(gt[nearest, :2] - local[:2]) < 1e-3
            seen.setdefault(info["ann"]["instance_tokens"][nearest], []).append(
                (frame, rec["tracking_id"]))
    for track in seen.values():
        for (f0, id0), (f1, id1) in zip(track, track[1:]):
            assert id0 == id1 or f1 - f0 > max_misses + 1, track
    # The in-memory predictions carry the same ids as the written records.
    for pred in runner.last_results:
        ids = pred["track_ids"][pred["track_ids"] >= 0].tolist()
        written = [r["tracking_id"] for r in results[pred["sample_token"]]]
        assert sorted(map(str, ids)) == sorted(written)


def test_metric_reads_track_scores_of_tracked_predictions(synthetic_root):
    from dort_plugin.evaluation.gt import load_split_infos
    from dort_plugin.evaluation.metric import NuScenesMetric, evaluate_tracking_table
    from dort_plugin.evaluation.submission import predictions_to_table
    from dort_plugin.tracking.offline import sample_order

    infos = load_split_infos(synthetic_root, "v1.0-trainval", "all")
    rng = np.random.default_rng(0)
    hook = HOOKS.build(dict(type="TrackerHook"))
    hook.before_test(None)
    predictions = []
    for i in sample_order(infos):
        info, ann = infos[i], infos[i]["ann"]
        boxes = np.nan_to_num(np.asarray(ann["boxes"], np.float64).reshape(-1, 9))
        pred = dict(sample_token=info["token"], boxes=boxes, labels=np.asarray(ann["labels"]),
                    scores=rng.uniform(0.05, 0.95, len(boxes)))
        hook.track(pred, dict(sample_token=info["token"], scene_token=info["scene_token"],
                              timestamp=info["timestamp"], ego2global=info["ego2global"]))
        predictions.append(pred)
    expected = evaluate_tracking_table(predictions_to_table(
        [dict(p, scores=p["track_scores"]) for p in predictions], infos, tracking=True), infos)
    metric = NuScenesMetric(tracking=True)
    metric.evaluate(predictions, infos)
    assert metric.summaries["tracking"]["amota"] == pytest.approx(expected["amota"])


def test_hook_passes_the_predictions_sigmas_only_when_asked():
    frames, _ = make_frames(OBJECTS, np.arange(2) * 0.5)
    for use_sigmas in (False, True):
        hook = HOOKS.build(dict(type="TrackerHook", use_sigmas=use_sigmas))
        seen = []
        original = hook.tracker.update
        hook.tracker.update = lambda frame: (seen.append(frame["sigmas"]), original(frame))[1]
        hook.before_test(None)
        for i, (data_batch, outputs) in enumerate(batches(frames)):
            for out in outputs:
                out["sigmas"] = torch.full((len(out["boxes"]), 9), 0.7)
            hook.after_test_iter(None, i, data_batch, outputs)
        if use_sigmas:
            assert all(s is not None and np.allclose(s, 0.7) for s in seen)
        else:
            assert seen and all(s is None for s in seen)
