"""RecurrentRefineHead, fusion, the Laplacian loss and the residual coder against hand-computed values."""
import math

import pytest
import torch

from dort_plugin.models.coders import BoxResidualCoder
from dort_plugin.models.refine_heads import RecurrentRefineHead, fuse_estimates, fusion_weights
from dort_plugin.registry import MODELS


def laplacian_loss(pred, log_sigma, target, mask=None, beta=0.0):
    """The registered loss, built from its config as the head builds it (on the inputs' device)."""
    return MODELS.build(dict(type="LaplacianLoss", beta=beta)).to(pred.device)(pred, log_sigma, target, mask)


def test_coder_round_trip(device):
    g = torch.Generator().manual_seed(0)
    boxes = torch.cat([torch.randn(20, 3, generator=g) * 10, torch.rand(20, 3, generator=g) * 3 + 0.5,
                       (torch.rand(20, 1, generator=g) * 2 - 1) * math.pi, torch.randn(20, 2, generator=g)], 1)
    targets = boxes + torch.randn(20, 9, generator=g) * 0.3
    targets[:, 3:6] = targets[:, 3:6].abs() + 0.1
    boxes, targets = boxes.to(device), targets.to(device)
    coder = BoxResidualCoder()
    decoded = coder.decode(boxes, coder.encode(boxes, targets))
    diff = decoded - targets
    diff[:, 6] = torch.remainder(diff[:, 6] + math.pi, 2 * math.pi) - math.pi
    assert diff.abs().max() < 1e-5


def test_fusion_favours_the_certain_estimate(device):
    residuals = torch.tensor([[[1.0], [3.0]]], device=device)               # (R=1, n=2, A=1)
    log_sigma = torch.log(torch.tensor([[[0.5], [2.0]]], device=device))     # σ = 0.5 and 2.0
    valid = torch.tensor([[True, True]], device=device)
    w = fusion_weights(log_sigma, valid)                      # softmax(-σ)
    e0, e1 = math.exp(-0.5), math.exp(-2.0)
    assert w[0, :, 0].tolist() == pytest.approx([e0 / (e0 + e1), e1 / (e0 + e1)])
    assert fuse_estimates(residuals, log_sigma, valid).item() == pytest.approx((e0 + 3 * e1) / (e0 + e1))
    iv = fusion_weights(log_sigma, valid, "inverse_variance")[0, :, 0]
    assert iv.tolist() == pytest.approx([4.0 / 4.25, 0.25 / 4.25])
    paper = fusion_weights(log_sigma, valid, "paper")[0, :, 0]   # the literal Eq. 9
    assert paper[1] > paper[0]
    masked = fusion_weights(log_sigma, torch.tensor([[True, False]], device=device))[0, :, 0]
    assert masked.tolist() == [1.0, 0.0]


def test_laplacian_loss_value(device):
    pred = torch.tensor([[1.0, 2.0]], device=device)
    target = torch.tensor([[0.5, float("nan")]], device=device)
    log_sigma = torch.tensor([[math.log(2.0), 0.0]], device=device)
    # sqrt(2) / 2 * 0.5 + log 2 for the first attribute; the NaN target is ignored.
    assert laplacian_loss(pred, log_sigma, target).item() == pytest.approx(math.sqrt(2) / 4 + math.log(2))


def test_laplacian_loss_attribute_weights_mask_and_loss_weight(device):
    pred = torch.tensor([[1.0, 0.0], [3.0, 1.0]], device=device)
    target = torch.zeros(2, 2, device=device)
    log_sigma = torch.zeros(2, 2, device=device)
    mask = torch.tensor([[True, True], [False, True]], device=device)
    # Attribute 0: only row 0 counts, sqrt(2) * 1; attribute 1: mean of 0 and sqrt(2) * 1.
    loss = MODELS.build(dict(type="LaplacianLoss", attribute_weights=(2.0, 1.0), loss_weight=0.5)).to(device)
    expected = 0.5 * (2.0 * math.sqrt(2) + 1.0 * math.sqrt(2) / 2)
    assert loss(pred, log_sigma, target, mask).item() == pytest.approx(expected)
    assert loss(pred, log_sigma, target, torch.zeros(2, 2, dtype=torch.bool, device=device)).item() == 0.0


