"""The shipped BEVDepth configs load (ours and mmengine's loader agree) and build working models."""
import math
from pathlib import Path

import mmengine
import pytest
import torch

import dort_plugin.models  # noqa: F401  (registers the components)
from dort_plugin.registry import MODELS
from registry import Config

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "bevdepth"


def load_model_cfg(name):
    """The config's ``model`` dict, checking that mmengine loads the same model and data frames."""
    path = str(CONFIGS / name)
    ours, theirs = Config.fromfile(path), mmengine.Config.fromfile(path)
    model = ours["model"].to_dict()
    assert theirs.model.to_dict() == model
    for key in ("train_dataloader", "val_dataloader", "test_dataloader"):
        assert ours[key]["dataset"]["num_frames"] == model["num_frames"], key
        assert theirs[key].to_dict() == ours[key].to_dict(), key
    return model


def ring_of_cameras(n, fx, w, h):
    """``n`` cameras 1.5 m high looking outwards at equal yaw steps, as ``(K, cam2ref)``."""
    axes = torch.tensor([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # OpenCV -> ego at yaw 0
    k = torch.tensor([[fx, 0.0, w / 2], [0.0, fx, h / 2], [0.0, 0.0, 1.0]])
    cams = []
    for i in range(n):
        a = 2 * math.pi * i / n
        rz = torch.tensor([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
        t = torch.eye(4)
        t[:3, :3] = rz @ axes
        t[:3, 3] = torch.tensor([math.cos(a), math.sin(a), 1.5])
        cams.append(t)
    return k.expand(n, 3, 3), torch.stack(cams)


@pytest.mark.parametrize("name,frames", [("bevdepth_r18_synthetic.py", 1), ("bevdepth_r18_2key_synthetic.py", 2)])
def test_synthetic_configs_run_on_full_size_input(name, frames, device, to_device):
    torch.manual_seed(0)
    model = MODELS.build(load_model_cfg(name)).to(device)
    h, w = 224, 400  # the synthetic generator's image size
    k, cam2ref = ring_of_cameras(6, 100.0, w, h)
    batch = dict(img=torch.randn(1, frames, 6, 3, h, w), intrinsics=k.expand(1, frames, 6, 3, 3),
                 ida=torch.eye(3).expand(1, frames, 6, 3, 3), cam2ref=cam2ref.expand(1, frames, 6, 4, 4),
                 ref2cur=torch.eye(4).expand(1, frames, 4, 4), bda=torch.eye(4)[None],
                 depth_gt=torch.zeros(1, frames, 6, h, w),
                 gt_boxes=[torch.tensor([[10.0, 3.0, 0.8, 4.0, 1.8, 1.5, 0.3, 5.0, 0.0]])],
                 gt_labels=[torch.tensor([0])])
    batch["depth_gt"][..., 100:110, 150:160] = 12.0
    batch = to_device(batch)
    with torch.no_grad():
        feats = model.extract_feat(batch)
        assert feats["frustum"]["depth"].shape == (1, frames, 6, 40, 14, 25)
        assert feats["bev_feats"].shape == (1, 128, 80, 80)
        losses = model.loss(batch, feats)
    assert all(torch.isfinite(v) for v in losses.values())


@pytest.mark.parametrize("name,frames", [("bevdepth_r50_nuscenes.py", 1), ("bevdepth_r50_2key_nuscenes.py", 2)])
def test_paper_configs_build(name, frames, device):
    cfg = load_model_cfg(name)
    assert cfg["img_backbone"]["init_cfg"]["checkpoint"].endswith("resnet50-0676ba61.pth")
    cfg["img_backbone"]["init_cfg"] = None  # no ImageNet file in the test environment
    model = MODELS.build(cfg).to(device)
    vt = model.view_transformer
    assert vt.num_bins == 112 and vt.bev_shape == (128, 128) and model.num_frames == frames
    assert model.bev_backbone.layer1[0].conv1.in_channels == 80 * frames
    # Channel wiring of BEV encoder + head on a 32x32 crop of the grid (the full-size stages are
    # too slow for a unit test on CPU).
    with torch.no_grad():
        bev = torch.zeros(1, 80 * frames, 32, 32, device=device)
        out = model.bbox_head(model.bev_neck([bev] + list(model.bev_backbone(bev))))
    assert out["heatmap"].shape == (1, 10, 32, 32)
