"""NoisyGTProposals: noise statistics against the config, drop/false rates, determinism, rays."""
import math

import pytest
import torch

import dort_plugin.models  # noqa: F401  (registers the detector)
from dort_plugin.engine.runner import move_to_device
from dort_plugin.registry import MODELS
from dort_plugin.structures.boxes import transform_boxes

ZERO = dict(center_std=0.0, depth_std=0.0, depth_rel_std=0.0, size_std=0.0, yaw_std=0.0,
            velocity_std=0.0, drop_rate=0.0, false_rate=0.0)


def build(**kwargs):
    return MODELS.build(dict(type="NoisyGTProposals", **{**ZERO, **kwargs}))


def cam_centres_cam2ref(num_cams=6):
    """(1, 1, N, 4, 4) cam2ref: cameras on a 1 m circle, 1.5 m high (rotation is irrelevant here)."""
    t = torch.eye(4).repeat(num_cams, 1, 1)
    for n in range(num_cams):
        a = 2 * math.pi * n / num_cams
        t[n, :3, 3] = torch.tensor([math.cos(a), math.sin(a), 1.5])
    return t[None, None]


def many_boxes(m=4000, seed=0):
    g = torch.Generator().manual_seed(seed)
    r = 5 + 45 * torch.rand(m, generator=g)
    a = 2 * math.pi * torch.rand(m, generator=g)
    return torch.stack([r * a.cos(), r * a.sin(), 0.5 + torch.rand(m, generator=g),
                        1 + 4 * torch.rand(m, generator=g), 0.5 + 2 * torch.rand(m, generator=g),
                        1 + torch.rand(m, generator=g), math.pi * (2 * torch.rand(m, generator=g) - 1),
                        3 * torch.randn(m, generator=g), 3 * torch.randn(m, generator=g)], dim=1)


def batch_of(boxes_list, tokens, cam2ref=None, bda=None):
    B = len(boxes_list)
    batch = dict(gt_boxes=boxes_list, gt_labels=[torch.arange(len(b)) % 10 for b in boxes_list],
                 metas=[dict(sample_token=t) for t in tokens],
                 cam2ref=(cam_centres_cam2ref() if cam2ref is None else cam2ref).expand(B, -1, -1, -1, -1))
    if bda is not None:
        batch["bda"] = bda.expand(B, 4, 4)
    return batch


def run(model, boxes, token="tok", **kw):
    """One sample's proposals, predicted on the model's device, back on the CPU (like the inputs)."""
    (out,) = model.predict(move_to_device(batch_of([boxes], [token], **kw), model.dummy.device))
    return {k: v.cpu() for k, v in out.items()}


def matched(out, gt):
    idx = out["gt_indices"]
    real = idx >= 0
    return out["boxes"][real], gt[idx[real]]


def test_no_noise_reproduces_ground_truth(device):
    gt = many_boxes(50)
    out = run(build().to(device), gt)
    pred, ref = matched(out, gt)
    assert len(pred) == 50 and torch.allclose(pred, ref)
    assert torch.allclose(out["scores"], torch.full((50,), 0.95))
    assert torch.equal(out["labels"], (torch.arange(50) % 10)[out["gt_indices"]])


@pytest.mark.parametrize("name,std", [("center_std", 0.4), ("size_std", 0.1), ("yaw_std", 0.2),
                                      ("velocity_std", 0.5)])
def test_noise_statistics_match_the_config(name, std, device):
    gt = many_boxes()
    pred, ref = matched(run(build(**{name: std}).to(device), gt), gt)
    if name == "center_std":
        err = pred[:, :2] - ref[:, :2]
        assert torch.allclose(pred[:, 2:], ref[:, 2:])
    elif name == "size_std":
        err = (pred[:, 3:6] / ref[:, 3:6]).log()
        assert (pred[:, 3:6] > 0).all()
    elif name == "yaw_std":
        err = torch.remainder(pred[:, 6] - ref[:, 6] + math.pi, 2 * math.pi) - math.pi
        assert pred[:, 6].min() >= -math.pi and pred[:, 6].max() < math.pi
    else:
        err = pred[:, 7:] - ref[:, 7:]
    # 4000+ draws: the sample std is within ~2% of the truth (5 sigma below 6%).
    assert err.mean().abs().item() < 0.1 * std
    assert err.std().item() == pytest.approx(std, rel=0.06)


