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
