"""The shipped DORT configs: the synthetic ones train and predict on real pipeline batches, the
paper ones build with the paper's settings, and docs/attach_dort.md runs as written."""
from pathlib import Path

import numpy as np
import pytest
import torch
from doc_pages import install_page_files, page_files  # pytest puts this folder on sys.path

import dort_plugin.datasets  # noqa: F401  (registers the dataset and transforms)
import dort_plugin.models  # noqa: F401  (registers the components)
from dort_plugin.datasets.collate import collate
from dort_plugin.registry import DATASETS, MODELS
from registry import Config

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs" / "dort"


def load(name: str) -> Config:
    return Config.fromfile(str(CONFIGS / name))


def one_sample_batch(cfg, loader: str, root, index: int) -> dict:
    """Sample ``index`` of the config's ``loader`` dataset on ``root``, collated alone (batch size 1)."""
    ds_cfg = cfg[loader]["dataset"].to_dict()
    dataset = DATASETS.build(dict(ds_cfg, root=str(root)))
    np.random.seed(0)  # the training augmentations draw from numpy's global generator
    return collate([dataset[index]])


def trainable_grads(module) -> list:
    return [p.grad for p in module.parameters() if p.requires_grad]


SYNTHETIC = ["dort_bevdepth_r18_synthetic.py", "dort_pgd_r18_synthetic.py"]
# The score threshold of each detector's decoder: an untrained detector's scores are arbitrary
# (PGD's start near its focal-loss prior 0.01), so the predict test keeps every box.
SCORE_THRESHOLD = {SYNTHETIC[0]: "model.proposal_detector.bbox_head.bbox_coder.score_threshold",
                   SYNTHETIC[1]: "model.proposal_detector.bbox_head.test_cfg.score_thr"}


def build(name, **options):
    cfg = load(name)
    cfg.merge_from_dict(options)
    torch.manual_seed(0)
    model = MODELS.build(cfg.model.to_dict())
    assert type(model).__name__ == "DORT" and model.num_iters == 3
    return cfg, model


@pytest.mark.parametrize("name", SYNTHETIC)
def test_synthetic_config_trains_on_a_real_batch(name, synthetic_root, device, to_device):
    # The configs train on the detector's proposals only; an untrained PGD's all miss the objects,
    # so noisy ground truth joins them here to give the refinement something to match.
    cfg, model = build(name, **({"model.proposal_source": "both"} if "pgd" in name else {}))
    # Sample 3 of the first train scene: a past keyframe exists, annotated objects move.
    batch = one_sample_batch(cfg, "train_dataloader", synthetic_root, 3)
    assert batch["img"].shape[:3] == (1, 2, 6) and bool(batch["frame_valid"].all())
    model.to(device).train()
    losses = model.loss(to_device(batch))
    assert all(torch.isfinite(v) for v in losses.values()), losses
    assert len(batch["gt_boxes"][0]) > 0 and 0 < losses["num_matched"] <= model.max_proposals
    sum(v for k, v in losses.items() if "loss" in k).backward()
    assert all(p.grad is None for p in model.proposal_detector.parameters())  # frozen detector
    assert sum(float(g.abs().sum()) for g in trainable_grads(model.refine_head) if g is not None) > 0
    if model.view_transformer is not None:  # PGD: DORT's own depth net learns from the lidar depth
        assert "loss_dort_depth" in losses
        depth_grads = trainable_grads(model.view_transformer)
        assert sum(float(g.abs().sum()) for g in depth_grads if g is not None) > 0


@pytest.mark.parametrize("name", SYNTHETIC)
def test_synthetic_config_predicts_on_a_real_batch(name, synthetic_root, device, to_device):
    cfg, model = build(name, **{SCORE_THRESHOLD[name]: 0.0})
    batch = one_sample_batch(cfg, "test_dataloader", synthetic_root, 0)
    assert batch["img"].shape[:3] == (1, 2, 6)
    model.to(device).eval()
    batch = to_device(batch)
    with torch.no_grad():
        feats = model.extract_feat(batch)
        proposals = model.proposal_detector.predict(batch, feats)
        (out,) = model.predict(batch, feats)
    assert out["boxes"].shape == proposals[0]["boxes"].shape and out["boxes"].shape[1] == 9
    assert len(out["boxes"]) > model.max_proposals  # some refined, the rest passed through
    assert torch.isfinite(out["boxes"]).all()
    assert torch.equal(out["scores"], proposals[0]["scores"])
    assert torch.equal(out["labels"], proposals[0]["labels"])


def test_a_sample_without_proposals_passes_through(synthetic_root, device, to_device):
    """An empty scene (or an untrained detector) proposes nothing: DORT must return no boxes."""
    cfg = load(SYNTHETIC[0])
    cfg.merge_from_dict({SCORE_THRESHOLD[SYNTHETIC[0]]: 1.1})
    model = MODELS.build(cfg.model.to_dict()).to(device).eval()
    batch = to_device(one_sample_batch(cfg, "test_dataloader", synthetic_root, 0))
    with torch.no_grad():
        (out,) = model.predict(batch)
    assert out["boxes"].shape == (0, 9) and out["scores"].shape == (0,)


