"""RecurrentRefineHead: behaviours the older tests left open (issue 22)."""
import math

import pytest
import torch
from test_local_volume import DBINS, STRIDE, box_at
from test_mutation_guards_local_volume import two_frame_scene
from test_refine_head import tiny_head

from dort_plugin.models.coders import BoxResidualCoder
from dort_plugin.models.refine_heads import RecurrentRefineHead, fusion_weights
from dort_plugin.models.refine_heads.refine_net import DecoupledRefineNet, RefineNet, ResidualBlock
from dort_plugin.models.roi_extractors import LocalVolumeRoIExtractor
from dort_plugin.registry import MODELS


def laplacian_loss(pred, log_sigma, target, mask=None, weights=None, beta=0.0):
    """The registered loss, built from its config as the head builds it (on the inputs' device)."""
    return MODELS.build(dict(type="LaplacianLoss", beta=beta, attribute_weights=weights)).to(pred.device)(
        pred, log_sigma, target, mask)


def loss_cfg(weights=None, beta=0.0):
    return dict(type="LaplacianLoss", beta=beta, attribute_weights=weights)

VX = 7  # index of vx in a (9,) box / residual


def head_with_constant_residual(residual, spatial_size=(5, 5), in_channels=3, device="cpu"):
    """A head (on ``device``) whose RefineNet predicts ``residual`` (9,) with log σ = 0 whatever it is shown."""
    head = RecurrentRefineHead(in_channels=in_channels, block_channels=(4,), mlp_channels=(8, 8, 8),
                               spatial_size=spatial_size)
    with torch.no_grad():
        head.net.out.bias[:9] = torch.as_tensor(residual, dtype=torch.float32)
    return head.to(device).eval()


def test_each_iteration_starts_from_the_previous_refined_boxes(device):
    residual = torch.tensor([0.5, -0.25, 0.1, 0.0, 0.0, 0.0, 0.05, 1.0, -0.5])
    head = head_with_constant_residual(residual, device=device)
    proposals = torch.tensor([[10.0, 2.0, 0.5, 4.0, 2.0, 1.5, 0.3, 1.0, 0.0]] * 2, device=device)
    given = []

    def extract(b):
        given.append(b.clone())
        return torch.rand(b.shape[0], 2, 3, 1, 5, 5).to(device)
    final, its = head(proposals, extract, torch.tensor([[0.0, 0.5]] * 2, device=device),
                      torch.ones(2, 2, dtype=torch.bool, device=device))
    assert torch.equal(given[0], proposals)
    for k in (1, 2):
        assert torch.equal(given[k], its[k - 1]["refined"])     # all 9 attributes, velocity included
        assert torch.equal(its[k]["boxes"], its[k - 1]["refined"])
    # A constant residual adds up over the 3 iterations: vx went 1 -> 2 -> 3 -> 4.
    assert given[2][:, VX].tolist() == pytest.approx([3.0, 3.0])
    assert torch.allclose(final[:, :2].cpu(), torch.tensor([[11.5, 1.25]] * 2))
    assert torch.allclose(final[:, VX:].cpu(), torch.tensor([[4.0, -1.5]] * 2))
    assert torch.equal(final, its[-1]["refined"])


