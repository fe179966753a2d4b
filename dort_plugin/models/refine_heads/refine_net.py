"""RefineNet (paper Appendix A): local cost volume -> box residuals and their uncertainty.

The volume is averaged over height into an object BEV feature map, passed through residual blocks
(channels 256, 256, 256, 64, 64, 64 by default), pooled spatially, and a 4-layer MLP predicts the
9 residuals and a log-scale ``log σ`` for each. The paper's RefineNet uses 2D/3D residual
convolutions: ``num_3d_blocks`` > 0 makes the first blocks 3D ones on the whole volume, before the
height is averaged (0, the default, is all-2D: about Z times fewer FLOPs in those blocks).

Pooling: ``'flatten'`` (default) keeps the cells apart, as the fully connected RoI heads of
two-stage detectors do, so the MLP sees *where* in the local volume the object lies: the position
and velocity residuals are exactly that. ``'mean'`` (spatial average) is translation invariant, so
it can only read an offset from the zero padding at the borders; it is kept as an ablation.

:class:`DecoupledRefineNet` gives each group of attributes (say position, size and heading,
velocity) its own RefineNet, as decoupled heads do in one-stage detectors: with a small net trained
for minutes, one shared trunk learned the position residual far worse when size or velocity joined
the loss (docs/results.md, "One trunk per attribute group").
"""
from __future__ import annotations

import torch
from torch import nn

from .cost_volume import CostVolume

POOLINGS = ("flatten", "mean")
# log σ is squashed smoothly into [-3, 3] (σ from 0.05 to 20 in the units of each residual): an
# unbounded log σ runs to -inf on the residuals the net fits exactly (the Laplacian NLL rewards
# it without limit), and exp(-log σ) then blows the gradients up.
LOG_SIGMA_BOUND = 3.0

class ResidualBlock(nn.Module):
    """Two 3x3 (3x3x3 with ``dims=3``) convolutions with BatchNorm and a (projected when needed)
    identity shortcut. The input is a tensor or, for the first block, a :class:`CostVolume`, whose
    convolutions are computed by parts (``cost_volume.py``)."""

    def __init__(self, in_channels: int, out_channels: int, dims: int = 2):
        super().__init__()
        if dims not in (2, 3):
            raise ValueError(f"ResidualBlock: dims must be 2 or 3, got {dims}")
        conv, norm = (nn.Conv2d, nn.BatchNorm2d) if dims == 2 else (nn.Conv3d, nn.BatchNorm3d)
        self.conv1 = conv(in_channels, out_channels, 3, padding=1, bias=False)
        self.bn1 = norm(out_channels)
        self.conv2 = conv(out_channels, out_channels, 3, padding=1, bias=False)
        self.bn2 = norm(out_channels)
        self.shortcut = nn.Identity() if in_channels == out_channels else nn.Sequential(
            conv(in_channels, out_channels, 1, bias=False), norm(out_channels))

    def forward(self, x):
        if isinstance(x, CostVolume):
            y = x.conv(self.conv1.weight, padding=self.conv1.padding)
            shortcut = (self.shortcut[1](x.conv(self.shortcut[0].weight)) if isinstance(self.shortcut, nn.Sequential)
                        else x.dense())
        else:
            y, shortcut = self.conv1(x), self.shortcut(x)
        y = torch.relu(self.bn1(y))
        return torch.relu(self.bn2(self.conv2(y)) + shortcut)