def test_beta_nll_gives_the_residual_l1_gradients_and_keeps_the_optimal_sigma(device):
    target = torch.tensor([[2.0, 0.0]], device=device)
    log_sigma = torch.tensor([[math.log(4.0), math.log(0.5)]], requires_grad=True, device=device)
    pred = torch.zeros(1, 2, requires_grad=True, device=device)
    # β = 0: the plain NLL; the residual's gradient shrinks as 1 / σ.
    laplacian_loss(pred, log_sigma, target).backward()
    assert pred.grad[0, 0].item() == pytest.approx(-math.sqrt(2) / 4)
    pred.grad, log_sigma.grad = None, None
    # β = 1: each term times σ (no gradient through it): L1's gradient, sqrt(2) sign(error).
    loss = laplacian_loss(pred, log_sigma, target, beta=1.0)
    assert loss.item() == pytest.approx(4 * (math.sqrt(2) / 4 * 2 + math.log(4)) + 0.5 * math.log(0.5))
    loss.backward()
    assert pred.grad[0].tolist() == pytest.approx([-math.sqrt(2), math.sqrt(2) * 0.0])
    # d/ds = σ * (1 - sqrt(2) |e| / σ): zero where σ = sqrt(2) |e|, as for β = 0.
    assert log_sigma.grad[0, 0].item() == pytest.approx(4 * (1 - math.sqrt(2) * 2 / 4))
    at_optimum = torch.tensor([[math.log(math.sqrt(2) * 2)]], requires_grad=True, device=device)
    laplacian_loss(torch.zeros(1, 1, device=device), at_optimum, target[:, :1], beta=1.0).backward()
    assert abs(at_optimum.grad.item()) < 1e-6


def tiny_head(**kw):
    kw.setdefault("spatial_size", (5, 5))
    return RecurrentRefineHead(in_channels=4, block_channels=(8, 8, 4), mlp_channels=(16, 16, 8), **kw)


def test_coder_residuals_in_turned_axes(device):
    coder = BoxResidualCoder()
    boxes = torch.tensor([[10.0, 2.0, 0.5, 4.0, 2.0, 1.5, 0.3, 1.0, 0.0]] * 2, device=device)
    targets = boxes.clone()
    targets[:, 1] += 0.7      # 0.7 m along reference y
    targets[:, 7] += 2.0      # 2 m/s faster along reference x
    yaw = torch.tensor([0.0, math.pi / 2], device=device)
    enc = coder.encode(boxes, targets, yaw).cpu()
    # Axes turned by 90 degrees: reference y is their x, reference x is their -y.
    assert torch.allclose(enc[0, [0, 1, 7, 8]], torch.tensor([0.0, 0.7, 2.0, 0.0]), atol=1e-6)
    assert torch.allclose(enc[1, [0, 1, 7, 8]], torch.tensor([0.7, 0.0, 0.0, -2.0]), atol=1e-6)
    assert torch.allclose(enc[:, [2, 3, 4, 5, 6]], coder.encode(boxes, targets)[:, [2, 3, 4, 5, 6]].cpu())
    assert torch.allclose(coder.decode(boxes, enc.to(device), yaw), targets, atol=1e-5)


