"""BEVDepth on real pipeline batches of the synthetic dataset (augmented images and BEV).

The geometry check lifts the lidar depth targets (one-hot bins per pixel) through the batch's
``intrinsics``, ``ida`` and ``cam2ref`` and pools them into BEV: the raised points must land in
the ground-truth boxes, which only happens if the pipeline's matrices and the view transformer's
unprojection follow the same conventions.
"""
import math

import numpy as np
import pytest
import torch
from tiny_bevdepth import tiny_cfg  # pytest puts this folder on sys.path

import dort_plugin.models  # noqa: F401  (registers the components)
from dort_plugin.datasets.collate import collate
from dort_plugin.datasets.nuscenes_dataset import NuScenesDataset
from dort_plugin.models.view_transformers import LSSViewTransformer, depth_targets
from dort_plugin.registry import MODELS

GRID = (-32.0, 32.0, 0.8)  # BEV grid of the model
FINE = (-32.0, 32.0, 0.4)  # BEV grid of the geometry check


def pipeline_batch(synthetic_root, depth_downsample: int = 1, depth_frames=None):
    """Two samples of two frames, images shrunk (padded, whole field of view kept), flipped and
    rotated; BEV rotated, scaled and flipped; depth targets of the first ``depth_frames`` frames."""
    root = str(synthetic_root)
    pipeline = [dict(type="LoadMultiViewImages", data_root=root), dict(type="LoadAnnotations3D"),
                dict(type="ImageAug3D", final_dim=(112, 192), resize_lim=(0.8, 1.0), bot_pct_lim=(0.0, 0.0),
                     rot_lim=(-5.0, 5.0), rand_flip=True, is_train=True),
                dict(type="BEVAug3D", rot_lim=(-30.0, 30.0), scale_lim=(0.95, 1.05), flip_dx_ratio=0.5,
                     flip_dy_ratio=0.5),
                dict(type="PointsToDepthTargets", data_root=root, downsample=depth_downsample,
                     num_frames=depth_frames),
                dict(type="NormalizeMultiViewImages"), dict(type="PackDetInputs")]
    np.random.seed(0)  # the augmentations draw from numpy's global generator
    dataset = NuScenesDataset(root, "v1.0-trainval", "train", num_frames=2, pipeline=pipeline)
    return collate([dataset[i] for i in (2, 9)])


@pytest.fixture(scope="module")
def batch(synthetic_root):
    return pipeline_batch(synthetic_root)


def footprint_mask(boxes: torch.Tensor, margin: float) -> torch.Tensor:
    """``(n, n)`` cells of ``FINE`` whose centre lies in a box footprint grown by ``margin``."""
    n = int(round((FINE[1] - FINE[0]) / FINE[2]))
    centres = FINE[0] + (torch.arange(n) + 0.5) * FINE[2]
    yy, xx = torch.meshgrid(centres, centres, indexing="ij")
    mask = torch.zeros(n, n, dtype=torch.bool)
    for b in boxes:
        dx, dy = xx - b[0], yy - b[1]
        along = dx * torch.cos(b[6]) + dy * torch.sin(b[6])
        across = -dx * torch.sin(b[6]) + dy * torch.cos(b[6])
        mask |= (along.abs() < b[3] / 2 + margin) & (across.abs() < b[4] / 2 + margin)
    return mask


def test_lifted_lidar_depth_lands_in_the_boxes(batch, device, to_device):
    """At stride 1 every lidar pixel is lifted at its bin centre; the raised ones (0.3-3 m: not
    the road) must fall in the boxes, and far less in the same boxes turned by 90 degrees about the
    ego (the synthetic road runs along x with objects on both sides, so a mirror image of the boxes
    would land on other objects)."""
    vt = LSSViewTransformer(in_channels=1, context_channels=1, dbound=(1.0, 41.0, 0.5), xbound=FINE,
                            ybound=FINE, zbound=(0.3, 3.0, 2.7), stride=1).to(device)
    dev = to_device(batch)
    b, _, n, h, w = dev["depth_gt"].shape
    onehot = depth_targets(dev["depth_gt"][:, 0].flatten(0, 1), 1, vt.dbound)  # (B*N, H, W, D)
    depth = onehot.permute(0, 3, 1, 2).reshape(b, n, -1, h, w)
    bev = vt.splat(depth, torch.ones(b, n, 1, h, w, device=device), dev["intrinsics"][:, 0], dev["ida"][:, 0],
                   dev["cam2ref"][:, 0])[:, 0].cpu()  # lifted on ``device``, checked on the CPU
    for i, boxes in enumerate(batch["gt_boxes"]):
        total = bev[i].sum()
        turned = boxes.clone()
        turned[:, 0], turned[:, 1], turned[:, 6] = -boxes[:, 1], boxes[:, 0], boxes[:, 6] + math.pi / 2
        inside = bev[i][footprint_mask(boxes, 0.4)].sum() / total
        control = bev[i][footprint_mask(turned, 0.4)].sum() / total
        assert total > 1000 and inside > 0.97 and control < 0.5, (float(inside), float(control))


