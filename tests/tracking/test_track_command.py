"""``dort track`` on the synthetic dataset: ground truth with noise as detections."""
import numpy as np
import pytest

from dort_plugin.cli import main
from dort_plugin.evaluation.gt import load_split_infos
from dort_plugin.evaluation.submission import predictions_to_submission, read_submission, write_submission
from dort_plugin.tracking import TrackerHook
from dort_plugin.tracking.offline import sample_order

SPLIT = "train"  # 3 scenes of the synthetic fixture


@pytest.fixture(scope="module")
def detections(synthetic_root, tmp_path_factory):
    """Noisy ground-truth detections of the train split, as predictions and as a result file."""
    infos = load_split_infos(synthetic_root, "v1.0-trainval", SPLIT)
    rng = np.random.default_rng(0)
    preds = []
    for info in infos:
        boxes = np.asarray(info["ann"]["boxes"], dtype=np.float64).reshape(-1, 9).copy()
        boxes[:, :2] += rng.normal(0, 0.05, (len(boxes), 2))
        preds.append(dict(sample_token=info["token"], boxes=boxes,
                          scores=rng.uniform(0.5, 1.0, len(boxes)),
                          labels=np.asarray(info["ann"]["labels"], dtype=np.int64)))
    path = tmp_path_factory.mktemp("det") / "det.json"
    write_submission(path, predictions_to_submission(preds, infos))
    return infos, preds, path


def test_sample_order_groups_scenes_in_time_order():
    infos = [dict(scene_token="b", timestamp=5), dict(scene_token="a", timestamp=9),
             dict(scene_token="b", timestamp=1), dict(scene_token="a", timestamp=2)]
    assert sample_order(infos) == [2, 0, 3, 1]


def test_track_command_follows_ground_truth_instances(detections, synthetic_root, tmp_path):
    infos, _, det_path = detections
    out = tmp_path / "trk.json"
    assert main(["track", "--root", str(synthetic_root), "--results", str(det_path), "--out",
                 str(out), "--split", SPLIT]) == 0
    results = read_submission(out)["results"]
    assert sorted(results) == sorted(info["token"] for info in infos)
    # Match each tracked box to its ground-truth instance by position: one id per instance.
    ids_of_instance, scenes_of_id = {}, {}
    for info in infos:
        gt = np.asarray(info["ann"]["boxes"]).reshape(-1, 9)
        for rec in results[info["token"]]:
            local = np.linalg.inv(info["ego2global"]) @ np.r_[rec["translation"], 1.0]
            nearest = np.argmin(np.linalg.norm(gt[:, :2] - local[:2], axis=1))
            assert np.linalg.norm(gt[nearest, :2] - local[:2]) < 0.5
            ids_of_instance.setdefault(info["ann"]["instance_tokens"][nearest], set()).add(
                rec["tracking_id"])
            scenes_of_id.setdefault(rec["tracking_id"], set()).add(info["scene_token"])
    split_instances = [k for k, v in ids_of_instance.items() if len(v) > 1]
    assert len(split_instances) <= 0.05 * len(ids_of_instance), split_instances
    assert all(len(s) == 1 for s in scenes_of_id.values())  # no track crosses a scene
    assert any(rec["tracking_name"] == "car" for v in results.values() for rec in v)


def test_track_command_equals_the_hook_on_the_same_predictions(detections, synthetic_root,
                                                               tmp_path):
    infos, preds, det_path = detections
    out = tmp_path / "trk.json"
    assert main(["track", "--root", str(synthetic_root), "--results", str(det_path), "--out",
                 str(out), "--split", SPLIT]) == 0
    hook = TrackerHook()
    hook.before_test(None)
    by_token = {p["sample_token"]: p for p in preds}
    for i in sample_order(infos):
        info = infos[i]
        hook.track(dict(by_token[info["token"]]), dict(
            sample_token=info["token"], scene_token=info["scene_token"],
            timestamp=info["timestamp"], ego2global=info["ego2global"]))
    expected = hook.submission()["results"]
    written = read_submission(out)["results"]
    for token, records in expected.items():
        got = written[token]
        assert [r["tracking_id"] for r in got] == [r["tracking_id"] for r in records]
        np.testing.assert_allclose([r["translation"] for r in got],
                                   [r["translation"] for r in records], atol=1e-6)


def test_track_command_reports_bad_results(synthetic_root, tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"meta": {}, "results": {"nope": []}}')
    assert main(["track", "--root", str(synthetic_root), "--results", str(bad), "--out",
                 str(tmp_path / "o.json"), "--split", SPLIT]) == 1
    assert "nope" in capsys.readouterr().err