def test_the_refined_velocity_moves_the_next_iteration_past_volume(device):
    # The proposal says "at rest"; the head corrects vx by +4 m/s. The first iteration's past volume
    # has the object two cells behind; the second, warped by the refined 4 m/s, has it lined up
    # (the mechanism by which 'pred' motion improves over iterations).
    frustum, batch = two_frame_scene(device)
    ex = LocalVolumeRoIExtractor(xy_range=(-2.5, 2.5), z_range=(-0.5, 0.5), cell_size=1.0, motion="pred").to(device)
    residual = torch.zeros(9)
    residual[VX] = 4.0
    head = head_with_constant_residual(residual, device=device)
    volumes = []

    def extract(b):
        vol, _ = ex(b, torch.tensor([0], device=device), frustum, batch, DBINS, STRIDE)
        volumes.append(vol)
        return vol
    with torch.no_grad():
        head(box_at(19.5, 0.0, 1.5, device=device), extract, batch["time_offsets"],
             torch.ones(1, 2, dtype=torch.bool, device=device), num_iters=2)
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
def test_sequence_loss_is_the_sum_of_the_per_iteration_losses(beta, device):
    """Each iteration's target residual is re-encoded against the boxes that iteration started from,
    and the head sums the per-iteration losses with equal weights."""
    g = torch.Generator().manual_seed(0)
    weights = [2.0, 0.5, 1, 1, 1, 1, 1, 1, 1]
    head = RecurrentRefineHead(in_channels=3, block_channels=(4,), mlp_channels=(8, 8, 8), spatial_size=(5, 5),
                               loss_refine=loss_cfg(weights, beta)).to(device)
    base = torch.tensor([[10.0, 2.0, 0.5, 4.0, 2.0, 1.5, 0.3, 1.0, 0.0]] * 3)
    targets = base.clone()
    targets[:, :2] += torch.tensor([[1.0, -0.5], [0.5, 2.0], [-1.0, 0.0]])
    targets[0, 8] = float("nan")                                    # an unknown velocity: left out
    iterations = []
    for shift in (0.0, 0.3):                                        # the second starts elsewhere
        boxes = base.clone()
        boxes[:, 0] += shift
        mask = torch.tensor([[True, False], [True, True], [False, True]])[:, :, None].expand(3, 2, 9)
        iterations.append(dict(boxes=boxes, residuals=torch.randn(3, 2, 9, generator=g),
                               log_sigma=torch.randn(3, 2, 9, generator=g) * 0.5, mask=mask))
    # The head's loss on ``device``; the hand computation on the CPU copies.
    loss = head.loss([{k: v.to(device) for k, v in it.items()} for it in iterations], targets.to(device),
                     torch.ones(3, dtype=torch.bool, device=device))["loss_refine"]
    coder = BoxResidualCoder()
    expected = sum(hand_laplacian(it["residuals"], it["log_sigma"],
                                  coder.encode(it["boxes"], targets)[:, None].expand(3, 2, 9), it["mask"], weights,
                                  beta) for it in iterations)
    assert loss.item() == pytest.approx(expected, rel=1e-5)


def test_laplacian_loss_respects_mask_weights_and_the_per_attribute_mean(device):
    pred = torch.tensor([[1.0, 0.0], [3.0, 1.0], [0.0, 0.0]], device=device)
    target = torch.zeros(3, 2, device=device)
    log_sigma = torch.zeros(3, 2, device=device)
    mask = torch.tensor([[True, True], [True, False], [False, False]], device=device)
    # attribute 0: mean of sqrt2 * 1 and sqrt2 * 3 over 2 entries; attribute 1: sqrt2 * 0 over 1.
    assert laplacian_loss(pred, log_sigma, target, mask).item() == pytest.approx(2 * math.sqrt(2))
    assert laplacian_loss(pred, log_sigma, target, mask, weights=[0.5, 3.0]).item() == pytest.approx(math.sqrt(2))
    # Nothing included: zero, not NaN.
    assert laplacian_loss(pred, log_sigma, target, torch.zeros(3, 2, dtype=torch.bool, device=device)).item() == 0.0


