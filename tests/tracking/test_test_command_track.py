"""``dort test CONFIG CKPT --track`` on the synthetic dataset with the NoisyGTProposals config."""
import json
from pathlib import Path

import pytest
import torch

from dort_plugin.cli import main
from dort_plugin.registry import MODELS
from registry import Config

CONFIG = str(Path(__file__).resolve().parents[2] / "configs/noisy_gt/noisy_gt_synthetic.py")


@pytest.fixture(scope="module")
def tested(synthetic_root, tmp_path_factory):
    """One ``dort test --track`` run: (summaries it reports, {kind: summary of its file})."""
    import dort_plugin.models  # noqa: F401  (registers NoisyGTProposals)

    tmp_path = tmp_path_factory.mktemp("dort_test_track")
    ckpt = tmp_path / "noisy_gt.pth"
    torch.save({"state_dict": MODELS.build(Config.fromfile(CONFIG).model).state_dict()}, ckpt)
    det, trk, metrics = tmp_path / "det.json", tmp_path / "trk.json", tmp_path / "metrics.json"
    assert main(["test", CONFIG, str(ckpt), "--track", "--out", str(det), "--track-out", str(trk),
                 "--metrics-out", str(metrics), "--work-dir", str(tmp_path / "work"),
                 "--no-progress", "--device", "cpu", "--cfg-options",
                 f"test_dataloader.dataset.root={synthetic_root}",
                 "test_dataloader.dataset.info_file=None",
                 "test_dataloader.dataset.pipeline.2.final_dim=(112,192)"]) == 0
    records = [r for v in json.loads(trk.read_text())["results"].values() for r in v]
    assert records and all(int(r["tracking_id"]) >= 0 for r in records)
    from_file = {}
    for results, kind, flag in ((trk, "tracking", ["--tracking"]), (det, "detection", [])):
        out = tmp_path / f"eval_{kind}.json"
        assert main(["eval", "--root", str(synthetic_root), "--results", str(results),
                     "--out", str(out), *flag]) == 0
        from_file[kind] = json.loads(out.read_text())
    return json.loads(metrics.read_text()), from_file


def test_dort_test_track_writes_what_dort_eval_scores(tested):
    summaries, from_file = tested
    for key in ("mean_ap", "nd_score"):
        assert summaries["detection"][key] == pytest.approx(from_file["detection"][key]), key
    # The config's noise (10 % dropped, false boxes, 0.5 m + 5 % depth errors) costs recall.
    assert 0.0 < from_file["tracking"]["recall"] < 1.0
    assert 0.0 < from_file["tracking"]["amota"] < 1.0


def test_dort_test_track_reports_what_dort_eval_computes(tested):
    summaries, from_file = tested
    for key in ("amota", "amotp", "recall", "motar", "tp", "fp", "fn", "ids"):
        assert summaries["tracking"][key] == pytest.approx(from_file["tracking"][key]), key
