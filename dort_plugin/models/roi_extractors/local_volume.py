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
ground-truth velocity; an ablation). ``with_static=True`` (not in the paper) also samples each past
frame under the static warp and stacks the two volumes along the channels (C -> 2C), so RefineNet
sees where the object's motion puts it *and* where it was displaced to by that motion
(docs/results.md, "Lever 9"). ``depth_temperature`` > 1 (not in the paper) widens the frustum's
depth distribution before sampling, ``softmax(log p / τ)`` along the bins (for a softmax ``p`` the
detector's logits divided by τ), meant to let the frames' rays overlap at the true position where
the detector is confidently wrong about an object's depth. Measured (docs/results.md, "Lever 14"):
no gain with the true motion, worse with the static and predicted ones.

Grid: the paper uses 0.8 m cells over X, Z in [-5, 5] m and Y in [-4, 2] m in the axes of a camera
(y down), i.e. z in [-2, 4] m in our z-up reference frame. ``axes`` chooses the horizontal axes:
``'ego'`` (the reference frame's, the default of the configs), ``'camera'`` (the paper's: each box's
grid turned to the camera that sees its centre best, the camera's depth axis as the grid's x; the
vertical stays the reference frame's z, as the rig's cameras are level) or ``'yaw'`` (the box's
heading). ``cells`` chooses how a range that is not a multiple of the cell size is covered:
``'fit'`` (the default) splits it into ``round((hi - lo) / cell)`` equal cells (10 m / 0.8 m: 12
cells of 0.833 m, 6 m: 8 of 0.75 m); ``'exact'`` keeps cells of exactly ``cell`` metres,
``ceil((hi - lo) / cell)`` of them centred on the range's middle (13 x 13 x 8 cells of 0.8 m over
10.4 m x 10.4 m x 6.4 m, a cell centred on the box centre).
"""
from __future__ import annotations

import math

import torch
from torch import nn

from dort_plugin.registry import MODELS
from dort_plugin.structures.boxes import rotate_bev
from dort_plugin.structures.camera import project_points
from dort_plugin.utils.precision import float32

from .frustum_sampling import pool_lifted_frustum

MOTIONS = ("pred", "static", "gt")
AXES = ("ego", "camera", "yaw")
CELLS = ("fit", "exact")


def _axis_centres(lo: float, hi: float, cell: float, cells: str = "fit") -> torch.Tensor:
    """Cell centres along one axis of the range [lo, hi] (see the module docstring)."""
    if cells == "exact":
        n = max(1, math.ceil((hi - lo) / cell - 1e-6))
        return 0.5 * (lo + hi) + cell * (torch.arange(n, dtype=torch.float32) - 0.5 * (n - 1))
    n = max(1, round((hi - lo) / cell))
    step = (hi - lo) / n
    return lo + step * (torch.arange(n, dtype=torch.float32) + 0.5)


def best_camera_yaw(centres: torch.Tensor, cam2ref: torch.Tensor) -> torch.Tensor:
    """Heading (R,) in the reference frame of the camera that sees each centre best: the one whose
    optical axis points closest to the centre (largest cosine in the ground plane).

    Args:
        centres: (R, 3) box centres.
        cam2ref: (R, N, 4, 4) each box's sample's cameras (OpenCV axes, z forward).
    """
    axis = cam2ref[..., :2, 2]                                              # (R, N, 2) optical axes
    to_box = centres[:, None, :2] - cam2ref[..., :2, 3]                    # (R, N, 2)
    cos = (axis * to_box).sum(-1) / (axis.norm(dim=-1) * to_box.norm(dim=-1)).clamp(min=1e-6)
    best = cos.argmax(dim=1)
    chosen = axis[torch.arange(len(best), device=best.device), best]
    return torch.atan2(chosen[:, 1], chosen[:, 0])


def temper_depth(depth: torch.Tensor, temperature: float) -> torch.Tensor:
    """Depth distributions (B, T, N, D, h, w) raised to ``1 / temperature`` and renormalised over
    the D bins, keeping each cell's total (0 for the empty cells of a missing frame)."""
    total = depth.sum(dim=3, keepdim=True)
    tempered = torch.softmax(depth.clamp_min(1e-12).log() / temperature, dim=3)
    return tempered * total


