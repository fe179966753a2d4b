"""BEVDepth detector: the frustum contract, losses, a few optimisation steps, bda undone in predict."""
import math

import pytest
import torch
from tiny_bevdepth import C, tiny_batch, tiny_cfg  # pytest puts this folder on sys.path

import dort_plugin.models  # noqa: F401  (registers the components)
from dort_plugin.engine.runner import move_to_device
from dort_plugin.registry import MODELS
from dort_plugin.structures.boxes import transform_boxes


@pytest.mark.parametrize("t", [1, 2])
def test_extract_feat_follows_the_contract(t, device, to_device):
    torch.manual_seed(0)
    model = MODELS.build(tiny_cfg(t)).to(device)
    feats = model.extract_feat(to_device(tiny_batch(t)))
    assert feats["frustum"]["depth"].shape == (1, t, 2, 20, 2, 4)
    assert feats["frustum"]["context"].shape == (1, t, 2, C, 2, 4)
    assert torch.allclose(feats["frustum"]["depth"].sum(3), torch.ones(1, t, 2, 2, 4, device=device))
    assert feats["img_feats"].shape == (1, t, 2, 24, 2, 4)
    assert feats["depth_bins"] == (1.0, 21.0, 1.0) and feats["stride"] == 16
    assert feats["bev_feats"].shape == (1, 32, 32, 32)


def test_loss_terms_and_gradients_reach_the_depth_net(device, to_device):
    torch.manual_seed(0)
    model = MODELS.build(tiny_cfg(2)).to(device)
    losses = model.loss(to_device(tiny_batch(2)))
    assert set(losses) == {"loss_heatmap", "loss_bbox", "loss_depth"}
    assert all(torch.isfinite(v) and v > 0 for v in losses.values())
    sum(losses.values()).backward()
    assert model.view_transformer.depth_net.depth_conv[-1].weight.grad.abs().sum() > 0
    assert model.img_backbone.conv1.weight.grad.abs().sum() > 0


def test_a_few_steps_reduce_the_loss(device, to_device):
    torch.manual_seed(0)
    model = MODELS.build(tiny_cfg(1)).to(device).train()
    batch = to_device(tiny_batch(1))
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    history = []
    for _ in range(12):
        loss = sum(model.loss(batch).values())
        opt.zero_grad()
        loss.backward()
        opt.step()
        history.append(loss.item())
    assert history[-1] < 0.6 * history[0], history


def test_predict_undoes_bda(device, to_device):
    torch.manual_seed(0)
    model = MODELS.build(tiny_cfg(1)).to(device).eval()
    batch = tiny_batch(1)
    bda = torch.tensor([[0.0, -1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0, 0, 0, 1.0]])
    batch["bda"] = bda[None]  # rotation by 90 degrees composed with a flip
    batch = to_device(batch)
    in_bda_frame = transform_boxes(batch["gt_boxes"][0], batch["bda"][0])
    model.bbox_head.predict = lambda preds: [dict(boxes=in_bda_frame.clone(), scores=torch.ones(2, device=device),
                                                  labels=torch.tensor([0, 8], device=device))]
    out = model.predict(batch)
    assert torch.allclose(out[0]["boxes"], batch["gt_boxes"][0], atol=1e-5)
    real = MODELS.build(tiny_cfg(1)).to(device).eval()(to_device(tiny_batch(1)), mode="predict")
    assert real[0]["boxes"].shape[1] == 9 and len(real[0]["scores"]) == len(real[0]["labels"]) <= 50


def test_too_few_frames_is_a_clear_error():
    model = MODELS.build(tiny_cfg(2))
    with pytest.raises(ValueError, match="num_frames=2"):
        model.extract_feat(tiny_batch(1))


def test_runs_under_autocast(device, to_device):
    """Mixed precision (bfloat16 on the CPU, float16 on CUDA as the runner's ``amp``) keeps the
    losses finite and the geometry in float32."""
    torch.manual_seed(0)
    model = MODELS.build(tiny_cfg(1)).to(device)
    batch = to_device(tiny_batch(1))
    with torch.autocast(device.type, dtype=torch.float16 if device.type == "cuda" else torch.bfloat16):
        losses = model.loss(batch)
    assert all(torch.isfinite(v) for v in losses.values())
    sum(losses.values()).backward()


def test_bev_channels_must_match_the_frames():
    cfg = tiny_cfg(2)
    cfg["bev_backbone"]["in_channels"] = C  # forgot to double it for two frames
    with pytest.raises(ValueError, match="bev_backbone takes 8 channels.*num_frames=2"):
        MODELS.build(cfg)


def test_sample_without_boxes_trains(device, to_device):
    torch.manual_seed(0)
    model = MODELS.build(tiny_cfg(1)).to(device)
    batch = tiny_batch(1)
    batch["gt_boxes"], batch["gt_labels"] = [torch.zeros(0, 9)], [torch.zeros(0, dtype=torch.long)]
    losses = model.loss(to_device(batch))
    assert losses["loss_bbox"] == 0 and torch.isfinite(losses["loss_heatmap"]) and losses["loss_heatmap"] > 0
    sum(losses.values()).backward()


def test_checkpoints_from_before_the_bbox_head_rename_still_load():
    """``head`` became ``bbox_head``: an old state dict (``head.*`` keys) loads strictly, alone and
    inside DORT, and gives the same predictions."""
    torch.manual_seed(0)
    model = MODELS.build(tiny_cfg(2)).eval()
    old = {k.replace("bbox_head.", "head.", 1) if k.startswith("bbox_head.") else k: v
           for k, v in model.state_dict().items()}
    assert any(k.startswith("head.") for k in old) and not any(k.startswith("bbox_head.") for k in old)
    torch.manual_seed(1)
    fresh = MODELS.build(tiny_cfg(2)).eval()
    fresh.load_state_dict(old)  # strict
    batch = tiny_batch(2)
    with torch.no_grad():
        assert torch.equal(fresh.predict(batch)[0]["boxes"], model.predict(batch)[0]["boxes"])
    dort = MODELS.build(dict(type="DORT", proposal_detector=tiny_cfg(2),
                             roi_extractor=dict(type="LocalVolumeRoIExtractor", cell_size=2.0),
                             refine_head=dict(type="RecurrentRefineHead", block_channels=(8,), mlp_channels=(8, 8, 8))))
    dort_old = {k.replace("proposal_detector.bbox_head.", "proposal_detector.head.", 1): v
                for k, v in dort.state_dict().items()}
    dort.load_state_dict(dort_old)  # strict
    dort.proposal_detector.load_state_dict(old)  # what proposal_checkpoint does
    loaded = dort.proposal_detector.bbox_head.state_dict()
    assert all(torch.equal(loaded[k], v) for k, v in model.bbox_head.state_dict().items())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="AMP (float16 + GradScaler) is the runner's CUDA path")
def test_amp_steps_on_cuda_stay_finite_and_learn():
    """The runner's ``optim_wrapper.amp`` path: float16 autocast with a gradient scaler."""
    torch.manual_seed(0)
    device = torch.device("cuda")
    model = MODELS.build(tiny_cfg(2)).to(device).train()
    batch = move_to_device(tiny_batch(2), device)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    scaler = torch.amp.GradScaler("cuda")
    history = []
    for _ in range(12):
        with torch.autocast("cuda", dtype=torch.float16):
            loss = sum(model.loss(batch).values())
        opt.zero_grad()
        scaler.scale(loss).backward()
        scaler.step(opt)
        scaler.update()
        history.append(loss.item())
    assert all(math.isfinite(v) for v in history)
    assert history[-1] < 0.8 * history[0], history
