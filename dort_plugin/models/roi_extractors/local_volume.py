"""``LocalVolumeRoIExtractor``: object-wise local 3D volumes sampled from the 2.5D frustum.

DORT (Sec. 4.2) replaces the global BEV volume by one small volume per proposal: a regular grid
of the same metric size for every object, centred on the box centre. Each grid point is projected
into every camera of a frame and the lifted frustum (depth probability ⊗ context) is sampled there
trilinearly; the samples are averaged over the cameras that see the point, and points seen by no
camera get zeros and an invalid mask.

For a past frame (Sec. 3, 4.3.1) the grid of an object is first moved back along the object's
motion (constant velocity: ``p - v * Δt`` in the current reference frame), then by the ego motion
into that frame's reference and cameras. ``motion`` chooses the velocity: ``'pred'`` (the current
estimate), ``'static'`` (zero: the assumption of BEVDet4D / BEVDepth) or ``'gt'`` (the matched
ground-truth velocity; an ablation).

Grid: the paper uses 0.8 m cells over [-5, 5] m horizontally and [-4, 2] m vertically in camera
terms (y down), i.e. z in [-2, 4] m in our z-up reference frame. Each axis gets
``round((hi - lo) / cell)`` cells whose centres split the range evenly.
"""
from __future__ import annotations

import torch
from torch import nn

from dort_plugin.registry import MODELS
from dort_plugin.structures.camera import project_points

from .frustum_sampling import sample_lifted_frustum

MOTIONS = ("pred", "static", "gt")


def _axis_centres(lo: float, hi: float, cell: float) -> torch.Tensor:
    n = max(1, round((hi - lo) / cell))
    step = (hi - lo) / n
    return lo + step * (torch.arange(n, dtype=torch.float32) + 0.5)


