"""The PGD detector end to end on a tiny batch: feature contract, prediction format, learning."""
import math

import pytest
import torch
from test_pgd_head import IMG_H, IMG_W, camera_rig, scene_boxes

import dort_plugin.models  # noqa: F401  (registers the detector and its parts)
from dort_plugin.registry import MODELS

TINY_PGD = dict(
    type="PGD",
    backbone=dict(type="ResNet", depth=18, base_channels=8, out_indices=(1, 2, 3)),
    neck=dict(type="SECONDFPN", in_channels=(16, 32, 64), out_channels=(16, 16, 16),
              upsample_strides=(0.5, 1, 2)),
    bbox_head=dict(type="PGDHead", num_classes=10, in_channels=48, feat_channels=32, norm_groups=8,
                   strides=(16,), bbox_coder=dict(type="PGDBBoxCoder", depth_bins=(1.0, 41.0, 1.0)),
                   test_cfg=dict(nms_pre=30, score_thr=0.0, nms_thr=0.2, max_num=40)),
)


def tiny_batch(num_frames=1, seed=0):
    """A one-sample batch in the layout of docs/internals.md on the six-camera test rig."""
    g = torch.Generator().manual_seed(seed)
    K, ida, cam2ref = camera_rig()
    T = num_frames
    boxes = torch.nan_to_num(scene_boxes())
    return dict(
        img=torch.randn(1, T, 6, 3, IMG_H, IMG_W, generator=g),
        intrinsics=K.expand(1, T, 6, 3, 3).clone(), ida=ida.expand(1, T, 6, 3, 3).clone(),
        cam2ref=cam2ref.expand(1, T, 6, 4, 4).clone(), bda=torch.eye(4)[None],
        ref2cur=torch.eye(4).expand(1, T, 4, 4).clone(), time_offsets=0.5 * torch.arange(T)[None].float(),
        frame_valid=torch.ones(1, T, dtype=torch.bool),
        gt_boxes=[boxes], gt_labels=[torch.tensor([0, 3, 8, 9, 1])],
        metas=[dict(sample_token="tok0", scene_token="scene0", timestamp=0)],
    )


def test_extract_feat_contract():
    model = MODELS.build(TINY_PGD)
    feats = model.extract_feat(tiny_batch(num_frames=2))
    assert feats["img_feats"].shape == (1, 2, 6, 48, IMG_H // 16, IMG_W // 16)
    assert feats["stride"] == 16 and len(feats["mlvl_feats"]) == 1
    assert "frustum" not in feats  # no LSS frustum: DORT builds its own depth net


def test_predict_format_and_reuse_of_feats(device, to_device):
    torch.manual_seed(0)
    model = MODELS.build(TINY_PGD).to(device).eval()
    batch = to_device(tiny_batch())
    with torch.no_grad():
        feats = model.extract_feat(batch)
        (a,) = model.predict(batch, feats)
        (b,) = model(batch, mode="predict")
    assert a["boxes"].shape[1] == 9 and a["boxes"].shape[0] == a["scores"].shape[0] == a["labels"].shape[0]
    assert 0 < a["boxes"].shape[0] <= 40
    assert torch.isfinite(a["boxes"]).all() and (a["boxes"][:, 3:6] > 0).all()
    assert (a["scores"][:-1] >= a["scores"][1:]).all()
    assert a["labels"].dtype == torch.int64 and a["labels"].max() < 10
    assert torch.allclose(a["boxes"], b["boxes"]) and torch.equal(a["labels"], b["labels"])


def test_missing_ground_truth_names_the_key_and_sample():
    model = MODELS.build(TINY_PGD)
    batch = tiny_batch()
    del batch["gt_boxes"]
    with pytest.raises(KeyError, match="gt_boxes.*tok0"):
        model.loss(batch)


def test_wrong_stride_is_reported():
    cfg = dict(TINY_PGD, bbox_head=dict(TINY_PGD["bbox_head"], strides=(8,)))
    with pytest.raises(ValueError, match="stride 8"):
        MODELS.build(cfg).extract_feat(tiny_batch())


def test_a_few_steps_on_a_fixed_batch_reduce_the_loss(device, to_device):
    torch.manual_seed(0)
    model = MODELS.build(TINY_PGD).to(device).train()
    batch = to_device(tiny_batch())
    optim = torch.optim.AdamW(model.parameters(), lr=2e-3)

    def total(losses):
        return sum(v for k, v in losses.items() if "loss" in k)

    history = []
    for _ in range(25):
        losses = model(batch, mode="loss")
        loss = total(losses)
        optim.zero_grad()
        loss.backward()
        optim.step()
        history.append(loss.item())
    assert all(math.isfinite(v) for v in history)
    assert history[-1] < 0.5 * history[0], history
    # Every branch learns, the fusion weight included.
    assert model.bbox_head.fuse_lambda.grad is not None and model.bbox_head.fuse_lambda.grad.abs() > 0


def test_shipped_configs_build_and_run():
    """The synthetic-data config runs on the generator's 224x400 images; the nuScenes one builds."""
    from pathlib import Path

    from registry import Config

    root = Path(__file__).resolve().parents[2] / "configs"
    cfg = Config.fromfile(str(root / "pgd" / "pgd_r18_synthetic.py"))
    model = MODELS.build(dict(cfg.model))
    batch = tiny_batch()
    batch["img"] = torch.randn(1, 1, 6, 3, 224, 400)
    losses = model.loss(batch)
    assert all(torch.isfinite(v) for v in losses.values())
    assert model.extract_feat(batch)["img_feats"].shape[-2:] == (14, 25)
    big = Config.fromfile(str(root / "pgd" / "pgd_r50_nuscenes.py"))
    model_cfg = dict(big.model)
    model_cfg["backbone"] = dict(model_cfg["backbone"], init_cfg=None)  # no ImageNet file in tests
    head = MODELS.build(model_cfg).bbox_head
    assert head.bbox_coder.num_depth_bins == 6 and head.test_cfg["nms_thr"] == 0.8