def test_head_predicts_in_the_axes_it_is_given(device):
    # The same net output decoded in axes turned by 90 degrees moves the box along reference y.
    head = tiny_head().to(device)
    boxes = torch.tensor([[10.0, 2.0, 0.5, 4.0, 2.0, 1.5, 0.3, 1.0, 0.0]], device=device)
    vols = torch.rand(1, 2, 4, 3, 5, 5).to(device)
    dt, valid = torch.tensor([[0.0, 0.5]], device=device), torch.ones(1, 2, dtype=torch.bool, device=device)
    plain, its = head(boxes, lambda b: vols, dt, valid, num_iters=1)
    turned, its_t = head(boxes, lambda b: vols, dt, valid, num_iters=1,
                         axes_of=lambda b: torch.full((len(b),), math.pi / 2, device=device))
    d, dt_ = (plain - boxes)[0].detach().cpu(), (turned - boxes)[0].detach().cpu()
    assert torch.allclose(dt_[[0, 1]], torch.stack([-d[1], d[0]]), atol=1e-5)
    assert torch.allclose(dt_[2:7], d[2:7], atol=1e-6)
    assert its[0]["axes_yaw"] is None and its_t[0]["axes_yaw"].tolist() == pytest.approx([math.pi / 2])
    # The loss encodes the targets in the same axes: a target along the turned x is a zero y residual.
    target = boxes.clone()
    target[:, 1] += 1.0
    loss_turned = head.loss(its_t, target, torch.ones(1, dtype=torch.bool, device=device))["loss_refine"]
    expected = head.loss_refine(its_t[0]["residuals"], its_t[0]["log_sigma"],
                                head.coder.encode(boxes, target, its_t[0]["axes_yaw"])[:, None].expand(1, 2, 9),
                                its_t[0]["mask"])
    assert torch.allclose(loss_turned, expected)


def test_head_shapes_and_recurrence(device):
    head = tiny_head().to(device)
    boxes = torch.tensor([[10.0, 2.0, 0.5, 4.0, 2.0, 1.5, 0.3, 1.0, 0.0]] * 3, device=device)
    calls = []

    def extract(b):
        calls.append(b)
        return torch.rand(b.shape[0], 2, 4, 3, 5, 5).to(device)
    final, its = head(boxes, extract, torch.tensor([[0.0, 0.5]] * 3, device=device),
                      torch.tensor([[True, False]] * 3, device=device))
    assert len(its) == 3 and len(calls) == 3 and final.shape == (3, 9)
    assert its[0]["residuals"].shape == (3, 2, 9) and its[0]["log_sigma"].shape == (3, 2, 9)
    assert not calls[1].requires_grad  # detached between iterations


def test_gradients_reach_the_head_and_training_reduces_the_loss(device):
    torch.manual_seed(0)
    head = tiny_head().to(device)
    boxes = torch.tensor([[10.0, 2.0, 0.5, 4.0, 2.0, 1.5, 0.3, 1.0, 0.0]] * 4, device=device)
    targets = boxes.clone()
    targets[:, 0] += 0.7
    vols = torch.rand(4, 2, 4, 3, 5, 5).to(device)
    dt, valid = torch.tensor([[0.0, 0.5]] * 4, device=device), torch.ones(4, 2, dtype=torch.bool, device=device)
    opt = torch.optim.Adam(head.parameters(), lr=3e-3)
    losses = []
    for _ in range(60):
        _, its = head(boxes, lambda b: vols, dt, valid)
        loss = head.loss(its, targets, torch.ones(4, dtype=torch.bool, device=device))["loss_refine"]
        opt.zero_grad()
        loss.backward()
        assert head.net.out.weight.grad.abs().sum() > 0
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < losses[0] - 1.0
    final, _ = head(boxes, lambda b: vols, dt, valid)
    assert (final[:, 0] - targets[:, 0]).abs().mean() < 0.35  # moved towards the target (was 0.7)


def test_unknown_fusion_is_rejected():
    with pytest.raises(ValueError, match="fusion must be one of"):
        tiny_head(fusion="mean")


def _blob_volumes(offsets, size=7, channels=2):
    """(R, 2, C, 1, size, size) volumes: a Gaussian blob at ``offsets`` (cells) from the centre."""
    ax = torch.arange(size, dtype=torch.float32) - size // 2
    yy, xx = torch.meshgrid(ax, ax, indexing="ij")
    blob = torch.exp(-((xx[None] - offsets[:, :1, None]) ** 2 + (yy[None] - offsets[:, 1:, None]) ** 2) / 2.0)
    vol = blob[:, None, None, None].expand(-1, 2, channels, 1, size, size)
    return vol.contiguous()