def test_depth_noise_lies_along_the_nearest_camera_ray(device):
    gt = many_boxes()
    model = build(depth_std=0.5, depth_rel_std=0.02).to(device)
    pred, ref = matched(run(model, gt), gt)
    cams = cam_centres_cam2ref()[0, 0, :, :3, 3]
    rel = ref[:, None, :3] - cams[None]
    dist, nearest = rel.norm(dim=-1).min(dim=1)
    ray = rel[torch.arange(len(ref)), nearest] / dist[:, None]
    disp = pred[:, :3] - ref[:, :3]
    along = (disp * ray).sum(dim=1)
    across = disp - along[:, None] * ray
    assert across.norm(dim=1).max().item() < 1e-4
    z = along / (0.5 + 0.02 * dist)
    assert z.mean().abs().item() < 0.05 and z.std().item() == pytest.approx(1.0, rel=0.06)
    assert torch.allclose(pred[:, 3:], ref[:, 3:])


def test_drop_and_false_rates(device):
    gt = many_boxes(2000)
    model = build(drop_rate=0.2, false_rate=0.3, false_range=(-40.0, -30.0, 40.0, 30.0),
                  false_score_range=(0.1, 0.2)).to(device)
    kept = false = 0
    for k in range(5):
        out = run(model, gt, token=f"t{k}")
        real = out["gt_indices"] >= 0
        kept += int(real.sum())
        false += int((~real).sum())
        fb = out["boxes"][~real]
        assert (fb[:, 0].abs() <= 40).all() and (fb[:, 1].abs() <= 30).all()
        assert ((out["scores"][~real] >= 0.1) & (out["scores"][~real] <= 0.2)).all()
        assert (fb[:, 7:] == 0).all()
        # False boxes borrow the class and size of a real box.
        sizes = {tuple(s) for s in gt[:, 3:6].tolist()}
        assert all(tuple(s) in sizes for s in fb[:, 3:6].tolist())
    n = 5 * 2000
    # Binomial / Poisson: 4 sigma bounds.
    assert abs(kept / n - 0.8) < 4 * math.sqrt(0.8 * 0.2 / n)
    assert abs(false - 0.3 * n) < 4 * math.sqrt(0.3 * n)


def test_scores_are_higher_for_less_perturbed_boxes(device):
    gt = many_boxes()
    model = build(center_std=0.5, yaw_std=0.2).to(device)
    out = run(model, gt)
    pred, ref = matched(out, gt)
    z2 = (((pred[:, :2] - ref[:, :2]) / 0.5) ** 2).sum(1)
    z2 += ((torch.remainder(pred[:, 6] - ref[:, 6] + math.pi, 2 * math.pi) - math.pi) / 0.2) ** 2
    assert torch.allclose(out["scores"], 0.95 * torch.exp(-0.5 * z2 / 3), atol=1e-4)
    assert (out["scores"][:-1] >= out["scores"][1:]).all()


def test_seeded_per_sample_token(device, to_device):
    gt = many_boxes(100)
    model = build(center_std=0.3, depth_std=1.0, size_std=0.1, yaw_std=0.1, velocity_std=0.2,
                  drop_rate=0.1, false_rate=0.2).to(device)
    a = run(model, gt, token="abc")
    b = run(build(center_std=0.3, depth_std=1.0, size_std=0.1, yaw_std=0.1, velocity_std=0.2,
                  drop_rate=0.1, false_rate=0.2).to(device), gt, token="abc")
    c = run(model, gt, token="abd")
    assert torch.equal(a["boxes"], b["boxes"]) and torch.equal(a["scores"], b["scores"])
    assert not torch.equal(a["boxes"][:10], c["boxes"][:10])
    # The same sample gets the same proposals wherever it sits in a batch.
    (_, second) = model.predict(to_device(batch_of([many_boxes(30, seed=5), gt], ["other", "abc"])))
    assert torch.equal(second["boxes"].cpu(), a["boxes"])
    other_seed = MODELS.build(dict(type="NoisyGTProposals", seed=1, center_std=0.3)).to(device)
    assert not torch.equal(run(other_seed, gt, token="abc")["boxes"][:5], a["boxes"][:5])


def test_bda_is_undone_and_nan_velocity_becomes_finite(device):
    gt = many_boxes(20)
    gt[3, 8] = float("nan")
    bda = torch.eye(4)
    bda[:2, :2] = torch.tensor([[0.0, -1.0], [1.0, 0.0]])  # 90 degrees
    aug = transform_boxes(gt, bda)
    out = run(build().to(device), aug, bda=bda, cam2ref=bda @ cam_centres_cam2ref())
    pred, ref = matched(out, gt)
    ok = torch.isfinite(ref).all(dim=1)
    assert torch.allclose(pred[ok], ref[ok], atol=1e-5)
    assert torch.isfinite(out["boxes"]).all()


