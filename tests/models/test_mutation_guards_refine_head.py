"""RecurrentRefineHead: behaviours the older tests left open (issue 22)."""
import math

import pytest
import torch

from dort_plugin.models.refine_heads import (RecurrentRefineHead, fusion_weights, laplacian_loss,
                                             sequence_laplacian_loss)
from dort_plugin.models.refine_heads.refine_net import DecoupledRefineNet
from dort_plugin.models.roi_extractors import LocalVolumeRoIExtractor
from test_local_volume import DBINS, STRIDE, box_at
from test_mutation_guards_local_volume import two_frame_scene

VX = 7  # index of vx in a (9,) box / residual


def head_with_constant_residual(residual, spatial_size=(5, 5), in_channels=3):
    """A head whose RefineNet predicts ``residual`` (9,) with log σ = 0 whatever it is shown."""
    head = RecurrentRefineHead(in_channels=in_channels, block_channels=(4,), mlp_channels=(8, 8, 8),
                               spatial_size=spatial_size)
    with torch.no_grad():
        head.net.out.bias[:9] = torch.as_tensor(residual, dtype=torch.float32)
    return head.eval()


def test_each_iteration_starts_from_the_previous_refined_boxes():
    residual = torch.tensor([0.5, -0.25, 0.1, 0.0, 0.0, 0.0, 0.05, 1.0, -0.5])
    head = head_with_constant_residual(residual)
    proposals = torch.tensor([[10.0, 2.0, 0.5, 4.0, 2.0, 1.5, 0.3, 1.0, 0.0]] * 2)
    given = []

    def extract(b):
        given.append(b.clone())
        return torch.rand(b.shape[0], 2, 3, 1, 5, 5)
    final, its = head(proposals, extract, torch.tensor([[0.0, 0.5]] * 2), torch.ones(2, 2, dtype=torch.bool))
    assert torch.equal(given[0], proposals)
    for k in (1, 2):
        assert torch.equal(given[k], its[k - 1]["refined"])     # all 9 attributes, velocity included
        assert torch.equal(its[k]["boxes"], its[k - 1]["refined"])
    # A constant residual adds up over the 3 iterations: vx went 1 -> 2 -> 3 -> 4.
    assert given[2][:, VX].tolist() == pytest.approx([3.0, 3.0])
    assert torch.allclose(final[:, :2], torch.tensor([[11.5, 1.25]] * 2))
    assert torch.allclose(final[:, VX:], torch.tensor([[4.0, -1.5]] * 2))
    assert torch.equal(final, its[-1]["refined"])


def test_the_refined_velocity_moves_the_next_iteration_past_volume():
    # The proposal says "at rest"; the head corrects vx by +4 m/s. The first iteration's past volume
    # has the object two cells behind; the second, warped by the refined 4 m/s, has it lined up
    # (the mechanism by which 'pred' motion improves over iterations).
    frustum, batch = two_frame_scene()
    ex = LocalVolumeRoIExtractor(xy_range=(-2.5, 2.5), z_range=(-0.5, 0.5), cell_size=1.0, motion="pred")
    residual = torch.zeros(9)
    residual[VX] = 4.0
    head = head_with_constant_residual(residual)
    volumes = []

    def extract(b):
        vol, _ = ex(b, torch.tensor([0]), frustum, batch, DBINS, STRIDE)
        volumes.append(vol)
        return vol
    with torch.no_grad():
        head(box_at(19.5, 0.0, 1.5), extract, batch["time_offsets"], torch.ones(1, 2, dtype=torch.bool),
             num_iters=2)
    first, second = volumes[0][0, 1, 1, 0], volumes[1][0, 1, 1, 0]     # past frame, channel 1, (Y, X)
    assert first[2, 0].item() == pytest.approx(1.0, abs=1e-5) and first[2, 2].item() == pytest.approx(0.0)
    assert second[2, 2].item() == pytest.approx(1.0, abs=1e-5)


# ---------------------------------------------------------------- the loss over iterations
def hand_laplacian(pred, log_sigma, target, mask, weights, beta):
    """Eq. 8 term by term in plain Python: sum over attributes of the mean over included entries."""
    total = 0.0
    for a in range(len(weights)):
        terms = [(math.sqrt(2) * math.exp(-s) * abs(p - t) + s) * math.exp(beta * s)
                 for p, s, t, m in zip(pred[..., a].flatten().tolist(), log_sigma[..., a].flatten().tolist(),
                                       target[..., a].flatten().tolist(), mask[..., a].flatten().tolist())
                 if m and math.isfinite(t)]
        total += weights[a] * (sum(terms) / max(len(terms), 1))
    return total


@pytest.mark.parametrize("beta", [0.0, 0.5])
def test_sequence_loss_is_the_sum_of_the_per_iteration_losses(beta):
    g = torch.Generator().manual_seed(0)
    boxes = [torch.randn(3, 2, generator=g) for _ in range(2)]
    goal = torch.tensor([[1.0, float("nan")], [0.5, 2.0], [-1.0, 0.0]])
    iterations = []
    for b in boxes:
        mask = torch.tensor([[True, False], [True, True], [False, True]])[:, :, None].expand(3, 2, 2)
        iterations.append(dict(boxes=b, residuals=torch.randn(3, 2, 2, generator=g),
                               log_sigma=torch.randn(3, 2, 2, generator=g) * 0.5, mask=mask))
    weights = [2.0, 0.5]
    loss = sequence_laplacian_loss(iterations, lambda b: goal - b, weights, beta)
    expected = sum(hand_laplacian(it["residuals"], it["log_sigma"], (goal - it["boxes"])[:, None].expand(3, 2, 2),
                                  it["mask"], weights, beta) for it in iterations)
    assert loss.item() == pytest.approx(expected, rel=1e-5)
    # The defaults: no attribute weights, beta = 0 (the paper's Eq. 8).
    plain = sum(hand_laplacian(it["residuals"], it["log_sigma"], (goal - it["boxes"])[:, None].expand(3, 2, 2),
                               it["mask"], [1.0, 1.0], 0.0) for it in iterations)
    assert sequence_laplacian_loss(iterations, lambda b: goal - b).item() == pytest.approx(plain, rel=1e-5)
    assert sequence_laplacian_loss([], lambda b: goal - b) == 0


