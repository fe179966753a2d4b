"""``ProposalJitter``: new training proposals every step from the same detector outputs.

DORT's refinement trains on a frozen detector's proposals, which the detector cache serves
unchanged in every epoch: the same few hundred boxes with the same errors, so a longer schedule
memorises their residuals instead of learning to read the cost volumes (docs/results.md, "The three
motions at 1000 iterations"). Jittering each matched proposal by a small Gaussian step, new in
every step, keeps the detector's error distribution (the jitter is added to its errors) and gives
the refinement new residuals to read, as two-stage detectors jitter their RoIs. The velocity jitter
matters most for the ``pred`` object motion: the past frames are sampled where the velocity puts
the object, so a wrong velocity shows as a misaligned past volume that the net learns to correct.

``target_velocity_prob`` gives that fraction of the matched proposals the velocity of their target
plus Gaussian noise (``target_velocity_std``) instead of the detector's: with the ``pred`` motion
their past frames are nearly lined up, as in the ``gt`` model that places the moving objects best,
while the net still sees, and must correct, a velocity error. It is a middle way between training
on the detector's velocities alone and teacher forcing (``DORT.train_motion='gt'``, which never
learns the velocity).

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
        target_velocity_prob: the probability that a proposal's velocity is replaced by its
            target's before the jitter (0: never; then no random numbers are drawn for it).
        target_velocity_std: m/s, on vx and vy each, of the noise added to a replaced velocity.
    """

    def __init__(self, center_std: float = 0.0, z_std: float = 0.0, size_rel_std: float = 0.0,
                 yaw_std: float = 0.0, velocity_std: float = 0.0, target_velocity_prob: float = 0.0,
                 target_velocity_std: float = 0.0):
        stds = dict(center_std=center_std, z_std=z_std, size_rel_std=size_rel_std, yaw_std=yaw_std,
                    velocity_std=velocity_std, target_velocity_std=target_velocity_std)
        bad = {k: v for k, v in stds.items() if not float(v) >= 0}
        if bad:
            raise ValueError(f"ProposalJitter: standard deviations must be >= 0, got {bad}")
        if not 0.0 <= float(target_velocity_prob) <= 1.0:
            raise ValueError(f"ProposalJitter: target_velocity_prob must be in [0, 1], got {target_velocity_prob!r}")
        self.center_std, self.z_std, self.size_rel_std = float(center_std), float(z_std), float(size_rel_std)
        self.yaw_std, self.velocity_std = float(yaw_std), float(velocity_std)
        self.target_velocity_prob, self.target_velocity_std = float(target_velocity_prob), float(target_velocity_std)

    def __call__(self, boxes: torch.Tensor, targets: torch.Tensor | None = None) -> torch.Tensor:
        """(R, 9) boxes -> a jittered copy (R, 9); ``targets`` (R, 9), the matched ground truth, is
        needed when ``target_velocity_prob > 0``."""
        if self.target_velocity_prob > 0:
            boxes = self.with_target_velocity(boxes, targets)
        std = boxes.new_tensor([self.center_std, self.center_std, self.z_std, 0.0, 0.0, 0.0,
                                self.yaw_std, self.velocity_std, self.velocity_std])
        noise = torch.randn(boxes.shape, device=boxes.device).to(boxes)
        out = boxes + noise * std
        size = slice(B.L, B.H + 1)
        out[:, size] = boxes[:, size] * torch.exp(self.size_rel_std * noise[:, size])
        out[:, B.YAW] = B.limit_yaw(out[:, B.YAW])
        return out

    def with_target_velocity(self, boxes: torch.Tensor, targets: torch.Tensor | None) -> torch.Tensor:
        """A copy of ``boxes`` in which each box, with probability ``target_velocity_prob``, has its
        target's velocity plus N(0, ``target_velocity_std``^2) per axis."""
        if targets is None or targets.shape != boxes.shape:
            raise ValueError("ProposalJitter(target_velocity_prob > 0) needs the matched targets, of the "
                             f"boxes' shape {tuple(boxes.shape)}; got "
                             f"{None if targets is None else tuple(targets.shape)}")
        vel = slice(B.VX, B.VY + 1)
        replace = torch.rand(len(boxes), device=boxes.device) < self.target_velocity_prob
        noise = torch.randn(len(boxes), 2, device=boxes.device).to(boxes)
        out = boxes.clone()
        out[:, vel] = torch.where(replace[:, None], targets[:, vel] + self.target_velocity_std * noise, boxes[:, vel])
        return out

    def __repr__(self) -> str:
        return (f"ProposalJitter(center_std={self.center_std}, z_std={self.z_std}, size_rel_std={self.size_rel_std}, "
                f"yaw_std={self.yaw_std}, velocity_std={self.velocity_std}, "
                f"target_velocity_prob={self.target_velocity_prob}, target_velocity_std={self.target_velocity_std})")
