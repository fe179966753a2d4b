"""The whole demo end to end on a tiny generated dataset with a schedule of a few iterations."""
import json

import numpy as np

from dort_plugin.demo import run_demo

COLUMNS = {"mAP", "mATE", "mAVE", "NDS", "AMOTA", "mATE_moving"}


def test_demo_runs_every_stage_and_writes_the_table_and_pictures(tmp_path, capsys):
    import cv2

    out = run_demo(root=tmp_path / "data", work_dir=tmp_path / "work", detector_iters=3, dort_iters=3, scenes=2,
                   samples_per_scene=4, progress=False)
    assert list(out["rows"]) == ["proposal detector", "DORT (static motion)", "DORT (pred motion)"]
    for row in out["rows"].values():
        assert set(row) == COLUMNS
        assert 0.0 <= row["mAP"] <= 1.0 and 0.0 <= row["NDS"] <= 1.0
    assert json.loads((tmp_path / "work" / "table.json").read_text()) == out["rows"]
    printed = capsys.readouterr().out
    assert "DORT (pred motion)" in printed and "mATE_moving" in printed
    # Three iterations train nothing: the demo must say that this is not a result.
    assert out["usable"] is False and "NOT A RESULT" in printed and "--detector-iters" in printed
    assert "iterations left" in printed  # the ETA of an iteration schedule
    for path in out["pictures"]:
        image = cv2.imread(str(path))
        assert image is not None and image.size > 0 and np.ptp(image) > 0, path  # a real picture
    # report.html: static, every image it shows exists, each stage's time and command are there.
    from tests.vis.test_report import check_static_page
    assert out["report"] == tmp_path / "work" / "report.html"
    page = check_static_page(out["report"])
    assert {"cameras.png", "tracks_bev.png", "detector/curves.png", "dort_pred/curves.png"} <= set(page.images)
    text = " ".join(page.text)
    assert "train DORT (pred motion)" in text and "dort train" in text and "dort demo --root" in text
    assert "NOT A RESULT" in text and "--detector-iters 3" in text
    # The frozen detector ran once over the training scene (4 samples) for both DORT variants.
    cache = tmp_path / "work" / "detector" / "dort_cache"
    assert len(list(cache.glob("*.pt"))) == 4 and (cache / "meta.json").is_file()
    for motion in ("static", "pred"):
        assert (tmp_path / "work" / f"dort_{motion}" / "latest.pth").is_file()
        assert (tmp_path / "work" / f"dort_{motion}" / "tracks.json").is_file()

    # Running the demo again in the same work dir retrains the detector; the outputs cached for the
    # previous one must not be reused (DORT would refuse them) but replaced. An iteration schedule
    # gives the same table again, to the last bit.
    before = json.loads((cache / "meta.json").read_text())
    again = run_demo(root=tmp_path / "data", work_dir=tmp_path / "work", detector_iters=3, dort_iters=3, scenes=2,
                     samples_per_scene=4, progress=False)
    assert again["rows"] == out["rows"]
    assert json.loads((cache / "meta.json").read_text())["mtime_ns"] != before["mtime_ns"]


def test_a_detector_that_found_nothing_is_not_usable():
    from dort_plugin.demo import MIN_DETECTOR_AP, detector_is_usable
    assert not detector_is_usable({"mAP": 0.0, "AP/car": 0.0, "AP/pedestrian": float("nan")})
    assert not detector_is_usable({"mAP": 0.5})  # no per-class AP at all
    assert detector_is_usable({"AP/car": MIN_DETECTOR_AP, "AP/truck": 0.0})


def test_schedules_count_iterations_unless_minutes_are_asked_for():
    import pytest

    from dort_plugin.demo import schedule_options
    it = schedule_options(iters=5)
    assert it["train_cfg.max_iters"] == 5 and it["train_cfg.max_minutes"] is None
    timed = schedule_options(minutes=2.5)
    assert timed["train_cfg.max_iters"] is None and timed["train_cfg.max_minutes"] == 2.5
    for bad in (dict(), dict(iters=0)):
        with pytest.raises(ValueError):
            schedule_options(**bad)
