"""``BoxResidualCoder``: box residuals the refinement head predicts,
``(dx, dy, dz, dl, dw, dh, dyaw, dvx, dvy)``.

Position and velocity residuals are differences (metres, m/s); size residuals are log ratios (so
they are scale-free and sizes stay positive); the yaw residual is the wrapped angle difference.

The BEV position and velocity residuals may be expressed in axes turned by a per-box heading
(``axes_yaw``): the axes of a local volume that is not aligned with the reference frame (the
camera-aligned grid of the paper), so that a residual means the same direction in every volume
the head sees.
"""
from __future__ import annotations

import math

import torch

from dort_plugin.registry import TASK_UTILS
from dort_plugin.structures.boxes import limit_yaw, rotate_bev


@TASK_UTILS.register_module()
class BoxResidualCoder:
    """Encodes targets relative to boxes and decodes predicted residuals back to boxes."""

    code_size = 9

    def encode(self, boxes: torch.Tensor, targets: torch.Tensor,
               axes_yaw: torch.Tensor | None = None) -> torch.Tensor:
        """Residuals (R, 9) taking boxes (R, 9) to targets (R, 9); ``axes_yaw`` (R,): the BEV
        position and velocity residuals in axes turned by it (None: the reference frame's)."""
        pos = targets[:, 0:3] - boxes[:, 0:3]
        size = torch.log(targets[:, 3:6].clamp(min=1e-3) / boxes[:, 3:6].clamp(min=1e-3))
        yaw = limit_yaw(targets[:, 6:7] - boxes[:, 6:7])
        vel = targets[:, 7:9] - boxes[:, 7:9]
        if axes_yaw is not None:
            pos = torch.cat([rotate_bev(pos[:, :2], -axes_yaw), pos[:, 2:]], 1)
            vel = rotate_bev(vel, -axes_yaw)
        return torch.cat([pos, size, yaw, vel], dim=1)

    def decode(self, boxes: torch.Tensor, residuals: torch.Tensor,
               axes_yaw: torch.Tensor | None = None) -> torch.Tensor:
        """Boxes (R, 9) moved by residuals (R, 9); exact inverse of :meth:`encode` (same ``axes_yaw``)."""
        pos, vel = residuals[:, 0:3], residuals[:, 7:9]
        if axes_yaw is not None:
            pos = torch.cat([rotate_bev(pos[:, :2], axes_yaw), pos[:, 2:]], 1)
            vel = rotate_bev(vel, axes_yaw)
        pos = boxes[:, 0:3] + pos
        size = boxes[:, 3:6] * torch.exp(residuals[:, 3:6].clamp(max=math.log(10.0)))
        yaw = limit_yaw(boxes[:, 6:7] + residuals[:, 6:7])
        vel = boxes[:, 7:9] + vel
        return torch.cat([pos, size, yaw, vel], dim=1)