def test_missing_annotations_and_dummy_loss(device, to_device):
    model = MODELS.build(dict(type="NoisyGTProposals")).to(device)
    batch = to_device(batch_of([many_boxes(3)], ["tok9"]))
    del batch["gt_boxes"]
    with pytest.raises(KeyError, match="gt_boxes.*tok9.*LoadAnnotations3D"):
        model.predict(batch)
    losses = model.loss(batch)
    assert losses["loss_dummy"].item() == 0.0
    optim = torch.optim.AdamW(model.parameters(), lr=1e-3)
    losses["loss_dummy"].backward()
    optim.step()
    assert model.dummy.item() == 0.0 and model.extract_feat(batch) == {}
    with pytest.raises(ValueError, match="drop_rate"):
        MODELS.build(dict(type="NoisyGTProposals", drop_rate=1.5))
    with pytest.raises(ValueError, match="yaw_std"):
        MODELS.build(dict(type="NoisyGTProposals", yaw_std=-1.0))


def test_the_custom_detector_page_runs_as_written(tmp_path, monkeypatch):
    """docs/custom_detector.md: its files (python blocks starting with ``# <path>``) work."""
    import re
    import sys
    from pathlib import Path

    from registry import Config

    doc = (Path(__file__).resolve().parents[2] / "docs" / "custom_detector.md").read_text()
    files = {}
    for block in re.findall(r"```python\n(.*?)```", doc, flags=re.S):
        first = block.splitlines()[0]
        if re.fullmatch(r"# [\w/]+\.py", first):
            files[first[2:]] = block
    assert {"my_plugin/__init__.py", "my_plugin/scaled_gt.py", "my_plugin/configs/scaled_gt.py"} <= set(files)
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    for name in [m for m in sys.modules if m == "my_plugin" or m.startswith("my_plugin.")]:
        monkeypatch.delitem(sys.modules, name)
    if MODELS.get("ScaledGTProposals") is None:  # a rerun in the same process keeps the class
        cfg = Config.fromfile("my_plugin/configs/scaled_gt.py")
    else:
        cfg = Config.fromfile("my_plugin/configs/scaled_gt.py", import_custom_modules=False)
    model = MODELS.build(cfg.model)
    gt = many_boxes(10)
    bda = torch.eye(4)
    bda[0, 0] = bda[1, 1] = -1.0  # a 180 degree BEV rotation, undone by the detector
    (out,) = model.predict(batch_of([transform_boxes(gt, bda)], ["t"], bda=bda))
    assert torch.allclose(out["boxes"][:, :2], 1.05 * gt[:, :2], atol=1e-5)
    assert torch.allclose(out["boxes"][:, 2:7], gt[:, 2:7], atol=1e-5)
    assert torch.allclose(out["scores"], torch.full((10,), 0.9))


def test_shipped_config_through_the_pipeline_and_metric(synthetic_root, device, to_device):
    """The config's test pipeline feeds the detector; without noise it scores a perfect mAP."""
    from pathlib import Path

    import dort_plugin.datasets  # noqa: F401  (registers the dataset and transforms)
    import dort_plugin.evaluation  # noqa: F401  (registers the metric)
    from dort_plugin.datasets.collate import collate
    from dort_plugin.registry import DATASETS, METRICS
    from registry import Config

    cfg = Config.fromfile(str(Path(__file__).resolve().parents[2] / "configs/noisy_gt/noisy_gt_synthetic.py"))
    ds_cfg = dict(cfg.test_dataloader["dataset"])
    pipeline = [dict(t, final_dim=(112, 192)) if t["type"] == "ImageAug3D" else dict(t) for t in ds_cfg["pipeline"]]
    dataset = DATASETS.build(dict(ds_cfg, root=str(synthetic_root), info_file=None, pipeline=pipeline))
    batches = [collate([dataset[i]]) for i in range(len(dataset))]

    def evaluate(model):
        preds = []
        for batch in batches:
            for out, meta in zip(model(to_device(batch), mode="predict"), batch["metas"]):
                preds.append(dict(sample_token=meta["sample_token"], boxes=out["boxes"].cpu(),
                                  scores=out["scores"].cpu(), labels=out["labels"].cpu()))
        return METRICS.build(dict(type="NuScenesMetric")).evaluate(preds, dataset)

    exact = evaluate(MODELS.build(dict(cfg.model, **ZERO)).to(device))
    assert exact["mAP"] == pytest.approx(1.0) and exact["mATE"] < 1e-3 and exact["mAOE"] < 1e-3
    noisy = evaluate(MODELS.build(dict(cfg.model)).to(device))
    assert noisy["mAP"] < 0.9 and 0.2 < noisy["mATE"] < 2.0
