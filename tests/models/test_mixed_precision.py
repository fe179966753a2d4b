"""Under autocast (``optim_wrapper.amp``) the geometry, the pooling and the losses stay float32.

bfloat16 keeps 8 bits of mantissa: a raw projection of a point 45 m away misplaces it by pixels and
a box centre there by decimetres. ``dort_plugin.utils.precision.float32`` keeps those islands in
float32; here each one equals its float32 result exactly while the networks around it run in
bfloat16 (float16 on CUDA).
"""
import math

import torch
from test_dort import dort_cfg
from test_local_volume import DBINS, STRIDE, box_at, make_batch
from test_pgd import TINY_PGD
from test_pgd import tiny_batch as pgd_batch
from tiny_bevdepth import tiny_batch, tiny_cfg  # pytest puts this folder on sys.path

import dort_plugin.models  # noqa: F401  (registers the components)
from dort_plugin.models.roi_extractors import LocalVolumeRoIExtractor
from dort_plugin.models.view_transformers.lss_view_transformer import frustum_points
from dort_plugin.registry import MODELS
from dort_plugin.structures.boxes import transform_boxes
from dort_plugin.structures.camera import augmented_intrinsics, project_points
from dort_plugin.utils.precision import float32, to_float32


def half(device):
    return torch.float16 if device.type == "cuda" else torch.bfloat16


def autocast(device):
    return torch.autocast(device.type, dtype=half(device))


def far_points(device):
    """Points 30-60 m ahead of the test rig's camera, off its axis."""
    g = torch.Generator().manual_seed(0)
    pts = torch.rand(1, 64, 3, generator=g) * torch.tensor([30.0, 20.0, 2.0]) + torch.tensor([30.0, -10.0, 0.0])
    return pts.to(device)


def assert_float32_island(device, fn, *args):
    """``fn`` on half-precision ``args`` under autocast equals ``fn`` on their float32 copies
    without it, exactly, and returns float32 tensors."""
    with autocast(device):
        out = fn(*args)
    expected = fn(*to_float32(args))
    flat, flat_expected = _tensors(out), _tensors(expected)
    assert flat and len(flat) == len(flat_expected)
    for a, b in zip(flat, flat_expected):
        assert a.dtype == b.dtype and (not a.is_floating_point() or a.dtype == torch.float32)
        assert torch.equal(a, b)


def _tensors(data) -> list:
    if isinstance(data, torch.Tensor):
        return [data]
    if isinstance(data, dict):
        return [t for k in sorted(data) for t in _tensors(data[k])]
    if isinstance(data, (list, tuple)):
        return [t for v in data for t in _tensors(v)]
    return []


def test_projection_under_autocast_is_the_float32_one(device):
    batch = make_batch(1, device=device)
    K, cam2ref = batch["intrinsics"][0, 0, 0], batch["cam2ref"][0, 0, 0]
    ida = torch.tensor([[0.43, 0.0, -7.3], [0.0, 0.43, -31.7], [0.0, 0.0, 1.0]], device=device)
    pts = far_points(device)
    assert_float32_island(device, project_points, pts, K, cam2ref, ida)
    assert_float32_island(device, augmented_intrinsics, K, ida)
    assert_float32_island(device, frustum_points, K, ida, cam2ref, (14, 25), STRIDE, DBINS)
    boxes = box_at(33.37, 4.71, 0.93, vx=6.31, vy=-2.13, device=device).to(half(device))
    assert_float32_island(device, transform_boxes, boxes, cam2ref)
    with autocast(device):  # what the islands prevent: the same product in half precision
        raw = pts @ torch.linalg.inv(cam2ref)[:3, :3].T.contiguous()
    assert raw.dtype == half(device)
    assert (raw.float() - pts @ torch.linalg.inv(cam2ref)[:3, :3].T).abs().max() > 0.01  # metres


def test_float32_decorator_casts_nested_tensors_only_under_autocast(device):
    seen = []

    @float32
    def record(x, bag):
        seen.append((x.dtype, bag["t"].dtype, bag["ids"].dtype, torch.is_autocast_enabled(device.type)))
        return x

    x = torch.ones(3, device=device, dtype=half(device))
    bag = dict(t=torch.ones(2, device=device, dtype=half(device)), ids=torch.arange(2, device=device))
    assert record(x, bag) is x                       # outside autocast: untouched, no copy
    with autocast(device):
        assert record(x, bag).dtype == torch.float32
    assert seen == [(half(device), half(device), torch.int64, False),
                    (torch.float32, torch.float32, torch.int64, False)]


