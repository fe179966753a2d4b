"""``NearestCenterAssigner``: each proposal takes the nearest ground truth of its class in BEV.

DORT's proposal-to-target assignment (paper Sec. 4.3.2: a refined box is supervised by the ground
truth it belongs to). A proposal is matched when the BEV distance between its centre and that of
the nearest same-class ground-truth box is below ``max_distance``; several proposals may share one
ground truth (each is refined towards it).
"""
from __future__ import annotations

import torch

from dort_plugin.registry import TASK_UTILS


@TASK_UTILS.register_module()
class NearestCenterAssigner:
    """Nearest same-class ground truth within ``max_distance`` metres (BEV centre distance).

    Args:
        max_distance: a proposal farther than this from every ground truth of its class is
            unmatched.
    """

    def __init__(self, max_distance: float = 2.0):
        if max_distance <= 0:
            raise ValueError(f"NearestCenterAssigner: max_distance={max_distance} must be > 0")
        self.max_distance = float(max_distance)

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
            dist = torch.cdist(boxes[rows, :2], gt[:, :2].to(boxes))
            dist = dist.masked_fill(labels[rows, None] != gt_lab[None].to(labels), float("inf"))
            best, idx = dist.min(dim=1)
            ok = best < self.max_distance
            targets[rows[ok]] = gt[idx[ok]].to(boxes)
            matched[rows[ok]] = True
        return targets, matched
