"""ProposalJitter (DORT's training-proposal augmentation): its statistics, and DORT refining the
jittered boxes with new noise every step, the same noise for the same seed."""
import math

import pytest
import torch
from test_dort import dort_cfg  # pytest puts this folder on sys.path
from tiny_bevdepth import tiny_batch

import dort_plugin.models  # noqa: F401  (registers the components)
from dort_plugin.registry import MODELS, TASK_UTILS


def test_jitter_has_the_configured_spread_per_attribute(device):
    jitter = TASK_UTILS.build(dict(type="ProposalJitter", center_std=0.3, z_std=0.1, size_rel_std=0.05,
                                   yaw_std=0.2, velocity_std=1.0))
    boxes = torch.tensor([[10.0, -5.0, 1.0, 4.0, 2.0, 1.5, 3.1, 2.0, 0.0]], device=device).repeat(20000, 1)
    torch.manual_seed(0)
    out = jitter(boxes)
    delta = out - boxes
    # Position and velocity: zero-mean Gaussian steps of the configured std (SE of a std ~0.5 %).
    for col, std in ((0, 0.3), (1, 0.3), (2, 0.1), (7, 1.0), (8, 1.0)):
        assert abs(delta[:, col].mean().item()) < 4 * std / math.sqrt(len(boxes))
        assert delta[:, col].std().item() == pytest.approx(std, rel=0.03)
    # Size: log-normal, so always positive, log-ratio of std 0.05.
    ratio = out[:, 3:6] / boxes[:, 3:6]
    assert bool((ratio > 0).all())
    assert ratio.log().std(dim=0).tolist() == pytest.approx([0.05] * 3, rel=0.03)
    # Yaw: 3.1 + N(0, 0.2) passes pi for P(Z > 0.0416 / 0.2) = 0.418 of the boxes, wrapped into [-pi, pi).
    assert bool((out[:, 6] >= -math.pi).all() and (out[:, 6] < math.pi).all())
    wrapped = torch.remainder(out[:, 6] - 3.1 + math.pi, 2 * math.pi) - math.pi
    assert wrapped.std().item() == pytest.approx(0.2, rel=0.03)
    assert (out[:, 6] < 0).float().mean().item() == pytest.approx(0.418, abs=0.015)


def test_zero_jitter_is_the_identity_and_negative_std_is_refused():
    boxes = torch.randn(5, 9).abs() + 0.5
    assert torch.allclose(TASK_UTILS.build(dict(type="ProposalJitter"))(boxes), boxes)
    with pytest.raises(ValueError, match="velocity_std"):
        TASK_UTILS.build(dict(type="ProposalJitter", velocity_std=-1.0))


def test_dort_refines_jittered_matched_proposals_new_each_step_same_for_a_seed():
    torch.manual_seed(0)
    model = MODELS.build(dort_cfg(source="noisy_gt", proposal_jitter=dict(
        type="ProposalJitter", center_std=0.5, velocity_std=1.0))).train()
    batch = tiny_batch(2)
    feats = model.extract_feat(batch)
    props = model.get_proposals(batch, feats, training=True)
    boxes, labels, batch_idx, _ = model.select_proposals(props)
    _, matched = model.assign_targets(boxes, labels, batch_idx, batch)
    assert bool(matched.any())
    seen = []
    original = model.refine_head.forward
    model.refine_head.forward = lambda b, *a, **k: (seen.append(b.clone()), original(b, *a, **k))[1]
    torch.manual_seed(1)
    first = model.loss(batch, feats)["loss_refine"]
    second = model.loss(batch, feats)["loss_refine"]
    torch.manual_seed(1)
    again = model.loss(batch, feats)["loss_refine"]
    start = boxes[matched]
    step = seen[0] - start
    assert step[:, :2].abs().max() > 0.05 and step[:, 7:].abs().max() > 0.05  # centre and velocity move
    assert torch.equal(step[:, 2:7], torch.zeros_like(step[:, 2:7]))  # the rest, at std 0, does not
    assert not torch.equal(seen[0], seen[1])  # new noise every step
    assert torch.equal(seen[0], seen[2]) and torch.equal(first, again)  # the same seed, the same noise
    assert not torch.equal(first, second)


def test_target_velocity_replaces_the_configured_share_with_noise_of_the_configured_spread(device):
    jitter = TASK_UTILS.build(dict(type="ProposalJitter", target_velocity_prob=0.3, target_velocity_std=0.5))
    boxes = torch.tensor([[10.0, -5.0, 1.0, 4.0, 2.0, 1.5, 0.3, 0.0, 0.0]], device=device).repeat(20000, 1)
    targets = boxes.clone()
    targets[:, 7:] = torch.tensor([8.0, -3.0], device=device)
    torch.manual_seed(0)
    out = jitter(boxes, targets)
    assert torch.equal(out[:, :7], boxes[:, :7])  # only the velocity changes
    replaced = (out[:, 7:] != 0).all(dim=1)
    assert bool((replaced | (out[:, 7:] == 0).all(dim=1)).all())  # each box keeps both or neither
    # A share of 0.3 (binomial SE 0.0032), around the target's velocity with std 0.5 per axis.
    assert replaced.float().mean().item() == pytest.approx(0.3, abs=0.013)
    delta = out[replaced, 7:] - targets[replaced, 7:]
    assert delta.mean(dim=0).abs().max().item() < 4 * 0.5 / math.sqrt(int(replaced.sum()))
    assert delta.std(dim=0).tolist() == pytest.approx([0.5, 0.5], rel=0.04)


def test_target_velocity_needs_the_targets_and_a_probability():
    boxes = torch.zeros(3, 9)
    with pytest.raises(ValueError, match="needs the matched targets"):
        TASK_UTILS.build(dict(type="ProposalJitter", target_velocity_prob=0.5))(boxes)
    with pytest.raises(ValueError, match="target_velocity_prob"):
        TASK_UTILS.build(dict(type="ProposalJitter", target_velocity_prob=1.5))
    # Off (the default), the targets are not needed and nothing extra is drawn: the same noise as before.
    torch.manual_seed(3)
    plain = TASK_UTILS.build(dict(type="ProposalJitter", center_std=1.0))(boxes)
    torch.manual_seed(3)
    assert torch.equal(TASK_UTILS.build(dict(type="ProposalJitter", center_std=1.0))(boxes, boxes + 1), plain)


def test_dort_refines_matched_proposals_with_their_targets_velocity():
    torch.manual_seed(0)
    model = MODELS.build(dort_cfg(source="noisy_gt", proposal_jitter=dict(
        type="ProposalJitter", target_velocity_prob=1.0))).train()
    batch = tiny_batch(2)
    feats = model.extract_feat(batch)
    assigned, seen = [], []
    assign, forward = model.assign_targets, model.refine_head.forward
    model.assign_targets = lambda b, *a: (assigned.append((b.clone(), *assign(b, *a))), assigned[-1][1:])[1]
    model.refine_head.forward = lambda b, *a, **k: (seen.append(b.clone()), forward(b, *a, **k))[1]
    model.loss(batch, feats)
    proposals, targets, matched = assigned[0]
    assert bool(matched.any())
    # At std 0 the refined boxes are the matched proposals with their targets' velocity exactly.
    assert torch.equal(seen[0][:, :7], proposals[matched, :7])
    assert torch.equal(seen[0][:, 7:], targets[matched, 7:])
    assert not torch.equal(proposals[matched, 7:], targets[matched, 7:])