@pytest.mark.parametrize("weights, beta", [(None, 0.0), ([2.0, 1, 1, 1, 1, 1, 1, 1, 1], 0.5)])
def test_head_loss_uses_only_matched_rows_and_valid_frames(weights, beta, device):
    head = RecurrentRefineHead(in_channels=3, block_channels=(4,), mlp_channels=(8, 8, 8), spatial_size=(5, 5),
                               loss_refine=loss_cfg(weights, beta)).to(device)
    g = torch.Generator().manual_seed(1)
    boxes = torch.tensor([[10.0, 2.0, 0.5, 4.0, 2.0, 1.5, 0.3, 1.0, 0.0]] * 3)
    targets = boxes.clone()
    targets[:, 0] += torch.tensor([1.0, 100.0, -0.5])      # row 1 is not matched: must not count
    matched = torch.tensor([True, False, True])
    mask = torch.tensor([[True, False]] * 3)[..., None].expand(3, 2, 9)   # the past frame is invalid
    iterations = [dict(boxes=boxes, residuals=torch.randn(3, 2, 9, generator=g),
                       log_sigma=torch.randn(3, 2, 9, generator=g) * 0.3, mask=mask) for _ in range(2)]
    # The head's loss on ``device``; the hand computation on the CPU copies.
    loss = head.loss([{k: v.to(device) for k, v in it.items()} for it in iterations], targets.to(device),
                     matched.to(device))["loss_refine"]
    # Only rows 0 and 2, frame 0; the coder's target residual is (targets - boxes) in x, 0 elsewhere.
    rows = [0, 2]
    expected = sum(hand_laplacian(it["residuals"][rows, :1], it["log_sigma"][rows, :1],
                                  (targets - boxes)[rows, None], torch.ones(2, 1, 9, dtype=torch.bool),
                                  weights or [1.0] * 9, beta) for it in iterations)
    assert loss.item() == pytest.approx(expected, rel=1e-5)


def test_head_loss_without_matches_is_a_connected_zero(device):
    head = head_with_constant_residual(torch.zeros(9), device=device)
    residuals = torch.randn(2, 2, 9).to(device).requires_grad_()
    iterations = [dict(boxes=torch.zeros(2, 9, device=device), residuals=residuals,
                       log_sigma=torch.zeros(2, 2, 9, device=device),
                       mask=torch.ones(2, 2, 9, dtype=torch.bool, device=device))]
    none = head.loss(iterations, torch.zeros(2, 9, device=device),
                     torch.zeros(2, dtype=torch.bool, device=device))["loss_refine"]
    assert none.item() == 0.0
    none.backward()                                        # connected, but teaches nothing
    assert torch.equal(residuals.grad, torch.zeros(2, 2, 9, device=device))
    # A batch without proposals: no iterations at all, still a tensor.
    empty = head.loss([], torch.zeros(0, 9, device=device),
                      torch.zeros(0, dtype=torch.bool, device=device))["loss_refine"]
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


