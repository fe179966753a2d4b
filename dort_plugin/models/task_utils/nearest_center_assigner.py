"""``NearestCenterAssigner``: each proposal takes the nearest ground truth of its class in BEV.

DORT's proposal-to-target assignment (paper Sec. 4.3.2: a refined box is supervised by the ground
truth it belongs to). A proposal is matched when the BEV distance between its centre and that of
the nearest same-class ground-truth box is below ``max_distance``; several proposals may share one
ground truth (each is refined towards it). ``max_distance`` may be one radius or one per class
(class-aware, e.g. larger for large vehicles, whose camera depth errors are larger): only matched
proposals have a target, so the radius decides which of a weak detector's proposals are trained.
"""
from __future__ import annotations

import torch

from dort_plugin.registry import TASK_UTILS


@TASK_UTILS.register_module()
class NearestCenterAssigner:
    """Nearest same-class ground truth within ``max_distance`` metres (BEV centre distance).

    Args:
        max_distance: metres, one radius or a sequence with one per class index; a proposal
            farther than its class's radius from every ground truth of its class is unmatched.
    """

    def __init__(self, max_distance: float | tuple = 2.0):
        radii = [float(r) for r in (max_distance if isinstance(max_distance, (list, tuple)) else [max_distance])]
        if not radii or any(not r > 0 for r in radii):
            raise ValueError(f"NearestCenterAssigner: max_distance={max_distance} must be > 0 (each class's)")
        self.max_distance = radii[0] if not isinstance(max_distance, (list, tuple)) else tuple(radii)

    def _radius(self, labels: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        """The matching radius of each proposal (R,), by its class."""
        if not isinstance(self.max_distance, tuple):
            return like.new_full(labels.shape, self.max_distance)
        radii = like.new_tensor(self.max_distance)
        if len(labels) and int(labels.max()) >= len(radii):
            raise ValueError(f"NearestCenterAssigner: {len(radii)} radii for class index {int(labels.max())}")
        return radii[labels]

    def assign(self, boxes: torch.Tensor, labels: torch.Tensor, batch_idx: torch.Tensor,
               gt_boxes: list, gt_labels: list) -> tuple:
        """Targets of a flat set of proposals from several samples.

        Args:
            boxes: (R, 9) proposals; labels: (R,) their classes; batch_idx: (R,) their sample.
            gt_boxes: list over B of (M_b, 9) ground truth in the proposals' frame;
                gt_labels: list over B of (M_b,).

        Returns:
            targets (R, 9) (zeros where unmatched) and matched (R,) bool.
        """
        targets = boxes.new_zeros(boxes.shape)
        matched = torch.zeros(len(boxes), dtype=torch.bool, device=boxes.device)
        for b, (gt, gt_lab) in enumerate(zip(gt_boxes, gt_labels)):
            rows = (batch_idx == b).nonzero(as_tuple=True)[0]
            if len(rows) == 0 or len(gt) == 0:
                continue
            gt = gt.to(boxes)  # ground truth may come on another device than the proposals
            dist = torch.cdist(boxes[rows, :2], gt[:, :2])
            dist = dist.masked_fill(labels[rows, None] != gt_lab[None].to(labels), float("inf"))
            best, idx = dist.min(dim=1)
            ok = best < self._radius(labels[rows], best)
            targets[rows[ok]] = gt[idx[ok]]
            matched[rows[ok]] = True
        return targets, matched
