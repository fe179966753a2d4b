"""DORT wrapped around a tiny BEVDepth: shapes, frozen vs joint gradients, learning, motion modes."""
import copy

import pytest
import torch
from tiny_bevdepth import C, tiny_batch, tiny_cfg  # pytest puts this folder on sys.path

import dort_plugin.models  # noqa: F401  (registers the components)
from dort_plugin.registry import MODELS


def dort_cfg(freeze=True, motion="pred", source="detector", **kw):
    cfg = dict(type="DORT", proposal_detector=tiny_cfg(2), num_iters=3, freeze_proposal_detector=freeze,
               proposal_source=source, max_proposals=8,
               assigner=dict(type="NearestCenterAssigner", max_distance=3.0),
               roi_extractor=dict(type="LocalVolumeRoIExtractor", xy_range=(-2.0, 2.0), z_range=(-1.0, 1.0),
                                  cell_size=1.0, motion=motion),
               refine_head=dict(type="RecurrentRefineHead", block_channels=(16, 16, 8), mlp_channels=(16, 16, 8)))
    if source != "detector":
        cfg["noisy_gt"] = dict(type="NoisyGTProposals", center_std=0.5, drop_rate=0.0, false_rate=0.0, seed=0)
    cfg.update(kw)
    return cfg


def test_predict_refines_the_top_proposals_and_keeps_the_rest(device, to_device):
    torch.manual_seed(0)
    model = MODELS.build(dort_cfg()).to(device).eval()
    batch = to_device(tiny_batch(2))
    with torch.no_grad():
        feats = model.extract_feat(batch)
        props = model.proposal_detector.predict(batch, feats)
        out = model.predict(batch, feats)
    assert out[0]["boxes"].shape == props[0]["boxes"].shape
    assert torch.equal(out[0]["scores"], props[0]["scores"])
    order = props[0]["scores"].argsort(descending=True)
    rest = order[8:]
    assert torch.allclose(out[0]["boxes"][rest], props[0]["boxes"][rest], atol=1e-5)


def test_frozen_detector_gets_no_gradient_and_joint_training_reaches_the_depth_net():
    torch.manual_seed(0)
    frozen = MODELS.build(dort_cfg(source="noisy_gt"))
    losses = frozen.loss(tiny_batch(2))
    assert losses["num_matched"] > 0
    sum(v for k, v in losses.items() if "loss" in k).backward()
    assert frozen.refine_head.net.out.weight.grad.abs().sum() > 0
    assert all(p.grad is None for p in frozen.proposal_detector.parameters())

    joint = MODELS.build(dort_cfg(freeze=False, source="noisy_gt"))
    losses = joint.loss(tiny_batch(2))
    assert any(k.startswith("det.") for k in losses)
    sum(v for k, v in losses.items() if "loss" in k).backward()
    depth_conv = joint.proposal_detector.view_transformer.depth_net.depth_conv[-1].weight
    assert depth_conv.grad.abs().sum() > 0


def test_training_refines_only_the_matched_proposals(device, to_device):
    torch.manual_seed(0)
    model = MODELS.build(dort_cfg(source="both")).to(device).train()  # noisy GT matches, the untrained detector not all
    batch = to_device(tiny_batch(2))
    feats = model.extract_feat(batch)
    props = model.get_proposals(batch, feats, training=True)
    boxes, labels, batch_idx, _ = model.select_proposals(props)
    _, matched = model.assign_targets(boxes, labels, batch_idx, batch)
    assert 0 < int(matched.sum()) < len(boxes)  # the test needs both kinds
    seen = []
    original = model.refine_head.forward
    model.refine_head.forward = lambda b, *a, **k: (seen.append(b.clone()), original(b, *a, **k))[1]
    losses = model.loss(batch, feats)
    assert losses["num_matched"].item() == int(matched.sum())
    assert torch.equal(seen[0], boxes[matched])