# ---------------------------------------------------------------- RefineNet and the head's plumbing
def test_log_sigma_is_squashed_smoothly_into_its_bound(device):
    from dort_plugin.models.refine_heads.refine_net import LOG_SIGMA_BOUND
    net = RefineNet(3, block_channels=(4,), mlp_channels=(8, 8, 8), spatial_size=(3, 3))
    with torch.no_grad():
        net.out.bias[:9] = 0.25
        net.out.bias[9:] = torch.tensor([1.5, 100.0, -100.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    residuals, log_sigma = net.to(device).eval()(torch.rand(2, 3, 2, 3, 3).to(device))
    assert torch.allclose(residuals.cpu(), torch.full((2, 9), 0.25))      # the residuals are not squashed
    assert log_sigma[0, 0].item() == pytest.approx(LOG_SIGMA_BOUND * math.tanh(1.5 / LOG_SIGMA_BOUND))
    assert log_sigma[0, 1].item() == pytest.approx(LOG_SIGMA_BOUND) and LOG_SIGMA_BOUND == 3.0
    assert log_sigma[0, 2].item() == pytest.approx(-LOG_SIGMA_BOUND)


def test_a_new_refine_net_predicts_no_correction_and_unit_sigma(device):
    net = RefineNet(3, block_channels=(4,), mlp_channels=(8, 8, 8), spatial_size=(3, 3)).to(device)
    residuals, log_sigma = (x.cpu() for x in net(torch.rand(2, 3, 2, 3, 3).to(device)))
    assert torch.equal(residuals, torch.zeros(2, 9)) and torch.equal(log_sigma, torch.zeros(2, 9))


def test_pooling_sets_what_the_mlp_sees(device):
    flat = RefineNet(3, block_channels=(4, 6), mlp_channels=(8, 8, 8), spatial_size=(3, 5))
    mean = RefineNet(3, block_channels=(4, 6), mlp_channels=(8, 8, 8), pooling="mean")
    assert flat.mlp[0].in_features == 6 * 3 * 5 and mean.mlp[0].in_features == 6
    assert [m.out_features for m in flat.mlp if isinstance(m, torch.nn.Linear)] == [8, 8, 8]
    assert flat.out.out_features == 18
    # Height is averaged first: permuting the Z layers changes nothing.
    torch.manual_seed(0)  # unit-normal weights give outputs of ~100: compare relative to them
    vol = torch.rand(2, 3, 4, 3, 5).to(device)
    with torch.no_grad():
        for p in flat.parameters():
            p.normal_()  # on the CPU: the same weights on every device
        flat.to(device).eval()
        assert torch.allclose(flat(vol)[0], flat(vol.flip(2))[0], rtol=1e-5, atol=1e-5)
        assert not torch.allclose(flat(vol)[0], flat(vol.flip(3))[0], atol=1e-3)
    with pytest.raises(ValueError, match="pooling must be one of"):
        RefineNet(3, pooling="max")
    with pytest.raises(ValueError, match=r"needs spatial_size=\(Y, X\)"):
        RefineNet(3)


def test_residual_block_is_two_conv_bn_and_a_shortcut(device):
    same, wider = ResidualBlock(4, 4), ResidualBlock(4, 6)
    assert isinstance(same.shortcut, torch.nn.Identity) and isinstance(wider.shortcut, torch.nn.Sequential)
    assert same.conv1.kernel_size == (3, 3) and same.conv1.padding == (1, 1) and same.conv1.bias is None
    x = torch.randn(2, 4, 5, 5).to(device)
    for block in (same, wider):
        with torch.no_grad():
            for bn in (m for m in block.modules() if isinstance(m, torch.nn.BatchNorm2d)):
                bn.running_mean.normal_()  # on the CPU: the same statistics on every device
                bn.running_var.uniform_(0.5, 2.0)
        block.to(device).eval()
        y = torch.relu(block.bn1(block.conv1(x)))
        expected = torch.relu(block.bn2(block.conv2(y)) + block.shortcut(x))
        assert torch.allclose(block(x), expected)
        assert block(x).shape == (2, block.conv2.out_channels, 5, 5) and block(x).min() >= 0


class FixedEstimates(torch.nn.Module):
    """Stands in for RefineNet: returns the given per-(box, frame) residuals and log σ."""

    def __init__(self, residuals, log_sigma):
        super().__init__()
        self.residuals, self.log_sigma = residuals, log_sigma
        self.seen = []

    def forward(self, cost):
        self.seen.append(cost)
        return self.residuals.flatten(0, 1), self.log_sigma.flatten(0, 1)


@pytest.mark.parametrize("fusion", ["softmax_neg_sigma", "paper"])
def test_refine_once_fuses_the_valid_frames_with_the_configured_rule(fusion, device):
    head = RecurrentRefineHead(in_channels=2, block_channels=(4,), mlp_channels=(8, 8, 8), spatial_size=(3, 3),
                               fusion=fusion).to(device)
    residuals = torch.zeros(1, 3, 9)
    residuals[0, :, 0] = torch.tensor([1.0, 3.0, 50.0])      # frame 2 is invalid: must not count
    log_sigma = torch.zeros(1, 3, 9)
    log_sigma[0, :, 0] = torch.log(torch.tensor([0.5, 2.0, 0.1]))
    residuals, log_sigma = residuals.to(device), log_sigma.to(device)
    head.net = FixedEstimates(residuals, log_sigma)
    boxes = torch.tensor([[10.0, 2.0, 0.5, 4.0, 2.0, 1.5, 0.3, 1.0, 0.0]], device=device)
    per_frame, per_frame_sigma, refined = head.refine_once(boxes, torch.rand(1, 3, 2, 2, 3, 3).to(device),
                                                           torch.tensor([[0.0, 0.5, 1.0]], device=device),
                                                           torch.tensor([[True, True, False]], device=device))
    assert torch.equal(per_frame, residuals) and torch.equal(per_frame_sigma, log_sigma)
    e0, e1 = (math.exp(-0.5), math.exp(-2.0)) if fusion == "softmax_neg_sigma" else (math.exp(0.5), math.exp(2.0))
    assert refined[0, 0].item() == pytest.approx(10.0 + (e0 + 3 * e1) / (e0 + e1), rel=1e-6)
    assert torch.allclose(refined[0, 1:], boxes[0, 1:])


def test_head_forward_keeps_the_current_frame_valid_and_the_callers_mask(device):
    head = head_with_constant_residual(torch.zeros(9), device=device)
    valid = torch.tensor([[False, True]], device=device)
    _, its = head(torch.zeros(1, 9, device=device) + 1.0, lambda b: torch.rand(1, 2, 3, 1, 5, 5).to(device),
                  torch.tensor([[0.0, 0.5]], device=device), valid, num_iters=1)
    assert its[0]["mask"][0, :, 0].tolist() == [True, True]
    assert valid.tolist() == [[False, True]]                  # not modified in place
    final, none = head(torch.zeros(0, 9, device=device), lambda b: pytest.fail("nothing to extract"),
                       torch.zeros(0, 2, device=device), torch.zeros(0, 2, dtype=torch.bool, device=device))
    assert final.shape == (0, 9) and none == []


def test_concat_cost_volume_is_current_past_and_dt(device):
    head = tiny_head().to(device)
    vols = torch.rand(2, 3, 4, 2, 5, 5).to(device)
    cost = head.cost_volumes(vols, torch.tensor([[0.0, 0.5, 1.0], [0.0, 0.4, 0.9]],
                                                device=device)).view(2, 3, 9, 2, 5, 5)
    assert head.net.blocks[0].conv1.in_channels == 2 * 4 + 1
    for t in range(3):
        assert torch.equal(cost[:, t, :4], vols[:, 0]) and torch.equal(cost[:, t, 4:8], vols[:, t])
    assert torch.equal(cost[1, 2, 8], torch.full((2, 5, 5), 0.9, device=device))
    assert tiny_head(cost="concat_corr").net.blocks[0].conv1.in_channels == 2 * 4 + 2


def test_head_builds_its_refine_net_from_its_arguments(device):
    head = RecurrentRefineHead(in_channels=3, block_channels=(4, 6), mlp_channels=(8, 7, 5), pooling="mean").to(device)
    assert [b.conv2.out_channels for b in head.net.blocks] == [4, 6]
    assert [m.out_features for m in head.net.mlp if isinstance(m, torch.nn.Linear)] == [8, 7, 5]
    assert head.net.pooling == "mean" and head.net.out.out_features == 18
    assert head.loss_refine.beta == 0.0 and head.fusion == "softmax_neg_sigma"    # the paper's defaults
    # Time offsets straight from numpy are float64; the cost volume keeps the volumes' dtype.
    cost = head.cost_volumes(torch.rand(1, 2, 3, 1, 3, 3).to(device),
                             torch.tensor([[0.0, 0.5]], dtype=torch.float64, device=device))
    assert cost.dtype == torch.float32


def test_mean_pooling_forward_is_translation_invariant(device):
    net = RefineNet(3, block_channels=(4,), mlp_channels=(8, 8, 8), pooling="mean")
    with torch.no_grad():
        for p in net.parameters():
            p.normal_()  # on the CPU: the same weights on every device
        net.to(device).eval()
        vol = torch.zeros(1, 3, 2, 11, 11, device=device)
        vol[..., 4:6, 4:6] = 1.0
        shifted = torch.roll(vol, shifts=(2, -1), dims=(3, 4))  # the same blob, 3+ cells off the border
        a, b = net(vol)[0], net(shifted)[0]
    assert a.shape == (1, 9) and torch.allclose(a, b, atol=1e-5)


def test_residual_blocks_have_no_conv_bias_and_a_batchnormed_projection():
    block = ResidualBlock(4, 6)
    assert all(m.bias is None for m in block.modules() if isinstance(m, torch.nn.Conv2d))
    assert isinstance(block.shortcut[1], torch.nn.BatchNorm2d) and block.shortcut[0].kernel_size == (1, 1)


def test_decoded_sizes_grow_at_most_tenfold(device):
    coder = BoxResidualCoder()
    boxes = torch.tensor([[0.0, 0.0, 0.0, 2.0, 1.0, 1.5, 0.0, 0.0, 0.0]], device=device)
    residuals = torch.tensor([[0.0, 0.0, 0.0, 5.0, math.log(2.0), -5.0, 0.0, 0.0, 0.0]], device=device)
    sizes = coder.decode(boxes, residuals)[0, 3:6]
    assert sizes.tolist() == pytest.approx([20.0, 2.0, 1.5 * math.exp(-5.0)], rel=1e-6)


def test_3d_blocks_reach_the_net_through_the_head_and_may_be_all_of_them(device):
    head = RecurrentRefineHead(in_channels=2, block_channels=(4, 4), mlp_channels=(8, 8, 8), spatial_size=(3, 3),
                               num_3d_blocks=1).to(device)
    assert [type(b.conv1).__name__ for b in head.net.blocks3d] == ["Conv3d"] and len(head.net.blocks) == 1
    every = RefineNet(3, block_channels=(4, 4), mlp_channels=(8,), spatial_size=(3, 3), num_3d_blocks=2).to(device)
    assert len(every.blocks3d) == 2 and len(every.blocks) == 0
    assert every(torch.rand(2, 3, 2, 3, 3).to(device))[0].shape == (2, 9)
    with pytest.raises(ValueError, match="dims must be 2 or 3"):
        ResidualBlock(3, 4, dims=4)


def test_fused_sigma_weights_each_frames_sigma_by_the_fusion(device):
    head = RecurrentRefineHead(in_channels=3, block_channels=(4,), mlp_channels=(8, 8, 8),
                               spatial_size=(5, 5)).to(device)
    log_sigma = torch.log(torch.tensor([[[1.0] * 9, [3.0] * 9], [[2.0] * 9, [0.5] * 9]], device=device))  # (R, T, 9)
    mask = torch.tensor([[True, True], [True, False]], device=device)[..., None].expand(2, 2, 9)
    sigma = head.fused_sigma(dict(log_sigma=log_sigma, mask=mask))
    # Row 0: softmax(-1, -3) weights of sigma 1 and 3; row 1: the past frame is invalid, sigma 2 alone.
    w0 = math.exp(-1) / (math.exp(-1) + math.exp(-3))
    assert sigma[0].tolist() == pytest.approx([w0 * 1 + (1 - w0) * 3] * 9, rel=1e-6)
    assert sigma[1].tolist() == pytest.approx([2.0] * 9, rel=1e-6)
    paper = RecurrentRefineHead(in_channels=3, block_channels=(4,), mlp_channels=(8, 8, 8), spatial_size=(5, 5),
                                fusion="paper").to(device).fused_sigma(dict(log_sigma=log_sigma, mask=mask))
    w0p = math.exp(1) / (math.exp(1) + math.exp(3))
    assert paper[0, 0].item() == pytest.approx(w0p * 1 + (1 - w0p) * 3, rel=1e-6)
