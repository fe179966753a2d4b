"""CenterPoint head on a BEV map: class heatmaps plus per-cell box regression.

Targets follow CenterPoint: a Gaussian peak per box on its class's heatmap (radius from the box
size, CenterNet's bound) and, at the peak cell, the coder's 10 regression targets. Losses (from
``MODELS``): Gaussian focal loss on the heatmap over the number of peaks, weighted L1 on the
regression at the peak cells over the number of boxes.
Inference: optional max-pool peak picking, top-K decoding and circle NMS per class.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from dort_plugin.registry import MODELS, TASK_UTILS
from dort_plugin.structures.nms import circle_nms
from dort_plugin.utils.precision import float32

from ..task_utils.gaussian import draw_gaussian, gaussian_radius

#: Regression branches and their channels, in the coder's CODE_LAYOUT order.
REG_BRANCHES = (("reg", 2), ("height", 1), ("dim", 3), ("rot", 2), ("vel", 2))


def _branch(in_ch: int, mid: int, out_ch: int, bias: float = 0.0) -> nn.Sequential:
    """Conv-BN-ReLU then a 3x3 output conv whose bias starts at ``bias``."""
    conv = nn.Conv2d(mid, out_ch, 3, padding=1)
    nn.init.constant_(conv.bias, bias)
    return nn.Sequential(nn.Conv2d(in_ch, mid, 3, padding=1, bias=False), nn.BatchNorm2d(mid),
                         nn.ReLU(inplace=True), conv)


@MODELS.register_module()
class CenterPointHead(nn.Module):
    """Single-group CenterPoint head for all classes.

    Args:
        in_channels: channels of the BEV feature map.
        num_classes: heatmap channels (10 nuScenes classes).
        shared_channels: width of the shared 3x3 conv.
        head_channels: width inside each branch.
        bbox_coder: config of a coder in ``TASK_UTILS`` (default ``CenterPointBBoxCoder``).
        gaussian_overlap: IoU bound of the Gaussian radius.
        min_radius: smallest Gaussian radius in cells.
        code_weights: L1 weight of each of the 10 regression channels.
        loss_heatmap: config of the heatmap loss (called with ``avg_factor`` = number of peaks).
        loss_bbox: config of the regression loss (``weight`` = mask x code weights,
            ``avg_factor`` = number of boxes).
        max_pool_kernel: kernel of the peak picking at inference (0 disables it).
        nms_radius: circle-NMS radius per class in metres (``None`` disables NMS).
        post_max_size: boxes kept per sample after NMS.

    Shapes:
        ``forward``: ``(B, in_channels, H, W)`` -> dict ``heatmap (B, num_classes, H, W)`` logits
        and ``reg (B, 2, H, W)``, ``height (B, 1, ..)``, ``dim (B, 3, ..)``, ``rot (B, 2, ..)``,
        ``vel (B, 2, ..)``.
    """

    def __init__(self, in_channels: int, num_classes: int = 10, shared_channels: int = 64,
                 head_channels: int = 64, bbox_coder: dict | None = None,
                 gaussian_overlap: float = 0.1, min_radius: int = 2,
                 code_weights=(1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.2, 0.2),
                 loss_heatmap: dict | None = None, loss_bbox: dict | None = None,
                 max_pool_kernel: int = 0, nms_radius=None, post_max_size: int = 500):
        super().__init__()
        self.num_classes = num_classes
        self.coder = TASK_UTILS.build(bbox_coder or dict(type="CenterPointBBoxCoder"))
        self.gaussian_overlap = gaussian_overlap
        self.min_radius = min_radius
        self.register_buffer("code_weights", torch.tensor(code_weights, dtype=torch.float32),
                             persistent=False)
        self.loss_heatmap = MODELS.build(loss_heatmap or dict(type="GaussianFocalLoss", loss_weight=1.0))
        self.loss_bbox = MODELS.build(loss_bbox or dict(type="L1Loss", loss_weight=0.25))
        self.max_pool_kernel = max_pool_kernel
        if nms_radius is not None and len(nms_radius) != num_classes:
            raise ValueError(f"CenterPointHead: nms_radius needs {num_classes} entries, got {len(nms_radius)}")
        self.nms_radius = None if nms_radius is None else tuple(float(r) for r in nms_radius)
        self.post_max_size = post_max_size
        self.shared_conv = nn.Sequential(
            nn.Conv2d(in_channels, shared_channels, 3, padding=1, bias=False),
            nn.BatchNorm2d(shared_channels), nn.ReLU(inplace=True))
        # Heatmap bias so that the initial probability is ~0.1 (focal-loss prior).
        self.heatmap = _branch(shared_channels, head_channels, num_classes, bias=-2.19)
        self.branches = nn.ModuleDict(
            {name: _branch(shared_channels, head_channels, ch) for name, ch in REG_BRANCHES})

    def forward(self, x: torch.Tensor) -> dict:
        x = self.shared_conv(x)
        out = dict(heatmap=self.heatmap(x))
        out.update({name: branch(x) for name, branch in self.branches.items()})
        return out

    @staticmethod
    def stack_codes(preds: dict) -> torch.Tensor:
        """``(B, 10, H, W)`` regression maps in the coder's layout."""
        return torch.cat([preds[name] for name, _ in REG_BRANCHES], dim=1)

    def get_targets(self, gt_boxes: list, gt_labels: list, feat_hw: tuple) -> dict:
        """Heatmaps and regression targets of a batch.

        Args:
            gt_boxes: per sample ``(M_b, 9)`` boxes; gt_labels: per sample ``(M_b,)`` class indices.
            feat_hw: ``(H, W)`` of the head's maps.

        Returns:
            dict ``heatmap (B, num_classes, H, W)``, ``codes (B, M, 10)``, ``index (B, M)`` flat
            cell index ``iy * W + ix``, ``mask (B, M)`` (``M = max_b M_b``; off-map boxes masked).
        """
        h, w = feat_hw
        b = len(gt_boxes)
        m = max([len(g) for g in gt_boxes] + [1])
        dev = self.code_weights.device
        heatmap = torch.zeros(b, self.num_classes, h, w, device=dev)
        codes = torch.zeros(b, m, 10, device=dev)
        index = torch.zeros(b, m, dtype=torch.long, device=dev)
        mask = torch.zeros(b, m, dtype=torch.bool, device=dev)
        for i, (boxes, labels) in enumerate(zip(gt_boxes, gt_labels)):
            if len(boxes) == 0:
                continue
            cells, inside, tgt, extent = self.coder.encode(boxes.to(dev).float(), feat_hw)
            for j in torch.nonzero(inside).flatten().tolist():
                radius = gaussian_radius(float(extent[j, 0]), float(extent[j, 1]), self.gaussian_overlap)
                ix, iy = int(cells[j, 0]), int(cells[j, 1])
                draw_gaussian(heatmap[i, int(labels[j])], (ix, iy), max(self.min_radius, int(radius)))
                index[i, j] = iy * w + ix
            codes[i, :len(boxes)] = tgt
            mask[i, :len(boxes)] = inside
        return dict(heatmap=heatmap, codes=codes, index=index, mask=mask)

    def loss(self, preds: dict, gt_boxes: list, gt_labels: list) -> dict:
        """Heatmap focal loss and masked L1 box loss.

        Returns:
            dict ``loss_heatmap``, ``loss_bbox`` (weighted scalars).
        """
        h, w = preds["heatmap"].shape[-2:]
        t = self.get_targets(gt_boxes, gt_labels, (h, w))
        # Clamped sigmoid as CenterPoint, so that the log terms stay finite.
        heat = preds["heatmap"].float().sigmoid().clamp(1e-4, 1 - 1e-4)
        num_peaks = max(float(t["heatmap"].eq(1).sum()), 1.0)
        loss_hm = self.loss_heatmap(heat, t["heatmap"], avg_factor=num_peaks)
        codes = self.stack_codes(preds).flatten(2)  # (B, 10, H*W)
        pred = codes.gather(2, t["index"][:, None].expand(-1, codes.shape[1], -1)).transpose(1, 2)
        mask = t["mask"][..., None].float()
        loss_bbox = self.loss_bbox(pred.float(), t["codes"], weight=mask * self.code_weights,
                                   avg_factor=max(float(mask.sum()), 1.0))
        return dict(loss_heatmap=loss_hm, loss_bbox=loss_bbox)

    @float32  # scores and boxes in float32 also when the head ran under autocast
    def predict(self, preds: dict) -> list:
        """Decoded boxes per sample (in the BEV map's frame): ``boxes (K, 9)``, ``scores``, ``labels``."""
        heat = preds["heatmap"].sigmoid()
        if self.max_pool_kernel:
            peak = F.max_pool2d(heat, self.max_pool_kernel, 1, self.max_pool_kernel // 2)
            heat = heat * (heat == peak)
        results = self.coder.decode(heat, self.stack_codes(preds))
        for r in results:
            if self.nms_radius is not None and len(r["scores"]):
                radius = r["boxes"].new_tensor(self.nms_radius)[r["labels"]]
                keep = circle_nms(r["boxes"][:, :2], r["scores"], radius, r["labels"])
            else:
                keep = r["scores"].argsort(descending=True)
            keep = keep[:self.post_max_size]
            for key in ("boxes", "scores", "labels"):
                r[key] = r[key][keep]
        return results