def test_laplacian_loss_respects_mask_weights_and_the_per_attribute_mean():
    pred = torch.tensor([[1.0, 0.0], [3.0, 1.0], [0.0, 0.0]])
    target = torch.zeros(3, 2)
    log_sigma = torch.zeros(3, 2)
    mask = torch.tensor([[True, True], [True, False], [False, False]])
    # attribute 0: mean of sqrt2 * 1 and sqrt2 * 3 over 2 entries; attribute 1: sqrt2 * 0 over 1.
    assert laplacian_loss(pred, log_sigma, target, mask).item() == pytest.approx(2 * math.sqrt(2))
    assert laplacian_loss(pred, log_sigma, target, mask, weights=[0.5, 3.0]).item() == pytest.approx(math.sqrt(2))
    # Nothing included: zero, not NaN.
    assert laplacian_loss(pred, log_sigma, target, torch.zeros(3, 2, dtype=torch.bool)).item() == 0.0


@pytest.mark.parametrize("weights, beta", [(None, 0.0), ([2.0, 1, 1, 1, 1, 1, 1, 1, 1], 0.5)])
def test_head_loss_uses_only_matched_rows_and_valid_frames(weights, beta):
    head = RecurrentRefineHead(in_channels=3, block_channels=(4,), mlp_channels=(8, 8, 8), spatial_size=(5, 5),
                               loss_weights=weights, loss_beta=beta)
    g = torch.Generator().manual_seed(1)
    boxes = torch.tensor([[10.0, 2.0, 0.5, 4.0, 2.0, 1.5, 0.3, 1.0, 0.0]] * 3)
    targets = boxes.clone()
    targets[:, 0] += torch.tensor([1.0, 100.0, -0.5])      # row 1 is not matched: must not count
    matched = torch.tensor([True, False, True])
    mask = torch.tensor([[True, False]] * 3)[..., None].expand(3, 2, 9)   # the past frame is invalid
    iterations = [dict(boxes=boxes, residuals=torch.randn(3, 2, 9, generator=g),
                       log_sigma=torch.randn(3, 2, 9, generator=g) * 0.3, mask=mask) for _ in range(2)]
    loss = head.loss(iterations, targets, matched)["loss_refine"]
    # Only rows 0 and 2, frame 0; the coder's target residual is (targets - boxes) in x, 0 elsewhere.
    rows = [0, 2]
    expected = sum(hand_laplacian(it["residuals"][rows, :1], it["log_sigma"][rows, :1],
                                  (targets - boxes)[rows, None], torch.ones(2, 1, 9, dtype=torch.bool),
                                  weights or [1.0] * 9, beta) for it in iterations)
    assert loss.item() == pytest.approx(expected, rel=1e-5)


def test_head_loss_without_matches_is_a_connected_zero():
    head = head_with_constant_residual(torch.zeros(9))
    residuals = torch.randn(2, 2, 9, requires_grad=True)
    iterations = [dict(boxes=torch.zeros(2, 9), residuals=residuals, log_sigma=torch.zeros(2, 2, 9),
                       mask=torch.ones(2, 2, 9, dtype=torch.bool))]
    none = head.loss(iterations, torch.zeros(2, 9), torch.zeros(2, dtype=torch.bool))["loss_refine"]
    assert none.item() == 0.0
    none.backward()                                        # connected, but teaches nothing
    assert torch.equal(residuals.grad, torch.zeros(2, 2, 9))
    # A batch without proposals: no iterations at all, still a tensor.
    empty = head.loss([], torch.zeros(0, 9), torch.zeros(0, dtype=torch.bool))["loss_refine"]
    assert isinstance(empty, torch.Tensor) and empty.item() == 0.0


# ---------------------------------------------------------------- fusion and nets
def test_unknown_fusion_mode_is_a_clear_error():
    with pytest.raises(ValueError, match=r"fusion mode must be one of \('softmax_neg_sigma'"):
        fusion_weights(torch.zeros(1, 2, 1), torch.ones(1, 2, dtype=torch.bool), "mean")


def test_decoupled_net_describes_its_groups_and_keeps_no_derived_state():
    net = DecoupledRefineNet(5, ((7, 8), (0, 1, 2, 3, 4, 5, 6)), block_channels=(4,), mlp_channels=(8, 8, 8),
                             spatial_size=(3, 3))
    assert net.groups == [(7, 8), (0, 1, 2, 3, 4, 5, 6)] and net.code_size == 9
    # The column order follows from the config: checkpoints hold only the two nets' weights.
    assert not [k for k in net.state_dict() if not k.startswith("nets.")]
    with pytest.raises(ValueError, match=r"the 9 attributes 0\.\.8, each exactly once"):
        DecoupledRefineNet(5, ((0, 1),), spatial_size=(3, 3))