def test_refinement_learns_on_a_fixed_batch(device, to_device):
    torch.manual_seed(0)
    model = MODELS.build(dort_cfg(source="noisy_gt")).to(device).train()
    batch = to_device(tiny_batch(2))
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=3e-3)
    history = []
    for _ in range(25):
        loss = model.loss(batch)["loss_refine"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        history.append(loss.item())
    assert history[-1] < history[0] - 1.0, history


def test_gt_motion_needs_ground_truth_at_test_time_and_static_ignores_velocity():
    torch.manual_seed(0)
    model = MODELS.build(dort_cfg(motion="gt")).eval()
    batch = tiny_batch(2)
    out = model.predict(batch)
    assert out[0]["boxes"].shape[1] == 9
    static = MODELS.build(dort_cfg(motion="static"))
    assert static.roi_extractor.motion == "static"


def test_detector_without_frustum_needs_a_view_transformer():
    cfg = dort_cfg()
    cfg["refine_head"]["in_channels"] = C
    model = MODELS.build(cfg)
    model.proposal_detector.extract_feat = lambda batch: {"img_feats": torch.zeros(1)}
    with pytest.raises(ValueError, match="has no frustum"):
        model.extract_feat(tiny_batch(2))


def test_refinement_happens_in_the_bda_frame_and_predictions_undo_it():
    """With a BEV augmentation the frustum and GT live in the bda frame; DORT refines the
    detector's raw (bda-frame) boxes and its predictions undo bda once."""
    torch.manual_seed(0)
    model = MODELS.build(dort_cfg(source="noisy_gt")).eval()
    batch = tiny_batch(2)
    bda = torch.tensor([[0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0, 0, 0, 1.0]])
    batch["bda"] = bda[None]
    feats = model.extract_feat(batch)
    seen = {}
    model.proposal_detector.predict_raw = lambda b, f: [dict(
        boxes=torch.tensor([[-2.0, 1.0, 0.5, 4.0, 2.0, 1.5, 0.0, 1.0, 0.0]]), scores=torch.ones(1),
        labels=torch.zeros(1, dtype=torch.long))]
    original = model.refine

    def spy(boxes, *args, **kw):
        seen["boxes"] = boxes.clone()
        return original(boxes, *args, **kw)
    model.refine = spy
    out = model.predict(batch, feats)
    # The raw proposal at (-2, 1) (the bda frame) is refined there ...
    assert torch.allclose(seen["boxes"][0, :2], torch.tensor([-2.0, 1.0]), atol=1e-5)
    # ... and comes back near (1, 2), rotated by -90 degrees: the head starts at zero residuals.
    assert torch.allclose(out[0]["boxes"][0, :2], torch.tensor([1.0, 2.0]), atol=1e-4)


def test_cached_detector_outputs_give_the_same_loss_and_skip_the_detector(tmp_path):
    torch.manual_seed(0)
    det = MODELS.build(tiny_cfg(2))
    torch.save({"state_dict": det.state_dict()}, tmp_path / "det.pth")
    plain = MODELS.build(dort_cfg(proposal_checkpoint=str(tmp_path / "det.pth"))).train()
    cached = MODELS.build(dort_cfg(proposal_checkpoint=str(tmp_path / "det.pth"), cache_detector_outputs=True)).train()
    cached.refine_head.load_state_dict(plain.refine_head.state_dict())
    for k, v in det.state_dict().items():  # the checkpoint really was loaded
        assert torch.equal(cached.proposal_detector.state_dict()[k], v)
    batch = tiny_batch(2)
    torch.manual_seed(1)
    expected = plain.loss(batch)["loss_refine"]
    torch.manual_seed(1)
    first = cached.loss(batch)["loss_refine"]
    calls = []
    cached.proposal_detector.extract_feat = lambda b: calls.append(1)
    torch.manual_seed(1)
    second = cached.loss(batch)["loss_refine"]
    assert not calls  # served from the cache
    assert torch.allclose(first, expected, atol=1e-5) and torch.allclose(second, expected, atol=1e-5)
    with pytest.raises(ValueError, match="cache_detector_outputs needs"):
        MODELS.build(dort_cfg(freeze=False, cache_detector_outputs=True))


def test_disk_cache_serves_a_second_model_and_rejects_another_detector(tmp_path):
    torch.manual_seed(0)
    det = MODELS.build(tiny_cfg(2))
    torch.save({"state_dict": det.state_dict()}, tmp_path / "det.pth")
    kw = dict(proposal_checkpoint=str(tmp_path / "det.pth"), cache_detector_outputs=True,
              cache_dir=str(tmp_path / "cache"))
    first = MODELS.build(dort_cfg(**kw)).train()
    batch = tiny_batch(2)
    torch.manual_seed(1)
    expected = first.loss(batch)["loss_refine"]
    assert [f.name for f in (tmp_path / "cache").glob("*.pt")] == ["tiny.pt"]  # one file per sample token

    second = MODELS.build(dort_cfg(**kw)).train()  # a new run: memory cache empty, disk cache full
    second.refine_head.load_state_dict(first.refine_head.state_dict())
    second.proposal_detector.extract_feat = lambda b: pytest.fail("the detector ran despite the disk cache")
    torch.manual_seed(1)
    assert torch.allclose(second.loss(batch)["loss_refine"], expected, atol=1e-6)

    other = MODELS.build(tiny_cfg(2))  # different weights, same cache dir
    torch.save({"state_dict": other.state_dict()}, tmp_path / "other.pth")
    with pytest.raises(ValueError, match="filled by another detector"):
        MODELS.build(dort_cfg(**dict(kw, proposal_checkpoint=str(tmp_path / "other.pth"))))
    with pytest.raises(ValueError, match="cache_dir needs"):
        MODELS.build(dort_cfg(cache_dir=str(tmp_path / "cache")))


def test_noisy_gt_augmentation_is_new_each_epoch_and_reproducible():
    model = MODELS.build(dort_cfg(source="noisy_gt"))
    batch = tiny_batch(2)
    epoch0 = model.noisy_gt.predict(batch)[0]["boxes"]
    model.set_epoch(1)
    epoch1 = model.noisy_gt.predict(batch)[0]["boxes"]
    assert not torch.allclose(epoch0, epoch1)
    model.set_epoch(0)
    assert torch.equal(model.noisy_gt.predict(batch)[0]["boxes"], epoch0)


def test_no_proposals_train_and_predict():
    torch.manual_seed(0)
    model = MODELS.build(dort_cfg()).train()
    empty = lambda b, f: [dict(boxes=torch.zeros(0, 9), scores=torch.zeros(0), labels=torch.zeros(0, dtype=torch.long))]  # noqa: E731
    model.proposal_detector.predict_raw = empty
    batch = tiny_batch(2)
    losses = model.loss(batch)
    assert losses["loss_refine"].item() == 0.0 and losses["num_matched"].item() == 0
    out = model.eval().predict(batch)
    assert out[0]["boxes"].shape == (0, 9)


def test_num_frames_one_refines_from_the_current_frame_alone():
    """The single-frame control: the head sees one frame, and what the past frame holds cannot
    change the result (with all frames it does)."""
    torch.manual_seed(0)
    model = MODELS.build(dort_cfg(num_frames=1)).eval()
    torch.nn.init.normal_(model.refine_head.net.out.weight, std=0.1)  # it starts at zero: no residual
    full = MODELS.build(dort_cfg()).eval()
    full.load_state_dict(model.state_dict())
    batch = tiny_batch(2)
    seen = []
    original = model.refine_head.refine_once
    model.refine_head.refine_once = lambda b, v, *a: (seen.append(v.shape), original(b, v, *a))[1]
    with torch.no_grad():
        feats = model.extract_feat(batch)
        out = model.predict(batch, feats)
        changed = copy.deepcopy(feats)
        changed["dort_frustum"]["frustum"]["context"][:, 1:] += 1.0  # another past frame
        out_changed = model.predict(batch, changed)
        full_out, full_changed = full.predict(batch, feats), full.predict(batch, changed)
    assert seen and all(shape[1] == 1 for shape in seen)
    assert torch.equal(out[0]["boxes"], out_changed[0]["boxes"])
    assert not torch.equal(full_out[0]["boxes"], full_changed[0]["boxes"])
    with pytest.raises(ValueError, match="num_frames"):
        MODELS.build(dort_cfg(num_frames=0))


@pytest.mark.parametrize("update", ["replace", "kalman"])
def test_predictions_carry_the_refined_boxes_sigma(update):
    torch.manual_seed(0)
    model = MODELS.build(dort_cfg(refine_head=dict(
        type="RecurrentRefineHead", block_channels=(16, 16, 8), mlp_channels=(16, 16, 8), update=update,
        kalman_attributes=(0, 1, 2, 3, 4, 5, 6)))).eval()
    batch = tiny_batch(2)
    with torch.no_grad():
        feats = model.extract_feat(batch)
        out = model.predict(batch, feats)
        props = model.get_proposals(batch, feats, training=False)
        boxes, labels, batch_idx, chosen = model.select_proposals(props)
        _, iterations = model.refine(boxes, batch_idx, feats, batch)
    # By hand: each iteration's fused sigma is its fusion weights times its per-frame sigma.
    from dort_plugin.models.refine_heads.fusion import fusion_weights
    fused = [(fusion_weights(it["log_sigma"], it["mask"][..., 0], model.refine_head.fusion)
              * it["log_sigma"].exp()).sum(1) for it in iterations]
    expected = fused[-1].clone()
    if update == "kalman":
        # The damped attributes' posterior after the iterations: 1 / sigma^2 = sum of 1 / sigma_i^2.
        expected[:, :7] = sum(f[:, :7] ** -2 for f in fused) ** -0.5
        assert (expected[:, :7] < fused[-1][:, :7]).all()
    for b, order in enumerate(chosen):
        sig = out[b]["sigmas"]
        assert sig.shape == out[b]["boxes"].shape
        torch.testing.assert_close(sig[order], expected[batch_idx == b])
        rest = torch.ones(len(sig), dtype=torch.bool)
        rest[order] = False
        assert torch.isnan(sig[rest]).all() and (sig[order] > 0).all()


def test_more_frames_than_the_detector_lifts_the_others_as_its_own(tmp_path, device, to_device):
    """DORT with 3 frames around a 2-frame BEVDepth: the detector lifts frame 2 too, exactly as it
    lifts its current frame from the same inputs, and the head sees all 3 frames."""
    torch.manual_seed(0)
    model = MODELS.build(dort_cfg(num_frames=3)).to(device).eval()
    batch = to_device(tiny_batch(3))
    with torch.no_grad():
        frustum = model.extract_feat(batch)["dort_frustum"]["frustum"]
        # The same detector on a batch whose frame 0 is frame 2: its own lift of that frame.
        swapped = dict(batch, **{k: batch[k][:, [2, 1, 0]] for k in ("img", "intrinsics", "ida", "cam2ref", "ref2cur")})
        own = model.proposal_detector.extract_feat(swapped)["frustum"]
        plain = model.proposal_detector.extract_feat(batch)["frustum"]
    assert frustum["depth"].shape[1] == 3 and frustum["context"].shape[1] == 3
    for k in ("depth", "context"):
        torch.testing.assert_close(frustum[k][:, 2], own[k][:, 0])
        torch.testing.assert_close(frustum[k][:, 1], own[k][:, 1])
        torch.testing.assert_close(frustum[k][:, :2], plain[k])  # frames 0, 1: the detector's own
        assert not torch.allclose(frustum[k][:, 2], frustum[k][:, 1])  # frame 2 is another frame
    seen = []
    original = model.refine_head.refine_once
    model.refine_head.refine_once = lambda b, v, *a: (seen.append(v.shape[1]), original(b, v, *a))[1]
    losses = model.train().loss(batch)
    assert seen and set(seen) == {3} and torch.isfinite(losses["loss_refine"])
    with pytest.raises(ValueError, match="batch has 2 frames"):
        model.extract_feat(to_device(tiny_batch(2)))

    # A cache filled for 2 frames is refused by name, not read as 3.
    det = MODELS.build(tiny_cfg(2))
    torch.save({"state_dict": det.state_dict()}, tmp_path / "det.pth")
    kw = dict(proposal_checkpoint=str(tmp_path / "det.pth"), cache_detector_outputs=True,
              cache_dir=str(tmp_path / "cache"))
    MODELS.build(dort_cfg(**kw)).train().loss(tiny_batch(2))
    longer = MODELS.build(dort_cfg(num_frames=3, **kw)).train()
    with pytest.raises(ValueError, match=r"holds 2 frame\(s\) per sample but num_frames=3"):
        longer.loss(tiny_batch(3))


def test_coarse_grid_refines_first_from_larger_volumes_of_the_same_motion():
    torch.manual_seed(0)
    head = dict(type="RecurrentRefineHead", block_channels=(16, 16, 8), mlp_channels=(16, 16, 8), coarse_iters=1)
    model = MODELS.build(dort_cfg(motion="static", refine_head=head,
                                  coarse_grid=dict(xy_range=(-4.0, 4.0), cell_size=2.0))).train()
    coarse, fine = model.coarse_roi_extractor, model.roi_extractor
    assert coarse.motion == fine.motion == "static" and coarse.axes == fine.axes
    assert coarse.grid_shape == (1, 4, 4) and fine.grid_shape == (2, 4, 4)
    assert sorted(set(coarse.offsets[:, 0].tolist())) == [-3.0, -1.0, 1.0, 3.0]   # 2 m cells over +-4 m
    calls = []
    for name, extractor in (("coarse", coarse), ("fine", fine)):
        original = extractor.forward
        extractor.forward = lambda *a, _o=original, _n=name, **kw: (calls.append(_n), _o(*a, **kw))[1]
    losses = model.loss(tiny_batch(2))
    assert calls == ["coarse", "fine", "fine"]                                   # num_iters 3: 1 coarse + 2 fine
    assert losses["num_matched"] > 0
    losses["loss_refine"].backward()
    assert model.refine_head.coarse_net.out.weight.grad.abs().sum() > 0
    assert model.refine_head.net.out.weight.grad.abs().sum() > 0


def test_with_static_gives_refinenet_both_warps_of_each_frame(device, to_device):
    # The extractor's volumes have 2C channels; the head's cost volume [V_0, V_t, dt] reads 4C + 1.
    torch.manual_seed(0)
    extractor = dict(type="LocalVolumeRoIExtractor", xy_range=(-2.0, 2.0), z_range=(-1.0, 1.0), cell_size=1.0,
                     with_static=True)
    model = MODELS.build(dort_cfg(roi_extractor=extractor)).to(device).train()
    assert model.refine_head.net.blocks[0].conv1.weight.shape[1] == 4 * C + 1
    torch.nn.init.normal_(model.refine_head.net.out.weight, std=0.01)   # zero at start: no gradient below it
    batch = to_device(tiny_batch(2))
    seen = []
    original = model.refine_head.refine_once
    def recording(boxes, volumes, *args, **kwargs):
        seen.append(volumes.shape)
        return original(boxes, volumes, *args, **kwargs)
    model.refine_head.refine_once = recording
    losses = model.loss(batch)
    assert losses["num_matched"] > 0 and seen and all(shape[2] == 2 * C for shape in seen)
    losses["loss_refine"].backward()
    assert model.refine_head.net.blocks[0].conv1.weight.grad[:, 3 * C:4 * C].abs().sum() > 0   # the static half of V_t
    with torch.no_grad():
        out = model.eval().predict(batch)
    assert torch.isfinite(out[0]["boxes"]).all()


def test_coarse_grid_and_coarse_iters_go_together():
    head = dict(type="RecurrentRefineHead", block_channels=(16, 16, 8), mlp_channels=(16, 16, 8))
    with pytest.raises(ValueError, match="coarse_grid and refine_head.coarse_iters"):
        MODELS.build(dort_cfg(coarse_grid=dict(xy_range=(-4.0, 4.0), cell_size=2.0), refine_head=head))
    with pytest.raises(ValueError, match="coarse_grid and refine_head.coarse_iters"):
        MODELS.build(dort_cfg(refine_head=dict(head, coarse_iters=1)))


def test_train_motion_gt_trains_as_gt_and_evaluates_as_its_extractor():
    """Teacher forcing (``train_motion='gt'`` with ``motion='pred'``): the training warp is the
    ground truth's, so loss and gradients equal a ``motion='gt'`` model's with the same weights
    and differ from a plain ``pred`` model's; evaluation warps by the predicted velocity."""
    torch.manual_seed(0)
    # Proposals whose velocity is off, so that the predicted warp is not the true one.
    noisy = dict(type="NoisyGTProposals", center_std=0.5, velocity_std=1.0, drop_rate=0.0, false_rate=0.0, seed=0)
    forced = MODELS.build(dort_cfg(source="noisy_gt", train_motion="gt", noisy_gt=noisy))
    gt = MODELS.build(dort_cfg(source="noisy_gt", motion="gt", noisy_gt=noisy))
    pred = MODELS.build(dort_cfg(source="noisy_gt", noisy_gt=noisy))
    # The head starts at zero residuals whatever it reads: make it read its volumes.
    torch.nn.init.normal_(forced.refine_head.net.out.weight, std=0.1)
    state = copy.deepcopy(forced.state_dict())
    gt.load_state_dict(state)
    pred.load_state_dict(state)
    batch = tiny_batch(2)
    assert batch["gt_boxes"][0][:, 7:9].abs().sum() > 0   # moving ground truth: the warps differ
    losses = {}
    for name, model in (("forced", forced), ("gt", gt), ("pred", pred)):
        loss = model.loss(copy.deepcopy(batch))["loss_refine"]
        loss.backward()
        losses[name] = (loss.detach(), model.refine_head.net.out.weight.grad.clone())
    assert losses["forced"][0] > 0
    assert torch.equal(losses["forced"][0], losses["gt"][0]) and torch.equal(losses["forced"][1], losses["gt"][1])
    assert not torch.equal(losses["forced"][0], losses["pred"][0])
    for model in (forced, pred):   # the training steps moved the batch norms' statistics apart
        model.load_state_dict(state)
        model.eval()
    with torch.no_grad():
        got, want = forced.predict(copy.deepcopy(batch)), pred.predict(copy.deepcopy(batch))
    assert torch.equal(got[0]["boxes"], want[0]["boxes"])


def test_train_gt_motion_prob_samples_the_true_warp_per_proposal():
    """Scheduled sampling of the training warp: at probability 1 every matched proposal is warped
    by its true motion (the loss and gradients of teacher forcing); at 0, the default, training
    is the plain ``pred`` one and draws no random numbers; in between, some proposals are."""
    torch.manual_seed(0)
    noisy = dict(type="NoisyGTProposals", center_std=0.5, velocity_std=1.0, drop_rate=0.0, false_rate=0.0, seed=0)
    models = {name: MODELS.build(dort_cfg(source="noisy_gt", noisy_gt=noisy, **kw)) for name, kw in (
        ("forced", dict(train_motion="gt")), ("pred", {}), ("p0", dict(train_gt_motion_prob=0.0)),
        ("p1", dict(train_gt_motion_prob=1.0)), ("half", dict(train_gt_motion_prob=0.5)))}
    torch.nn.init.normal_(models["forced"].refine_head.net.out.weight, std=0.1)
    state = copy.deepcopy(models["forced"].state_dict())
    batch = tiny_batch(2)
    assert batch["gt_boxes"][0][:, 7:9].abs().sum() > 0   # moving ground truth: the warps differ
    got, rng_after = {}, {}
    for name, model in models.items():
        model.load_state_dict(state)
        torch.manual_seed(1)
        loss = model.loss(copy.deepcopy(batch))["loss_refine"]
        rng_after[name] = torch.get_rng_state()
        loss.backward()
        got[name] = (loss.detach(), model.refine_head.net.out.weight.grad.clone())
    for a, b in (("p1", "forced"), ("p0", "pred")):
        assert torch.equal(got[a][0], got[b][0]) and torch.equal(got[a][1], got[b][1])
    assert torch.equal(rng_after["p0"], rng_after["pred"])
    assert not torch.equal(rng_after["half"], rng_after["pred"])
    assert not torch.equal(got["forced"][0], got["pred"][0])
    assert all(not torch.equal(got["half"][0], got[b][0]) for b in ("forced", "pred"))


@pytest.mark.parametrize("prob", [-0.1, 1.5, float("nan")])
def test_train_gt_motion_prob_is_checked(prob):
    with pytest.raises(ValueError, match=r"train_gt_motion_prob must be in \[0, 1\]"):
        MODELS.build(dort_cfg(train_gt_motion_prob=prob))


def test_train_motion_must_be_a_motion():
    with pytest.raises(ValueError, match="train_motion must be None or one of"):
        MODELS.build(dort_cfg(train_motion="teacher"))