def _fit_offsets(pooling, device, steps=150):
    """Trains a head to read the blob's offset as the x/y residual; returns the test error (cells)."""
    torch.manual_seed(0)
    head = RecurrentRefineHead(in_channels=2, block_channels=(8, 8), mlp_channels=(32, 32, 16),
                               pooling=pooling, spatial_size=(7, 7)).to(device)
    opt = torch.optim.Adam(head.parameters(), lr=3e-3)
    dt = torch.tensor([[0.0, 0.5]], device=device).expand(32, 2)
    valid = torch.ones(32, 2, dtype=torch.bool, device=device)
    boxes = torch.tensor([[0.0, 0.0, 0.0, 4.0, 2.0, 1.5, 0.0, 0.0, 0.0]]).expand(32, 9)

    def batch(gen):  # drawn on the CPU (the same blobs on every device), then moved
        offsets = torch.rand(32, 2, generator=gen) * 4 - 2
        targets = boxes.clone()
        targets[:, :2] += offsets
        return _blob_volumes(offsets).to(device), targets.to(device)

    gen = torch.Generator().manual_seed(0)
    for _ in range(steps):
        vols, targets = batch(gen)
        _, its = head(boxes.to(device), lambda b, v=vols: v, dt, valid, num_iters=1)
        loss = head.loss(its, targets, torch.ones(32, dtype=torch.bool, device=device))["loss_refine"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    head.eval()
    vols, targets = batch(torch.Generator().manual_seed(123))
    with torch.no_grad():
        final, _ = head(boxes.to(device), lambda b: vols, dt, valid, num_iters=1)
    return (final[:, :2] - targets[:, :2]).norm(dim=1).mean().item()


def test_flatten_pooling_reads_where_the_object_is_and_mean_pooling_cannot(device):
    # Offsets are uniform in [-2, 2]^2 cells: predicting zero errs by ~1.5 cells on average.
    flatten, mean = _fit_offsets("flatten", device), _fit_offsets("mean", device)
    assert flatten < 0.5
    assert mean > 2 * flatten


def test_correlation_cost_channel_is_the_cosine_of_the_two_volumes(device):
    head = tiny_head(cost="concat_corr").to(device)
    vols = torch.rand(3, 2, 4, 2, 5, 5).to(device)
    vols[:, 1] = -vols[:, 0]  # the past frame anti-correlated with the current one
    cost = head.cost_volumes(vols, torch.tensor([[0.0, 0.5]] * 3, device=device)).view(3, 2, 2 * 4 + 2, 2, 5, 5)
    cost = cost.cpu()
    assert torch.allclose(cost[:, 0, -1], torch.ones(3, 2, 5, 5), atol=1e-5)    # current vs itself
    assert torch.allclose(cost[:, 1, -1], -torch.ones(3, 2, 5, 5), atol=1e-5)
    assert torch.allclose(cost[:, 1, -2], torch.full((3, 2, 5, 5), 0.5))         # the Δt channel
    with pytest.raises(ValueError, match="cost must be one of"):
        tiny_head(cost="sum")


def test_search_correlation_peaks_at_the_displacement_of_the_past_volume(device):
    """One occupied cell in each frame: the current one at (y, x) = (2, 2), the past one moved by
    (dy, dx) = (1, -2). Only the channel of that offset is non-zero, and only at (2, 2)."""
    from dort_plugin.models.refine_heads.cost_volume import search_correlation
    vols = torch.zeros(1, 2, 3, 2, 5, 5)
    feat = torch.tensor([1.0, 2.0, 2.0])            # norm 3
    vols[0, 0, :, 1, 2, 2] = feat
    vols[0, 1, :, 1, 3, 0] = 0.5 * feat              # a weaker copy: the cosine is still 1
    corr = search_correlation(vols.to(device), radius=2).cpu()
    assert corr.shape == (1, 2, 25, 2, 5, 5)
    channel = (1 + 2) * 5 + (-2 + 2)
    expected = torch.zeros(1, 2, 25, 2, 5, 5)
    expected[0, 1, channel, 1, 2, 2] = 1.0
    expected[0, 0, 12, 1, 2, 2] = 1.0                # the current frame matches itself at offset 0
    assert torch.allclose(corr, expected, atol=1e-6)


def test_search_cost_adds_one_channel_per_displacement(device):
    head = tiny_head(cost="concat_search", search_radius=1).to(device)
    assert head.net.blocks[0].conv1.in_channels == 2 * 4 + 1 + 9
    vols = torch.rand(3, 2, 4, 2, 5, 5).to(device)
    vols[:, 1] = torch.roll(vols[:, 0], shifts=1, dims=-1)   # the past frame moved by +1 cell in x
    cost = head.cost_volumes(vols, torch.tensor([[0.0, 0.5]] * 3, device=device)).view(3, 2, 18, 2, 5, 5).cpu()
    # Channel (dy, dx) = (0, +1), i.e. 3 * 1 + 2 = 5, reads 1 wherever the shifted cell lies inside.
    assert torch.allclose(cost[:, 1, 9 + 5, :, :, :4], torch.ones(3, 2, 5, 4), atol=1e-5)
    assert torch.allclose(cost[:, 0, 9 + 4], torch.ones(3, 2, 5, 5), atol=1e-5)   # itself at offset 0
    with pytest.raises(ValueError, match="search_radius must be a whole number"):
        tiny_head(cost="concat_search", search_radius=0)


def test_log_sigma_stays_bounded_when_residuals_fit_exactly(device):
    from dort_plugin.models.refine_heads.refine_net import LOG_SIGMA_BOUND
    torch.manual_seed(0)
    head = tiny_head().to(device)
    boxes = torch.tensor([[10.0, 2.0, 0.5, 4.0, 2.0, 1.5, 0.3, 1.0, 0.0]] * 4, device=device)
    vols = torch.rand(4, 2, 4, 3, 5, 5).to(device)
    dt, valid = torch.tensor([[0.0, 0.5]] * 4, device=device), torch.ones(4, 2, dtype=torch.bool, device=device)
    opt = torch.optim.Adam(head.parameters(), lr=1e-2)
    for _ in range(100):  # the target is the box itself: residual 0 is reachable exactly
        _, its = head(boxes, lambda b: vols, dt, valid)
        loss = head.loss(its, boxes, torch.ones(4, dtype=torch.bool, device=device))["loss_refine"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert torch.isfinite(loss)
    assert its[0]["log_sigma"].min() >= -LOG_SIGMA_BOUND


def test_decoupled_nets_each_predict_only_their_own_attributes(device):
    groups = ((8, 0), (1, 2, 3, 4, 5, 6), (7,))  # out of order, to check the reordering
    head = tiny_head(attribute_groups=groups).to(device)
    assert [net.out.out_features for net in head.net.nets] == [4, 12, 2]  # residual + log σ per attribute
    vols = torch.rand(3, 2, 4, 3, 5, 5).to(device)
    boxes = torch.tensor([[10.0, 2.0, 0.5, 4.0, 2.0, 1.5, 0.3, 1.0, 0.0]] * 3, device=device)
    args = (torch.tensor([[0.0, 0.5]] * 3, device=device), torch.ones(3, 2, dtype=torch.bool, device=device))
    for g, group in enumerate(groups):
        with torch.no_grad():
            before = head(boxes, lambda b: vols, *args, num_iters=1)[1][0]["residuals"]
            head.net.nets[g].out.bias[: len(group)] += torch.arange(1.0, len(group) + 1, device=device)
            after = head(boxes, lambda b: vols, *args, num_iters=1)[1][0]["residuals"]
        changed = (after - before).abs().amax(dim=(0, 1)) > 0
        assert changed.nonzero().flatten().tolist() == sorted(group)
        # In the group's own order: its k-th output is attribute group[k].
        assert (after - before)[0, 0, list(group)].tolist() == pytest.approx(list(range(1, len(group) + 1)))


def test_decoupled_groups_must_split_the_attributes():
    with pytest.raises(ValueError, match="each exactly once"):
        tiny_head(attribute_groups=((0, 1), (1, 2, 3, 4, 5, 6, 7, 8)))
    with pytest.raises(ValueError, match="each exactly once"):
        tiny_head(attribute_groups=((0, 1), (2, 3)))


def _fit_height_sign(num_3d_blocks: int, device) -> float:
    """Fits a tiny RefineNet to +1 for a blob in the top layer and -1 in the bottom one: the same
    map once averaged over height, so only 3D blocks can tell them apart. Returns the mean error."""
    from dort_plugin.models.refine_heads.refine_net import RefineNet
    torch.manual_seed(0)
    net = RefineNet(1, block_channels=(4, 4), mlp_channels=(16, 8), code_size=1, spatial_size=(3, 3),
                    num_3d_blocks=num_3d_blocks).to(device)
    gen = torch.Generator().manual_seed(0)
    top = torch.rand(64, generator=gen) < 0.5
    vols = torch.zeros(64, 1, 2, 3, 3)
    vols[top, 0, 1, 1, 1] = 1.0
    vols[~top, 0, 0, 1, 1] = 1.0
    target = top.float() * 2 - 1
    vols, target = vols.to(device), target.to(device)
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    for _ in range(150):
        loss = (net(vols)[0][:, 0] - target).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    net.eval()
    with torch.no_grad():
        return (net(vols)[0][:, 0] - target).abs().mean().item()


def test_3d_blocks_see_the_height_that_averaging_loses(device):
    from dort_plugin.models.refine_heads.refine_net import RefineNet
    net = RefineNet(3, block_channels=(4, 4, 2), spatial_size=(5, 5), num_3d_blocks=2).to(device)
    assert [type(b.conv1).__name__ for b in list(net.blocks3d) + list(net.blocks)] == ["Conv3d", "Conv3d", "Conv2d"]
    residuals, log_sigma = net(torch.rand(6, 3, 4, 5, 5).to(device))
    assert residuals.shape == log_sigma.shape == (6, 9)
    assert _fit_height_sign(0, device) > 0.9  # all-2D: the best it can do is predict 0
    assert _fit_height_sign(1, device) < 0.2
    with pytest.raises(ValueError, match="num_3d_blocks"):
        RefineNet(3, block_channels=(4,), spatial_size=(5, 5), num_3d_blocks=2)


def test_coarse_iterations_read_the_coarse_volumes_with_their_own_net(device):
    torch.manual_seed(0)
    head = tiny_head(coarse_iters=1, coarse_spatial_size=(3, 3)).to(device)
    assert head.coarse_net is not None and head.coarse_net is not head.net
    boxes = torch.tensor([[10.0, 2.0, 0.5, 4.0, 2.0, 1.5, 0.3, 1.0, 0.0]] * 2, device=device)
    calls = []

    def volumes(kind, size):
        def extract(b):
            calls.append(kind)
            return torch.rand(b.shape[0], 2, 4, 2, size, size).to(device)
        return extract
    dt, valid = torch.tensor([[0.0, 0.5]] * 2, device=device), torch.ones(2, 2, dtype=torch.bool, device=device)
    final, its = head(boxes, volumes("fine", 5), dt, valid, num_iters=3, extract_coarse=volumes("coarse", 3))
    assert calls == ["coarse", "fine", "fine"] and len(its) == 3 and final.shape == (2, 9)
    # The coarse iteration's residuals are the coarse net's: only it gets their gradient.
    target = boxes.clone()
    target[:, 0] += 1.0
    loss = head.loss(its[:1], target, torch.ones(2, dtype=torch.bool, device=device))["loss_refine"]
    loss.backward()
    assert head.coarse_net.out.weight.grad.abs().sum() > 0 and head.net.out.weight.grad is None
    with pytest.raises(ValueError, match="needs extract_coarse"):
        head(boxes, volumes("fine", 5), dt, valid)


def test_coarse_iterations_need_the_coarse_volume_size():
    with pytest.raises(ValueError, match="coarse_spatial_size"):
        tiny_head(coarse_iters=1)
    with pytest.raises(ValueError, match="coarse_iters must be a whole number"):
        tiny_head(coarse_iters=-1, coarse_spatial_size=(3, 3))


class ScriptedNet(torch.nn.Module):
    """A RefineNet stand-in: call i returns the residual ``residuals[i]`` and σ ``sigmas[i]`` for
    every box and frame (attribute 0; the others 0 with σ 1)."""

    def __init__(self, residuals, sigmas):
        super().__init__()
        self.residuals, self.sigmas, self.calls = residuals, sigmas, 0

    def forward(self, cost):
        n = cost.frames.shape[0] * cost.frames.shape[1]
        residuals, log_sigma = torch.zeros(n, 9), torch.zeros(n, 9)
        residuals[:, 0] = self.residuals[self.calls]
        log_sigma[:, 0] = math.log(self.sigmas[self.calls])
        self.calls += 1
        return residuals.to(cost.frames), log_sigma.to(cost.frames)


@pytest.mark.parametrize("update", ["replace", "kalman"])
def test_kalman_update_moves_a_box_by_the_gain_of_the_two_uncertainties(update, device):
    head = tiny_head(update=update).to(device)
    head.net = ScriptedNet(residuals=[1.0, 1.0, 1.0], sigmas=[2.0, 1.0, 0.5])
    boxes = torch.tensor([[10.0, 2.0, 0.5, 4.0, 2.0, 1.5, 0.3, 1.0, 0.0]], device=device)
    final, its = head(boxes, lambda b: torch.rand(1, 2, 4, 3, 5, 5, device=device),
                      torch.tensor([[0.0, 0.5]], device=device), torch.ones(1, 2, dtype=torch.bool, device=device))
    steps = [(it["refined"] - it["boxes"])[0, 0].item() for it in its]
    if update == "replace":
        assert steps == pytest.approx([1.0, 1.0, 1.0])
    else:
        # The proposal has no σ: the first step is the whole residual, and the box then has σ² = 4.
        # Step 2: K = 4 / (4 + 1) = 0.8, posterior 4 x 1 / 5 = 0.8. Step 3: K = 0.8 / (0.8 + 0.25).
        assert steps == pytest.approx([1.0, 0.8, 0.8 / 1.05])
    # The refined box's sigma: the last estimate's under 'replace', the posterior 0.8 x 0.25 / 1.05 under 'kalman'.
    assert head.refined_sigma(its[-1])[0, 0].item() == pytest.approx(
        0.5 if update == "replace" else math.sqrt(0.8 * 0.25 / 1.05))
    # The other attributes got zero residuals and move by none of them.
    assert torch.equal(final[0, 1:], boxes[0, 1:])


def test_kalman_update_leaves_the_attributes_it_is_not_given_undamped(device):
    head = tiny_head(update="kalman", kalman_attributes=(1, 2)).to(device)
    head.net = ScriptedNet(residuals=[1.0, 1.0], sigmas=[2.0, 1.0])
    boxes = torch.zeros(1, 9, device=device)
    boxes[0, 3:6] = 1.0
    _, its = head(boxes, lambda b: torch.rand(1, 1, 4, 3, 5, 5, device=device), torch.zeros(1, 1, device=device),
                  torch.ones(1, 1, dtype=torch.bool, device=device), num_iters=2)
    assert [(it["refined"] - it["boxes"])[0, 0].item() for it in its] == pytest.approx([1.0, 1.0])


def test_unknown_update_or_attribute_is_rejected():
    with pytest.raises(ValueError, match="update must be one of"):
        tiny_head(update="average")
    with pytest.raises(ValueError, match="kalman_attributes must be indices"):
        tiny_head(update="kalman", kalman_attributes=(7, 9))