@MODELS.register_module()
class LocalVolumeRoIExtractor(nn.Module):
    """Samples a local volume per box from each frame's frustum.

    Args:
        xy_range: horizontal extent (metres) of the grid around the box centre, both x and y.
        z_range: vertical extent (metres, z up) around the box centre.
        cell_size: grid cell size in metres (paper: 0.8).
        align_with_yaw: rotate the grid's x/y axes with the box heading (default: axis-aligned
            with the reference frame, as the paper).
        motion: ``'pred' | 'static' | 'gt'``, see the module docstring.
    """

    def __init__(self, xy_range=(-5.0, 5.0), z_range=(-2.0, 4.0), cell_size=0.8,
                 align_with_yaw=False, motion="pred"):
        super().__init__()
        if motion not in MOTIONS:
            raise ValueError(f"LocalVolumeRoIExtractor: motion must be one of {MOTIONS}, got {motion!r}")
        self.motion = motion
        self.align_with_yaw = align_with_yaw
        xs = _axis_centres(*xy_range, cell_size)
        zs = _axis_centres(*z_range, cell_size)
        gz, gy, gx = torch.meshgrid(zs, xs, xs, indexing="ij")
        self.grid_shape = (len(zs), len(xs), len(xs))  # (Z, Y, X)
        self.register_buffer("offsets", torch.stack([gx, gy, gz], -1).reshape(-1, 3), persistent=False)

    @property
    def num_points(self) -> int:
        return self.offsets.shape[0]

    def grid_points(self, boxes: torch.Tensor) -> torch.Tensor:
        """Grid points (R, P, 3) in the reference frame of boxes (R, 9)."""
        offsets = self.offsets.to(boxes)
        if self.align_with_yaw:
            cos, sin = boxes[:, 6].cos()[:, None], boxes[:, 6].sin()[:, None]
            ox, oy = offsets[None, :, 0], offsets[None, :, 1]
            offsets = torch.stack([ox * cos - oy * sin, ox * sin + oy * cos,
                                   offsets[None, :, 2].expand_as(ox)], -1)
        return boxes[:, None, :3] + offsets

    def forward(self, boxes: torch.Tensor, batch_idx: torch.Tensor, frustum: dict, batch: dict,
                depth_bins, stride: int, gt_velocity: torch.Tensor | None = None):
        """Local volumes of every box in every frame.

        Args:
            boxes: (R, 9) current-frame boxes (reference frame of frame 0).
            batch_idx: (R,) long, the sample each box belongs to.
            frustum: ``depth (B, T, N, D, h, w)`` and ``context (B, T, N, C, h, w)``.
            batch: the collated batch (``cam2ref``, ``ref2cur``, ``intrinsics``, ``ida``,
                ``time_offsets``), see docs/internals.md.
            depth_bins: ``(dmin, dmax, step)`` of the frustum.
            stride: feature stride of the frustum w.r.t. the network's input image.
            gt_velocity: (R, 2) ground-truth velocities, required when ``motion='gt'``.

        Returns:
            volumes: (R, T, C, Z, Y, X) features.
            valid: (R, T, Z, Y, X) bool, the point is seen by at least one camera.
        """
        depth, context = frustum["depth"], frustum["context"]
        B, T, N, D, h, w = depth.shape
        C = context.shape[3]
        R, P = boxes.shape[0], self.num_points
        if R == 0:
            return context.new_zeros(0, T, C, *self.grid_shape), torch.zeros(
                0, T, *self.grid_shape, dtype=torch.bool, device=context.device)
        velocity = self._velocity(boxes, gt_velocity)
        points = self.grid_points(boxes)                                            # (R, P, 3)
        dt = batch["time_offsets"].to(boxes)[batch_idx]                            # (R, T)
        # Constant velocity: the object sat at p - v * Δt in the current reference frame.
        moved = points[:, None] - dt[:, :, None, None] * torch.cat(
            [velocity, velocity.new_zeros(R, 1)], -1)[:, None, None]               # (R, T, P, 3)

        # Camera n of frame t -> current reference frame, then pixels of the network's image.
        cam2cur = batch["ref2cur"].to(boxes)[:, :, None] @ batch["cam2ref"].to(boxes)  # (B, T, N, 4, 4)
        uv, z, in_front = project_points(moved[:, :, None], batch["intrinsics"].to(boxes)[batch_idx],
                                         cam2cur[batch_idx], batch["ida"].to(boxes)[batch_idx])
        # (R, T, N, P, 2) pixels and (R, T, N, P) depths -> feature-cell coordinates (centres at integers)
        u = uv[..., 0] / stride - 0.5
        v = uv[..., 1] / stride - 0.5
        dmin, _, step = depth_bins
        d = (z - dmin) / step - 0.5
        visible = in_front & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1) & (d >= 0) & (d <= D - 1)

        r, t, n, p = visible.nonzero(as_tuple=True)
        view = (batch_idx[r] * T + t) * N + n
        coords = torch.stack([u[r, t, n, p], v[r, t, n, p], d[r, t, n, p]], -1)
        samples = sample_lifted_frustum(depth.reshape(B * T * N, D, h, w),
                                        context.reshape(B * T * N, C, h, w), view, coords)
        slot = (r * T + t) * P + p
        summed = context.new_zeros(R * T * P, C).index_add(0, slot, samples)
        count = visible.sum(2).reshape(-1).to(summed)                               # cameras per point
        volume = summed / count.clamp(min=1)[:, None]
        volume = volume.reshape(R, T, *self.grid_shape, C).permute(0, 1, 5, 2, 3, 4).contiguous()
        valid = (count > 0).reshape(R, T, *self.grid_shape)
        return volume, valid

    def _velocity(self, boxes, gt_velocity):
        if self.motion == "static":
            return boxes.new_zeros(boxes.shape[0], 2)
        if self.motion == "gt":
            if gt_velocity is None:
                raise ValueError("LocalVolumeRoIExtractor(motion='gt') needs gt_velocity (R, 2)")
            return torch.nan_to_num(gt_velocity.to(boxes))
        return boxes[:, 7:9]