def test_local_volumes_under_autocast_are_the_float32_ones(device):
    g = torch.Generator().manual_seed(0)
    frustum = dict(depth=torch.rand(1, 2, 1, 40, 14, 25, generator=g).to(device, half(device)),
                   context=torch.randn(1, 2, 1, 3, 14, 25, generator=g).to(device, half(device)))
    boxes = box_at(33.37, 4.71, 0.93, vx=6.31, vy=-2.13, device=device).to(half(device))
    ex = LocalVolumeRoIExtractor(xy_range=(-2.0, 2.0), z_range=(-1.0, 1.0), cell_size=0.8).to(device)
    idx = torch.zeros(1, dtype=torch.long, device=device)
    assert_float32_island(device, ex, boxes, idx, frustum, make_batch(2, device=device), DBINS, STRIDE)


def test_bevdepth_pools_and_scores_in_float32_under_autocast(device, to_device):
    torch.manual_seed(0)
    model = MODELS.build(tiny_cfg(2)).to(device)
    batch = to_device(tiny_batch(2))
    with autocast(device):
        feats = model.extract_feat(batch)
        preds = model.bbox_head(feats["bev_feats"])
    depth, context = feats["frustum"]["depth"][:, 0], feats["frustum"]["context"][:, 0]
    assert depth.dtype == half(device) and preds["heatmap"][0].dtype == half(device)  # the nets ran in half
    k, ida, cam2ref = batch["intrinsics"][:, 0], batch["ida"][:, 0], batch["cam2ref"][:, 0]
    assert_float32_island(device, model.view_transformer.splat, depth, context, k, ida, cam2ref)
    assert_float32_island(device, model.view_transformer.loss, depth, batch["depth_gt"][:, 0])
    assert_float32_island(device, model.bbox_head.loss, preds, batch["gt_boxes"], batch["gt_labels"])
    with autocast(device):
        losses = model.loss(batch)
    assert all(v.dtype == torch.float32 and torch.isfinite(v) for v in losses.values())


def test_pgd_head_and_refine_head_losses_are_float32_islands(device, to_device):
    torch.manual_seed(0)
    pgd = MODELS.build(TINY_PGD).to(device)
    batch = to_device(pgd_batch())
    levels, cam_k, cam2ref = pgd._current_frame(batch, pgd.extract_feat(batch))
    with autocast(device):
        outputs = pgd.bbox_head(levels)
    assert outputs["cls"][0].dtype == half(device)
    assert_float32_island(device, pgd.bbox_head.loss_by_outputs, outputs, cam_k, cam2ref,
                          tuple(batch["img"].shape[-2:]), batch["gt_boxes"], batch["gt_labels"])

    dort = MODELS.build(dort_cfg()).to(device)
    batch = to_device(tiny_batch(2))
    feats = dort.extract_feat(batch)
    boxes, labels, batch_idx, _ = dort.select_proposals(dort.get_proposals(batch, feats, training=True))
    targets, matched = dort.assign_targets(boxes, labels, batch_idx, batch)
    with autocast(device):
        _, iterations = dort.refine(boxes, batch_idx, feats, batch)
    assert iterations[0]["residuals"].dtype == half(device)
    assert_float32_island(device, dort.refine_head.loss, iterations, targets, matched)
    with autocast(device):
        losses = dict(pgd.loss(to_device(pgd_batch())), **dort.loss(batch))
    assert "loss_refine" in losses and "loss_cls" in losses
    for name, value in losses.items():
        if "loss" in name:
            assert value.dtype == torch.float32 and torch.isfinite(value), name


def test_bevdepth_carries_past_frames_by_the_float32_transform(device, to_device, monkeypatch):
    torch.manual_seed(0)
    model = MODELS.build(tiny_cfg(2)).to(device)
    batch = tiny_batch(2)
    a = 0.137  # a past pose bfloat16 cannot hold
    batch["ref2cur"][0, 1, :2, :2] = torch.tensor([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    batch["ref2cur"][0, 1, :3, 3] = torch.tensor([-3.37, 0.71, 0.02])
    batch = to_device(batch)
    seen, splat = [], model.view_transformer.splat
    monkeypatch.setattr(model.view_transformer, "splat", lambda *args: seen.append(args[-1]) or splat(*args))
    with autocast(device):
        model.extract_feat(batch)
    expected = batch["ref2cur"][:, 1, None] @ batch["cam2ref"][:, 1]
    assert seen[1].dtype == torch.float32 and torch.equal(seen[1], expected)


def test_predictions_under_autocast_are_float32(device, to_device):
    torch.manual_seed(0)
    for model, batch in ((MODELS.build(tiny_cfg(1)), tiny_batch(1)), (MODELS.build(TINY_PGD), pgd_batch())):
        model = model.to(device).eval()
        with torch.no_grad(), autocast(device):
            results = model(to_device(batch), mode="predict")
        for r in results:
            assert r["boxes"].dtype == torch.float32 and r["scores"].dtype == torch.float32
            assert len(r["boxes"]) and torch.isfinite(r["boxes"]).all()