@pytest.mark.parametrize("name,frames", [("dort_bevdepth_r50_nuscenes_1f.py", 2),
                                         ("dort_bevdepth_r50_nuscenes_8f.py", 8),  # the current + 7
                                         ("dort_pgd_r50_nuscenes.py", 2)])
def test_paper_configs_build_with_the_paper_settings(name, frames):
    cfg = load(name)
    for key in ("train_dataloader", "val_dataloader", "test_dataloader"):
        assert cfg[key]["dataset"]["num_frames"] == frames, key
        assert cfg[key]["dataset"]["root"] == "data/nuscenes"
    assert cfg.test_dataloader.dataset.pipeline[1]["final_dim"] == (256, 704)
    model_cfg = cfg.model.to_dict()
    det = model_cfg["proposal_detector"]
    backbone = det.get("img_backbone") or det["backbone"]
    assert backbone["depth"] == 50 and backbone["init_cfg"]["checkpoint"].endswith("resnet50-0676ba61.pth")
    backbone["init_cfg"] = None  # no ImageNet file in the test environment
    model = MODELS.build(model_cfg)
    assert model.roi_extractor.grid_shape == (8, 12, 12)  # 6 m x 10 m x 10 m at ~0.8 m cells
    assert [b.conv2.out_channels for b in model.refine_head.net.blocks] == [256, 256, 256, 64, 64, 64]
    assert model.refine_head.fusion == "softmax_neg_sigma" and model.freeze_proposal_detector
    if det["type"] == "BEVDepth":
        assert model.proposal_detector.num_frames == frames and model.view_transformer is None
        assert model.proposal_detector.bev_backbone.layer1[0].conv1.in_channels == 80 * frames
        assert model.proposal_detector.view_transformer.num_bins == 112
    else:
        assert model.view_transformer.num_bins == 112 and model.view_transformer.context_channels == 80
    # RefineNet's input: current and past volume (2 x 80 channels) and the time-offset channel.
    assert model.refine_head.net.blocks[0].conv1.in_channels == 2 * 80 + 1


def test_the_attach_dort_page_runs_as_written(tmp_path, monkeypatch, synthetic_root):
    """docs/attach_dort.md: the toy detector, its config and the DORT config that wraps it."""
    files = page_files(ROOT / "docs" / "attach_dort.md")
    assert {"my_plugin/__init__.py", "my_plugin/toy_detector.py", "my_plugin/configs/toy_detector.py",
            "my_plugin/configs/dort_toy_detector.py"} <= set(files)
    dort_lines = [line for line in files["my_plugin/configs/dort_toy_detector.py"].splitlines()
                  if line.strip() and not line.startswith("#")]
    assert len(dort_lines) <= 12  # "a config of about ten lines"
    install_page_files(files, tmp_path, monkeypatch, "my_plugin")
    # A rerun in the same process keeps the registered class (registering twice is an error).
    imports = MODELS.get("ToyDetector") is None
    cfg = Config.fromfile("my_plugin/configs/dort_toy_detector.py", import_custom_modules=imports)
    mmengine = pytest.importorskip("mmengine")
    theirs = mmengine.Config.fromfile("my_plugin/configs/dort_toy_detector.py", import_custom_modules=False)
    assert theirs.model.to_dict() == cfg.model.to_dict()  # the page's config is mmengine's too
    torch.manual_seed(0)
    model = MODELS.build(cfg.model.to_dict())
    assert type(model.proposal_detector).__name__ == "ToyDetector"

    # The page's DORT config on a real training batch of the synthetic data (two frames).
    synthetic = Config.fromfile(str(ROOT / "configs/_base_/datasets/synthetic.py"))
    ds_cfg = synthetic.train_dataloader.dataset.to_dict()
    dataset = DATASETS.build(dict(ds_cfg, root=str(synthetic_root), num_frames=2, info_file=None))
    np.random.seed(0)
    batch = collate([dataset[3]])
    model.train()
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-3)
    losses = model.loss(batch)
    assert losses["num_matched"] > 0 and torch.isfinite(losses["loss_refine"])
    opt.zero_grad()
    sum(v for k, v in losses.items() if "loss" in k).backward()
    assert all(p.grad is None for p in model.proposal_detector.parameters())  # frozen
    opt.step()

    model.eval()
    with torch.no_grad():
        feats = model.extract_feat(batch)
        (proposals,) = model.proposal_detector.predict(batch, feats)
        (out,) = model.predict(batch, feats)
    # After one step RefineNet's output layer is no longer zero: every proposal is refined
    # (fewer than max_proposals), and scores and labels stay the proposals'.
    assert len(proposals["boxes"]) <= model.max_proposals
    moved = (out["boxes"][:, :3] - proposals["boxes"][:, :3]).norm(dim=1)
    assert bool((moved > 0).all()) and float(moved.max()) < 1.0
    assert torch.equal(out["scores"], proposals["scores"])