def test_temporal_model_trains_and_predicts_on_pipeline_batches(batch, device, to_device):
    torch.manual_seed(0)
    cfg = tiny_cfg(2)
    cfg["view_transformer"].update(dbound=(1.0, 41.0, 1.0), xbound=GRID, ybound=GRID)
    cfg["bbox_head"]["bbox_coder"].update(pc_range=(GRID[0], GRID[0]), voxel_size=(GRID[2], GRID[2]),
                                     post_center_range=(-40.0, -40.0, -10.0, 40.0, 40.0, 10.0))
    model = MODELS.build(cfg).to(device)
    batch = to_device(batch)
    losses = model.loss(batch)
    assert all(torch.isfinite(v) and v > 0 for v in losses.values()), losses
    sum(losses.values()).backward()
    out = model.eval()(batch, mode="predict")
    assert len(out) == 2 and all(o["boxes"].shape[1] == 9 for o in out)
    assert not math.isnan(float(out[0]["scores"].sum()))


def test_depth_targets_pooled_in_the_loader_give_the_same_losses(synthetic_root, batch, device, to_device):
    """PointsToDepthTargets(downsample=16), the depth net's stride: the loader hands over 256 times
    fewer depth pixels and every loss of a BEVDepth step is the same, bit for bit."""
    pooled = pipeline_batch(synthetic_root, depth_downsample=16)
    assert pooled["depth_gt"].shape == (*batch["depth_gt"].shape[:3], 7, 12)
    assert (pooled["depth_gt"] > 0).float().mean() > 0.2
    torch.manual_seed(0)
    model = MODELS.build(tiny_cfg(2)).to(device)
    per_pixel, per_cell = model.loss(to_device(batch)), model.loss(to_device(pooled))
    assert per_pixel["loss_depth"] > 0
    for key, value in per_pixel.items():
        assert torch.equal(value, per_cell[key]), key


def test_current_frame_depth_targets_give_the_same_losses(synthetic_root, device, to_device):
    """PointsToDepthTargets(num_frames=1), the shipped pipelines: only the current frame's lidar is
    projected. Under detach_past (the default) the losses are the same bit for bit; a model that
    supervises the past frame too says which setting its batch lacks."""
    every = pipeline_batch(synthetic_root, depth_downsample=16)
    current = pipeline_batch(synthetic_root, depth_downsample=16, depth_frames=1)
    assert every["depth_gt"].shape[1] == 2 and current["depth_gt"].shape[1] == 1
    assert torch.equal(current["depth_gt"][:, 0], every["depth_gt"][:, 0])
    assert torch.equal(current["img"], every["img"])   # the same draws: only the targets differ
    assert (every["depth_gt"][:, 1] > 0).any()
    torch.manual_seed(0)
    model = MODELS.build(tiny_cfg(2)).to(device)
    assert model.detach_past
    a, b = model.loss(to_device(every)), model.loss(to_device(current))
    assert a["loss_depth"] > 0
    for key, value in a.items():
        assert torch.equal(value, b[key]), key
    model.detach_past = False   # both frames supervised: the past frame's targets change the loss
    assert not torch.equal(model.loss(to_device(every))["loss_depth"], a["loss_depth"])
    with pytest.raises(ValueError, match=r"supervises the depth of all 2 frames.*num_frames=None"):
        model.loss(to_device(current))
