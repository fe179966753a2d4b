"""``dort vis`` on the synthetic dataset: GT and predictions (a GT submission) drawn where they belong."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from dort_plugin.apis.visualize import load_predictions, read_results
from dort_plugin.cli import main
from dort_plugin.datasets.classes import CLASSES, TRACKING_CLASSES
from dort_plugin.datasets.nuscenes_dataset import NuScenesDataset
from dort_plugin.evaluation.submission import predictions_to_submission, write_submission
from dort_plugin.vis.colors import GT_COLOR, PRED_COLOR


@pytest.fixture(scope="module")
def version(synthetic_root):
    return next(p.name for p in synthetic_root.iterdir() if p.name.startswith("v1.0"))


@pytest.fixture(scope="module")
def infos(synthetic_root, version):
    return NuScenesDataset(synthetic_root, version, "all").infos


def gt_submission(tmp_path, infos, shift=0.0):
    preds = []
    for info in infos:
        boxes = np.array(info["ann"]["boxes"], dtype=np.float64)
        boxes[:, 7:9] = np.nan_to_num(boxes[:, 7:9])
        boxes[:, 0] += shift
        preds.append(dict(sample_token=info["token"], boxes=boxes, labels=info["ann"]["labels"],
                          scores=np.linspace(0.9, 0.1, len(boxes))))
    return write_submission(tmp_path / "det.json", predictions_to_submission(preds, infos))


def count(img, color):
    return int((np.abs(img.astype(int) - color).sum(-1) < 60).sum())


def test_predictions_return_to_the_reference_frame(tmp_path, infos):
    path = gt_submission(tmp_path, infos)
    info = infos[3]
    results, tracking = read_results(str(path))
    assert not tracking
    boxes, track_ids = load_predictions(results, tracking, info, score_thr=0.5)
    gt = np.array(info["ann"]["boxes"])
    keep = np.linspace(0.9, 0.1, len(gt)) >= 0.5
    np.testing.assert_allclose(boxes[:, :6], gt[keep, :6], atol=1e-6)
    np.testing.assert_allclose(np.cos(boxes[:, 6] - gt[keep, 6]), 1.0, atol=1e-9)
    assert track_ids is None


def test_vis_command_draws_gt_and_predictions(tmp_path, synthetic_root, version, infos, capsys):
    det = gt_submission(tmp_path, infos, shift=1.5)
    out = tmp_path / "vis.png"
    token = infos[2]["token"]
    assert main(["vis", "--root", str(synthetic_root), "--version", version, "--sample", token,
                 "--results", str(det), "--score-thr", "0.0", "--out", str(out)]) == 0
    assert token in capsys.readouterr().out
    picture = cv2.imread(str(out))
    h, w = 112, 192
    assert picture.shape[1] == 3 * w + 2 * h and picture.shape[0] > 2 * h  # 2 x 3 tiles, a square BEV, a legend
    img, legend = picture[:2 * h], picture[2 * h:]
    assert count(legend, GT_COLOR) > 5 and count(legend, PRED_COLOR) > 5  # both named in the legend
    assert count(img[:, :3 * w], GT_COLOR) > 200 and count(img[:, :3 * w], PRED_COLOR) > 200
    assert count(img[:, 3 * w:], GT_COLOR) > 50 and count(img[:, 3 * w:], PRED_COLOR) > 50


def test_vis_command_rejects_unknown_sample(tmp_path, synthetic_root, version):
    with pytest.raises(SystemExit, match="neither a sample token nor an index"):
        main(["vis", "--root", str(synthetic_root), "--version", version, "--sample", "nope",
              "--out", str(tmp_path / "x.png")])


def tracking_submission(tmp_path, infos):
    preds = []
    for info in infos:
        boxes = np.nan_to_num(np.array(info["ann"]["boxes"], dtype=np.float64))
        preds.append(dict(sample_token=info["token"], boxes=boxes, labels=info["ann"]["labels"],
                          scores=np.full(len(boxes), 0.8), track_ids=np.array(info["ann"]["instance_tokens"])))
    return write_submission(tmp_path / "track.json", predictions_to_submission(preds, infos, tracking=True))


def test_tracking_results_keep_their_ids(tmp_path, infos):
    path = tracking_submission(tmp_path, infos)
    info = infos[1]
    results, tracking = read_results(str(path))
    assert tracking
    boxes, names = load_predictions(results, tracking, info, score_thr=0.5)
    tracked = np.isin(np.asarray(CLASSES)[info["ann"]["labels"]], TRACKING_CLASSES)
    assert sorted(names) == sorted(np.asarray(info["ann"]["instance_tokens"])[tracked])
    gt = {t: b for t, b in zip(info["ann"]["instance_tokens"], np.array(info["ann"]["boxes"]))}
    for name, b in zip(names, boxes):
        np.testing.assert_allclose(b[:3], gt[name][:3], atol=1e-6)


def test_scene_mode_draws_tracks(tmp_path, synthetic_root, version, infos):
    track = tracking_submission(tmp_path, infos)
    for results, name in [(None, "gt.png"), (track, "tracks.png")]:
        args = ["vis", "--root", str(synthetic_root), "--version", version, "--sample", "3", "--scene",
                "--out", str(tmp_path / name)] + (["--results", str(results)] if results else [])
        assert main(args) == 0
        img = cv2.imread(str(tmp_path / name))
        assert len(np.unique(img.reshape(-1, 3), axis=0)) > 20  # many track colours
    with pytest.raises(SystemExit, match="tracks need tracking results"):
        main(["vis", "--root", str(synthetic_root), "--version", version, "--scene",
              "--results", str(gt_submission(tmp_path, infos)), "--out", str(tmp_path / "x.png")])
