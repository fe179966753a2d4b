"""report.html: a static page whose every image exists; a headless-browser screenshot where chromium is."""
from __future__ import annotations

import json
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import cv2
import numpy as np
import pytest

from dort_plugin.vis.report import StageLog, write_report
from registry import Config


class PageParser(HTMLParser):
    """Collects the tags, the image sources and the links of a page."""

    def __init__(self):
        super().__init__()
        self.tags, self.images, self.links, self.text = [], [], [], []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.tags.append(tag)
        if tag == "img":
            self.images.append(attrs["src"])
        if tag in ("a", "link") and "href" in attrs:
            self.links.append(attrs["href"])

    def handle_data(self, data):
        self.text.append(data)


def parse(path: Path) -> PageParser:
    page = PageParser()
    page.feed(path.read_text(encoding="utf-8"))
    return page


def check_static_page(path: Path) -> PageParser:
    """No scripts, nothing from the network, and every image and link is a file beside the page."""
    page = parse(path)
    assert "script" not in page.tags and "iframe" not in page.tags
    assert page.images, "a report without pictures"
    for ref in page.images + page.links:
        assert "://" not in ref and not ref.startswith("//"), ref
        assert (path.parent / ref).is_file(), f"{path} references {ref}, which does not exist"
    return page


def fake_run(work: Path):
    """A work dir as the demo leaves it: two trained stages with logs and configs, pictures."""
    stages = StageLog(work, dict(root=Path("data/synthetic"), work_dir=work, budget_minutes=None, scenes=2, seed=0,
                                 samples_per_scene=4))
    for name, loss_key in (("detector", "loss_depth"), ("dort_static", "loss_refine"), ("dort_pred", "loss_refine")):
        run = work / name
        run.mkdir(parents=True)
        (run / "log.jsonl").write_text("".join(
            json.dumps({"event": "train", "iter": i, "loss": 5.0 / i, loss_key: 2.0 / i}) + "\n" for i in (10, 20, 30)))
        cfg = Config(dict(model=dict(type=name), work_dir=str(run)))
        cfg.dump(run / "config.py")
        stages.trained(f"train {name}", cfg, 0)
        stages.evaluated(f"evaluate {name}", cfg, run / "latest.pth")
    stages.done("cache", "dort_plugin.demo.fill_detector_cache (Python)",
                Config(dict(model=dict(type="x"), work_dir=str(work / "cache_fill"))))
    pictures = [work / "cameras.png", work / "tracks_bev.png", work / "depth_bias" / "depth_bias.png"]
    for k, p in enumerate(pictures):
        p.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(p), np.full((40, 60, 3), 60 * k + 30, np.uint8))
    rows = {"proposal detector": dict(mAP=0.25, NDS=0.3), "DORT (pred motion)": dict(mAP=0.3125, NDS=0.35)}
    return rows, pictures, stages


def test_report_is_static_and_complete(tmp_path):
    work = tmp_path / "work"
    rows, pictures, stages = fake_run(work)
    path = write_report(work, rows, pictures, stages)
    assert path == work / "report.html"
    page = check_static_page(path)
    text = " ".join(page.text)
    for expected in ("0.3125", "DORT (pred motion)", "mean average precision", "train dort_pred",
                     "dort train", "dort test", "--track", "dort demo --root data/synthetic",
                     "samples_per_scene=4", "type='dort_static'"):
        assert expected in text, expected
    # The pictures, a curve per trained stage and one overlay of the two DORT runs (same keys).
    assert page.images[:3] == ["cameras.png", "tracks_bev.png", "depth_bias/depth_bias.png"]
    assert {"detector/curves.png", "dort_static/curves.png", "dort_pred/curves.png",
            "curves_overlay_0.png"} <= set(page.images)
    assert (work / "cache_fill" / "config.py").is_file()           # a stage without training gets its config
    times = [s.seconds for s in stages.stages]
    assert len(times) == 7 and all(t >= 0 for t in times)


@pytest.mark.skipif(not (shutil.which("chromium") or shutil.which("chromium-browser")),
                    reason="chromium is not installed")
def test_report_renders_in_headless_chromium(tmp_path):
    work = tmp_path / "work"
    rows, pictures, stages = fake_run(work)
    path = write_report(work, rows, pictures, stages)
    shot = tmp_path / "shot.png"
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                    f"--screenshot={shot}", "--window-size=1280,2400", path.resolve().as_uri()],
                   check=True, capture_output=True, timeout=120)
    img = cv2.imread(str(shot))
    assert img is not None and img.shape[:2] == (2400, 1280)
    # Rendered text (dark on white) and the pictures (the fake ones are flat grey levels 30, 90, 150).
    assert (img < 60).any() and (img > 240).mean() > 0.3
    for level in (30, 90, 150):
        assert (np.abs(img.astype(int) - level).max(-1) <= 2).sum() > 500, level
