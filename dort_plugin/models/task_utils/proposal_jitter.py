"""``ProposalJitter``: new training proposals every step from the same detector outputs.

DORT's refinement trains on a frozen detector's proposals, which the detector cache serves
unchanged in every epoch: the same few hundred boxes with the same errors, so a longer schedule
memorises their residuals instead of learning to read the cost volumes (docs/results.md, "The three
motions at 1000 iterations"). Jittering each matched proposal by a small Gaussian step, new in
every step, keeps the detector's error distribution (the jitter is added to its errors) and gives
the refinement new residuals to read, as two-stage detectors jitter their RoIs. The velocity jitter
matters most for the ``pred`` object motion: the past frames are sampled where the velocity puts
the object, so a wrong velocity shows as a misaligned past volume that the net learns to correct.

The targets need no change: the head encodes each iteration's residual against the box that
iteration started from. The noise comes from torch's global generator, which the runner seeds and
checkpoints, so a seed fixes it and a resumed run draws the same noise.
"""
from __future__ import annotations

import torch

from dort_plugin.registry import TASK_UTILS
from dort_plugin.structures import boxes as B


@TASK_UTILS.register_module()
class ProposalJitter:
    """Gaussian jitter of (R, 9) boxes: BEV centre, height, size (relative), yaw and velocity.

    Args:
        center_std: metres, on x and y each.
        z_std: metres.
        size_rel_std: relative std of each of l, w, h (the size is scaled by ``exp`` of it,
            so it stays positive).
        yaw_std: radians (the yaw is wrapped back to [-pi, pi)).
        velocity_std: m/s, on vx and vy each.
    """

    def __init__(self, center_std: float = 0.0, z_std: float = 0.0, size_rel_std: float = 0.0,
                 yaw_std: float = 0.0, velocity_std: float = 0.0):
        stds = dict(center_std=center_std, z_std=z_std, size_rel_std=size_rel_std, yaw_std=yaw_std,
                    velocity_std=velocity_std)
        bad = {k: v for k, v in stds.items() if not float(v) >= 0}
        if bad:
            raise ValueError(f"ProposalJitter: standard deviations must be >= 0, got {bad}")
        self.center_std, self.z_std, self.size_rel_std = float(center_std), float(z_std), float(size_rel_std)
        self.yaw_std, self.velocity_std = float(yaw_std), float(velocity_std)

    def __call__(self, boxes: torch.Tensor) -> torch.Tensor:
        """(R, 9) boxes -> a jittered copy (R, 9)."""
        std = boxes.new_tensor([self.center_std, self.center_std, self.z_std, 0.0, 0.0, 0.0,
                                self.yaw_std, self.velocity_std, self.velocity_std])
        noise = torch.randn(boxes.shape, device=boxes.device).to(boxes)
        out = boxes + noise * std
        size = slice(B.L, B.H + 1)
        out[:, size] = boxes[:, size] * torch.exp(self.size_rel_std * noise[:, size])
        out[:, B.YAW] = B.limit_yaw(out[:, B.YAW])
        return out

    def __repr__(self) -> str:
        return (f"ProposalJitter(center_std={self.center_std}, z_std={self.z_std}, size_rel_std={self.size_rel_std}, "
                f"yaw_std={self.yaw_std}, velocity_std={self.velocity_std})")