@MODELS.register_module()
class LocalVolumeRoIExtractor(nn.Module):
    """Samples a local volume per box from each frame's frustum.

    Args:
        xy_range: horizontal extent (metres) of the grid around the box centre, both x and y.
        z_range: vertical extent (metres, z up) around the box centre.
        cell_size: grid cell size in metres (paper: 0.8).
        axes: the grid's horizontal axes, ``'ego' | 'camera' | 'yaw'`` (see the module docstring;
            the paper's are the camera's).
        cells: ``'fit' | 'exact'``, how the ranges are split into cells (module docstring).
        motion: ``'pred' | 'static' | 'gt'``, see the module docstring.
        min_speed: with ``motion='pred'``, a predicted speed below this (m/s) warps as static:
            a parked object's predicted velocity is noise, and the static warp is exact for it
            (0: every predicted velocity warps; not in the paper).
        with_static: each frame's volume is ``[V_motion, V_static]`` (2C channels): the volume
            warped by ``motion`` and the one warped by the ego motion alone (for the current frame
            the same volume twice). Not in the paper.
        depth_temperature: τ > 0 of the depth distribution sampled (module docstring); 1 samples the
            frustum as it is. Not in the paper.
    """

    def __init__(self, xy_range=(-5.0, 5.0), z_range=(-2.0, 4.0), cell_size=0.8, axes="ego",
                 cells="fit", motion="pred", min_speed: float = 0.0, with_static: bool = False,
                 depth_temperature: float = 1.0):
        super().__init__()
        for name, value, allowed in (("motion", motion, MOTIONS), ("axes", axes, AXES), ("cells", cells, CELLS)):
            if value not in allowed:
                raise ValueError(f"LocalVolumeRoIExtractor: {name} must be one of {allowed}, got {value!r}")
        if not float(min_speed) >= 0.0:
            raise ValueError(f"LocalVolumeRoIExtractor: min_speed must be >= 0 (m/s), got {min_speed!r}")
        if not isinstance(with_static, bool):
            raise ValueError(f"LocalVolumeRoIExtractor: with_static must be True or False, got {with_static!r}")
        finite_number = isinstance(depth_temperature, (int, float)) and not isinstance(depth_temperature, bool)
        if not (finite_number and 0.0 < float(depth_temperature) < math.inf):
            raise ValueError(f"LocalVolumeRoIExtractor: depth_temperature must be a finite number > 0, "
                             f"got {depth_temperature!r}")
        self.motion, self.axes, self.min_speed, self.with_static = motion, axes, float(min_speed), with_static
        self.depth_temperature = float(depth_temperature)
        xs = _axis_centres(*xy_range, cell_size, cells)
        zs = _axis_centres(*z_range, cell_size, cells)
        gz, gy, gx = torch.meshgrid(zs, xs, xs, indexing="ij")
        self.grid_shape = (len(zs), len(xs), len(xs))  # (Z, Y, X)
        self.register_buffer("offsets", torch.stack([gx, gy, gz], -1).reshape(-1, 3), persistent=False)

    @property
    def num_points(self) -> int:
        return self.offsets.shape[0]

    def out_channels(self, context_channels: int) -> int:
        """Channels of a volume sampled from a frustum of ``context_channels``."""
        return context_channels * (2 if self.with_static else 1)

    def grid_yaw(self, boxes: torch.Tensor, cam2ref: torch.Tensor | None = None) -> torch.Tensor | None:
        """Heading (R,) of each box's grid axes in the reference frame, or None for ``axes='ego'``
        (the reference frame's own axes). ``axes='camera'`` needs each box's current cameras
        ``cam2ref`` (R, N, 4, 4)."""
        if self.axes == "ego":
            return None
        if self.axes == "camera":
            if cam2ref is None:
                raise ValueError("LocalVolumeRoIExtractor(axes='camera') needs the cameras (cam2ref)")
            return best_camera_yaw(boxes[:, :3], cam2ref.to(boxes))
        return boxes[:, 6]

    def grid_points(self, boxes: torch.Tensor, cam2ref: torch.Tensor | None = None) -> torch.Tensor:
        """Grid points (R, P, 3) in the reference frame of boxes (R, 9), in the axes of
        :meth:`grid_yaw`."""
        offsets = self.offsets.to(boxes)
        heading = self.grid_yaw(boxes, cam2ref)
        if heading is None:
            return boxes[:, None, :3] + offsets
        turned = rotate_bev(offsets[None, :, :2], heading[:, None])                   # (R, P, 2)
        offsets = torch.cat([turned, offsets[None, :, 2:].expand(len(boxes), -1, -1)], -1)
        return boxes[:, None, :3] + offsets

    @float32
    def forward(self, boxes: torch.Tensor, batch_idx: torch.Tensor, frustum: dict, batch: dict,
                depth_bins, stride: int, gt_velocity: torch.Tensor | None = None, motion: str | None = None,
                gt_rows: torch.Tensor | None = None):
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
            motion: this call's object motion instead of the extractor's own (``DORT.train_motion``).
            gt_rows: (R,) bool, boxes warped by ``gt_velocity`` whatever the motion
                (``DORT.train_gt_motion_prob``); None: none.

        Returns:
            volumes: (R, T, C, Z, Y, X) features (2C channels with ``with_static``).
            valid: (R, T, Z, Y, X) bool, the point is seen by at least one camera (under ``motion``).
        """
        depth, context = frustum["depth"], frustum["context"]
        T, C = depth.shape[1], context.shape[3]
        R = boxes.shape[0]
        if R == 0:
            return context.new_zeros(0, T, self.out_channels(C), *self.grid_shape), torch.zeros(
                0, T, *self.grid_shape, dtype=torch.bool, device=context.device)
        velocity = self._velocity(boxes, gt_velocity, motion or self.motion)
        if gt_rows is not None:
            if gt_velocity is None:
                raise ValueError("LocalVolumeRoIExtractor: gt_rows needs gt_velocity (R, 2)")
            velocity = torch.where(gt_rows[:, None], torch.nan_to_num(gt_velocity.to(boxes)), velocity)
        points = self.grid_points(boxes, batch["cam2ref"][batch_idx, 0])            # (R, P, 3)
        dt = batch["time_offsets"].to(boxes)[batch_idx]                            # (R, T)
        # Constant velocity: the object sat at p - v * Δt in the current reference frame.
        moved = points[:, None] - dt[:, :, None, None] * torch.cat(
            [velocity, velocity.new_zeros(R, 1)], -1)[:, None, None]               # (R, T, P, 3)
        frames = torch.arange(T, device=boxes.device)
        if self.with_static:
            # The past frames once more, unmoved (one pooling for both); the current frame needs no warp.
            moved = torch.cat([moved, points[:, None].expand(R, T - 1, -1, -1)], dim=1)
            frames = torch.cat([frames, frames[1:]])
        if self.depth_temperature != 1.0:
            frustum = dict(frustum, depth=temper_depth(depth, self.depth_temperature))
        volume, valid = self._pool(moved, frames, batch_idx, frustum, batch, depth_bins, stride)
        if self.with_static:
            static = torch.cat([volume[:, :1], volume[:, T:]], dim=1)
            volume, valid = torch.cat([volume[:, :T], static], dim=2), valid[:, :T]
        return volume, valid

    def _pool(self, points, frames, batch_idx, frustum, batch, depth_bins, stride):
        """The frustum pooled at ``points`` (R, F, P, 3) (current reference frame), point row f in
        frame ``frames[f]``: volumes (R, F, C, Z, Y, X) and valid (R, F, Z, Y, X)."""
        depth, context = frustum["depth"], frustum["context"]
        B, T, N, D, h, w = depth.shape
        C = context.shape[3]
        R, F, P = points.shape[:3]
        # Camera n of frame t -> current reference frame, then pixels of the network's image.
        cam2cur = (batch["ref2cur"].to(points)[:, :, None] @ batch["cam2ref"].to(points))[:, frames]  # (B, F, N, 4, 4)
        uv, z, in_front = project_points(points[:, :, None], batch["intrinsics"].to(points)[batch_idx][:, frames],
                                         cam2cur[batch_idx], batch["ida"].to(points)[batch_idx][:, frames])
        # (R, F, N, P, 2) pixels and (R, F, N, P) depths -> feature-cell coordinates (centres at integers)
        u = uv[..., 0] / stride - 0.5
        v = uv[..., 1] / stride - 0.5
        dmin, _, step = depth_bins
        d = (z - dmin) / step - 0.5
        visible = in_front & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1) & (d >= 0) & (d <= D - 1)

        # (point, camera) pairs in the order of the points, (r, f, p), each point's cameras together:
        # a point's volume cell is the mean of its cameras' samples, one bag of the pooling.
        r, f, p, n = visible.permute(0, 1, 3, 2).nonzero(as_tuple=True)
        view = (batch_idx[r] * T + frames[f]) * N + n
        coords = torch.stack([u[r, f, n, p], v[r, f, n, p], d[r, f, n, p]], -1)
        slot = (r * F + f) * P + p
        count = visible.sum(2).reshape(-1)                                           # cameras per point
        volume = pool_lifted_frustum(depth.reshape(B * T * N, D, h, w), context.reshape(B * T * N, C, h, w),
                                     view, coords, slot, R * F * P, 1.0 / count[slot].to(coords))
        volume = volume.reshape(R, F, *self.grid_shape, C).permute(0, 1, 5, 2, 3, 4).contiguous()
        valid = (count > 0).reshape(R, F, *self.grid_shape)
        return volume, valid

    def _velocity(self, boxes, gt_velocity, motion: str):
        if motion not in MOTIONS:
            raise ValueError(f"LocalVolumeRoIExtractor: motion must be one of {MOTIONS}, got {motion!r}")
        if motion == "static":
            return boxes.new_zeros(boxes.shape[0], 2)
        if motion == "gt":
            if gt_velocity is None:
                raise ValueError("LocalVolumeRoIExtractor(motion='gt') needs gt_velocity (R, 2)")
            return torch.nan_to_num(gt_velocity.to(boxes))
        velocity = boxes[:, 7:9]
        if self.min_speed > 0:
            velocity = torch.where(velocity.norm(dim=1, keepdim=True) < self.min_speed,
                                   torch.zeros_like(velocity), velocity)
        return velocity