class RefineNet(nn.Module):
    """Cost volume (R, C_in, Z, Y, X), or a :class:`CostVolume` of R' objects x T frames
    (R = R' * T), -> residuals (R, 9) and log σ (R, 9).

    Args:
        in_channels: channels of the cost volume.
        block_channels: output channels of each residual block.
        mlp_channels: hidden widths of the MLP (4 layers = 3 hidden + output).
        code_size: number of box attributes (9).
        pooling: ``'flatten' | 'mean'``, see the module docstring.
        spatial_size: (Y, X) cells of the BEV map, required by ``pooling='flatten'``.
        num_3d_blocks: how many of the first blocks are 3D (on the volume, before the height is
            averaged); the paper's net mixes 2D and 3D blocks.
    """

    def __init__(self, in_channels: int, block_channels=(256, 256, 256, 64, 64, 64),
                 mlp_channels=(256, 128, 64), code_size: int = 9, pooling: str = "flatten",
                 spatial_size=None, num_3d_blocks: int = 0):
        super().__init__()
        if pooling not in POOLINGS:
            raise ValueError(f"RefineNet: pooling must be one of {POOLINGS}, got {pooling!r}")
        if pooling == "flatten" and spatial_size is None:
            raise ValueError("RefineNet: pooling='flatten' needs spatial_size=(Y, X) of the local volume")
        if not 0 <= int(num_3d_blocks) <= len(block_channels):
            raise ValueError(f"RefineNet: num_3d_blocks must be in [0, {len(block_channels)}], got {num_3d_blocks}")
        self.pooling = pooling
        blocks, c = [], in_channels
        for k, out in enumerate(block_channels):
            blocks.append(ResidualBlock(c, out, dims=3 if k < num_3d_blocks else 2))
            c = out
        self.blocks3d = nn.Sequential(*blocks[:num_3d_blocks])
        self.blocks = nn.Sequential(*blocks[num_3d_blocks:])
        if pooling == "flatten":
            c = c * int(spatial_size[0]) * int(spatial_size[1])
        layers = []
        for hidden in mlp_channels:
            layers += [nn.Linear(c, hidden), nn.ReLU(inplace=True)]
            c = hidden
        self.mlp = nn.Sequential(*layers)
        self.out = nn.Linear(c, 2 * code_size)
        # Start from "no correction, unit uncertainty" so early iterations do not destroy proposals.
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)
        self.code_size = code_size

    def forward(self, volume):
        if len(self.blocks3d):
            bev = self.blocks3d(volume).mean(dim=2)    # 3D blocks, then average over height: (R, C, Y, X)
        else:
            bev = average_height(volume)
        feat = self.blocks(bev)
        feat = feat.flatten(1) if self.pooling == "flatten" else feat.mean(dim=(2, 3))  # (R, C' [* Y * X])
        out = self.out(self.mlp(feat))
        log_sigma = LOG_SIGMA_BOUND * torch.tanh(out[:, self.code_size:] / LOG_SIGMA_BOUND)
        return out[:, :self.code_size], log_sigma


def average_height(volume):
    """A cost volume's mean over Z: a tensor (R, C, Z, Y, X) -> (R, C, Y, X); a :class:`CostVolume`
    is averaged in its parts (once: an averaged one passes through)."""
    if isinstance(volume, CostVolume):
        return volume if volume.frames.dim() == 5 else volume.mean_height()
    return volume.mean(dim=2)


class DecoupledRefineNet(nn.Module):
    """One :class:`RefineNet` per group of attributes; same interface as a single RefineNet.

    Args:
        groups: disjoint tuples of attribute indices that together cover ``range(code_size)``,
            e.g. ``((0, 1), (2, 3, 4, 5, 6), (7, 8))`` for BEV position / the rest / velocity.
        **kwargs: the arguments of :class:`RefineNet` (``code_size`` included), shared by all.
    """

    def __init__(self, in_channels: int, groups, code_size: int = 9, **kwargs):
        super().__init__()
        groups = [tuple(int(i) for i in g) for g in groups]
        flat = sorted(i for g in groups for i in g)
        if flat != list(range(code_size)):
            raise ValueError(f"DecoupledRefineNet: groups {groups} must split the {code_size} attributes "
                             f"0..{code_size - 1}, each exactly once")
        self.groups = groups
        self.code_size = code_size
        self.nets = nn.ModuleList(RefineNet(in_channels, code_size=len(g), **kwargs) for g in groups)
        # Output column j of the concatenated group outputs holds attribute order[j]; invert it.
        order = torch.tensor([i for g in groups for i in g])
        self.register_buffer("inverse_order", torch.argsort(order), persistent=False)

    def forward(self, volume):
        if isinstance(volume, CostVolume) and not any(len(net.blocks3d) for net in self.nets):
            volume = average_height(volume)        # once for all the nets
        outs = [net(volume) for net in self.nets]
        residuals = torch.cat([r for r, _ in outs], dim=1)[:, self.inverse_order]
        log_sigma = torch.cat([s for _, s in outs], dim=1)[:, self.inverse_order]
        return residuals, log_sigma
