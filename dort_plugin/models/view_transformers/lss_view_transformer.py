"""LSS view transformer with BEVDepth's depth net: lift image features to a frustum, splat to BEV.

The frustum of a camera has one point per (depth bin, feature cell): cell ``(i, j)`` at stride
``s`` sits at augmented pixel ``((j + 0.5) s, (i + 0.5) s)`` and bin ``k`` at depth
``dmin + (k + 0.5) step`` (``docs/internals.md``). Each point is carried to the target BEV frame
by ``inv(ida @ K)`` and ``cam2target``; its feature is ``depth[k] * context`` (outer product) and
the features are sum-pooled into the BEV grid.
"""
from __future__ import annotations

import torch
from torch import nn

from dort_plugin.registry import MODELS
from dort_plugin.structures.camera import augmented_intrinsics
from dort_plugin.utils.precision import float32

from .depth_loss import depth_loss
from .depth_net import CAMERA_PARAM_DIM, DepthNet, camera_params
from .voxel_pooling import grid_size, voxel_pool


def depth_bin_centers(dbound, device=None) -> torch.Tensor:
    """``(D,)`` depths ``dmin + (k + 0.5) * step`` of the bins of ``dbound = (dmin, dmax, step)``."""
    dmin, _, step = dbound
    return dmin + (torch.arange(grid_size(dbound), device=device, dtype=torch.float32) + 0.5) * step


@float32  # geometry: half precision would move far points across BEV cell borders
def frustum_points(intrinsics: torch.Tensor, ida: torch.Tensor, cam2target: torch.Tensor,
                   feat_hw: tuple, stride: int, dbound) -> torch.Tensor:
    """Target-frame coordinates of every frustum point of every camera.

    Args:
        intrinsics: ``(..., 3, 3)`` original ``K``.
        ida: ``(..., 3, 3)`` image augmentation (network intrinsics are ``ida @ K``).
        cam2target: ``(..., 4, 4)`` camera -> target frame.
        feat_hw: ``(h, w)`` of the feature map.
        stride: feature stride in augmented pixels.
        dbound: ``(dmin, dmax, step)``.

    Returns:
        ``(..., D, h, w, 3)`` points in the target frame, metres.
    """
    h, w = feat_hw
    dev = cam2target.device
    depth = depth_bin_centers(dbound, dev)
    v = (torch.arange(h, device=dev, dtype=torch.float32) + 0.5) * stride
    u = (torch.arange(w, device=dev, dtype=torch.float32) + 0.5) * stride
    d, vv, uu = torch.meshgrid(depth, v, u, indexing="ij")
    # Homogeneous pixels scaled by depth: (u d, v d, d), so that inv(ida @ K) gives camera xyz.
    pix = torch.stack([uu * d, vv * d, d], dim=-1)  # (D, h, w, 3)
    # float32 whatever the inputs (as before the decorator, which only acts under autocast).
    cam2target = cam2target.float()
    img2cam = torch.linalg.inv(augmented_intrinsics(intrinsics.float(), ida.float()))
    rot = cam2target[..., :3, :3] @ img2cam
    lead = rot.shape[:-2]
    pts = torch.einsum("...ij,pj->...pi", rot, pix.view(-1, 3)) + cam2target[..., None, :3, 3]
    return pts.view(*lead, *pix.shape)


