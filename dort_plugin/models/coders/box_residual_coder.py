"""``BoxResidualCoder``: box residuals the refinement head predicts,
``(dx, dy, dz, dl, dw, dh, dyaw, dvx, dvy)``.

Position and velocity residuals are differences (metres, m/s); size residuals are log ratios (so
they are scale-free and sizes stay positive); the yaw residual is the wrapped angle difference.
"""
from __future__ import annotations

import math

import torch

from dort_plugin.registry import TASK_UTILS
from dort_plugin.structures.boxes import limit_yaw


@TASK_UTILS.register_module()
class BoxResidualCoder:
    """Encodes targets relative to boxes and decodes predicted residuals back to boxes."""

    code_size = 9

    def encode(self, boxes: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """Residuals (R, 9) taking boxes (R, 9) to targets (R, 9)."""
        pos = targets[:, 0:3] - boxes[:, 0:3]
        size = torch.log(targets[:, 3:6].clamp(min=1e-3) / boxes[:, 3:6].clamp(min=1e-3))
        yaw = limit_yaw(targets[:, 6:7] - boxes[:, 6:7])
        vel = targets[:, 7:9] - boxes[:, 7:9]
        return torch.cat([pos, size, yaw, vel], dim=1)

    def decode(self, boxes: torch.Tensor, residuals: torch.Tensor) -> torch.Tensor:
        """Boxes (R, 9) moved by residuals (R, 9); exact inverse of :meth:`encode`."""
        pos = boxes[:, 0:3] + residuals[:, 0:3]
        size = boxes[:, 3:6] * torch.exp(residuals[:, 3:6].clamp(max=math.log(10.0)))
        yaw = limit_yaw(boxes[:, 6:7] + residuals[:, 6:7])
        vel = boxes[:, 7:9] + residuals[:, 7:9]
        return torch.cat([pos, size, yaw, vel], dim=1)