def lift_frustum(depth: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
    """The outer product ``depth (B, N, D, h, w)`` x ``context (B, N, C, h, w)`` ->
    ``(B, N, D, h, w, C)``, laid out so that it flattens for the pooling without a copy: the
    context goes channels-last first (a D-times smaller copy than the product's)."""
    return depth[..., None] * context.permute(0, 1, 3, 4, 2).contiguous()[:, :, None]


@MODELS.register_module()
class LSSViewTransformer(nn.Module):
    """Depth net + lift + voxel pooling (BEVDepth's ``LSSFPN`` without its image trunk).

    Args:
        in_channels: channels of the image feature map.
        mid_channels: width of the depth net.
        context_channels: channels ``C`` of the context (and of the BEV map).
        dbound: depth bins ``(dmin, dmax, step)`` (paper: ``(2.0, 58.0, 0.5)`` as BEVDepth).
        xbound, ybound, zbound: BEV grid ``(min, max, step)`` in metres; ``zbound`` is one slab.
        stride: feature stride of the image features.
        num_depth_blocks: residual blocks of the depth branch.
        with_aspp: ASPP block in the depth branch (BEVDepth's setting).

    Shapes:
        see :meth:`lift` and :meth:`splat`.
    """

    def __init__(self, in_channels: int, mid_channels: int = 256, context_channels: int = 80,
                 dbound=(2.0, 58.0, 0.5), xbound=(-51.2, 51.2, 0.8), ybound=(-51.2, 51.2, 0.8),
                 zbound=(-5.0, 3.0, 8.0), stride: int = 16, num_depth_blocks: int = 2,
                 with_aspp: bool = False):
        super().__init__()
        self.dbound = tuple(dbound)
        self.xbound, self.ybound, self.zbound = tuple(xbound), tuple(ybound), tuple(zbound)
        self.stride = stride
        self.num_bins = grid_size(self.dbound)
        self.context_channels = context_channels
        self.depth_net = DepthNet(in_channels, mid_channels, context_channels, self.num_bins,
                                  num_depth_blocks, with_aspp, CAMERA_PARAM_DIM)

    @property
    def bev_shape(self) -> tuple:
        """``(ny, nx)`` of the BEV grid."""
        return grid_size(self.ybound), grid_size(self.xbound)

    def lift(self, img_feats: torch.Tensor, intrinsics: torch.Tensor, ida: torch.Tensor,
             cam2ref: torch.Tensor, bda: torch.Tensor) -> dict:
        """Depth distribution and context of each camera.

        Args:
            img_feats: ``(..., C_in, h, w)`` image features (any leading dims, e.g. ``B, N``).
            intrinsics, ida: ``(..., 3, 3)``; cam2ref: ``(..., 4, 4)``; bda: broadcastable ``(..., 4, 4)``.

        Returns:
            dict ``depth (..., D, h, w)`` softmax over bins, ``context (..., C, h, w)``.
        """
        lead, (c, h, w) = img_feats.shape[:-3], img_feats.shape[-3:]
        cam = camera_params(intrinsics, ida, cam2ref, bda).reshape(-1, CAMERA_PARAM_DIM)
        logits, context = self.depth_net(img_feats.reshape(-1, c, h, w), cam.to(img_feats.dtype))
        return dict(depth=logits.softmax(dim=1).view(*lead, self.num_bins, h, w),
                    context=context.view(*lead, self.context_channels, h, w))

    @float32
    def splat(self, depth: torch.Tensor, context: torch.Tensor, intrinsics: torch.Tensor,
              ida: torch.Tensor, cam2target: torch.Tensor) -> torch.Tensor:
        """Outer-product lift of the frustum and sum-pooling into the BEV grid of the target frame.

        Args:
            depth: ``(B, N, D, h, w)``; context: ``(B, N, C, h, w)``.
            intrinsics, ida: ``(B, N, 3, 3)``; cam2target: ``(B, N, 4, 4)``.

        Returns:
            ``(B, C, ny, nx)`` BEV features.
        """
        b, n, d, h, w = depth.shape
        pts = frustum_points(intrinsics, ida, cam2target, (h, w), self.stride, self.dbound)
        lifted = lift_frustum(depth, context)
        return voxel_pool(pts.reshape(b, -1, 3), lifted.reshape(b, n * d * h * w, -1),
                          self.xbound, self.ybound, self.zbound)

    def loss(self, depth: torch.Tensor, depth_gt: torch.Tensor) -> torch.Tensor:
        """BEVDepth depth loss. ``depth (..., D, h, w)``, ``depth_gt (..., H, W)`` -> scalar.

        ``depth_gt`` is per image pixel (``H = h * stride``), min-pooled here, or already pooled
        to the feature cells by the loader (``H = h``: ``PointsToDepthTargets(downsample=stride)``).
        """
        d, h, w = depth.shape[-3:]
        size = tuple(depth_gt.shape[-2:])
        if size == (h * self.stride, w * self.stride):
            pool = self.stride
        elif size == (h, w):
            pool = 1
        else:
            raise ValueError(
                f"depth_gt is {size[0]}x{size[1]}: expected the image size {h * self.stride}x{w * self.stride} or the "
                f"depth net's {h}x{w} cells (stride {self.stride}); PointsToDepthTargets(downsample=...) must be "
                f"1 or {self.stride}")
        return depth_loss(depth.reshape(-1, d, h, w), depth_gt.reshape(-1, *size), pool, self.dbound)
