"""PGD-style perspective-view dense head (FCOS3D / PGD family), per camera.

For every location of one or more feature levels of every camera image the head predicts class
scores (sigmoid focal loss), the projected-centre offset, a direct depth and a probabilistic
depth (softmax over depth bins, expectation) fused by a learned weight ``sigmoid(fuse_lambda)``
as in PGD, log-sizes, the observation angle with a two-bin direction classifier, the velocity and
a centerness score. Targets are assigned FCOS3D-style: a location is positive for a ground-truth
box when it lies inside the box's projected 2D extent, within ``center_sample_radius * stride``
pixels of its projected 3D centre and the box fits the level's regression range; a location
claimed by several boxes takes the one whose projected centre is nearest. The cell that holds a
projected centre is positive even when the box is smaller than the cell. Decoding maps each
location to a reference-frame box with its camera's ``ida @ K`` and ``cam2ref`` (see
``PGDBBoxCoder``), and a class-aware rotated BEV NMS merges all cameras of a sample.

Not implemented from PGD: the geometric depth propagation graph and the uncertainty-weighted
depth loss (the fused depth is supervised directly).
"""
from __future__ import annotations

import math

import torch
from torch import nn

from dort_plugin.registry import MODELS, TASK_UTILS
from dort_plugin.structures.boxes import box_corners
from dort_plugin.structures.camera import project_points
from dort_plugin.structures.nms import nms_bev
from dort_plugin.utils.precision import float32

# Regression groups of the head: name -> channels of its output.
REG_BRANCHES = dict(offset=2, depth=1, log_size=3, yaw=1, velo=2)


def _tower(in_channels: int, channels: int, num_convs: int, groups: int) -> nn.Sequential:
    """``num_convs`` x (3x3 conv, GroupNorm, ReLU)."""
    layers = []
    for i in range(num_convs):
        layers += [nn.Conv2d(in_channels if i == 0 else channels, channels, 3, padding=1, bias=False),
                   nn.GroupNorm(math.gcd(groups, channels), channels), nn.ReLU(inplace=True)]
    return nn.Sequential(*layers)


def _flatten_levels(maps: list) -> torch.Tensor:
    """Per-level maps ``(BN, K, h_l, w_l)`` -> ``(BN, P, K)`` with ``P = sum_l h_l * w_l``."""
    return torch.cat([m.flatten(2).transpose(1, 2) for m in maps], dim=1)


@MODELS.register_module()
class PGDHead(nn.Module):
    """Per-camera FCOS3D/PGD-style head.

    Args:
        num_classes: number of classes (10 for nuScenes).
        in_channels: channels of the input feature maps.
        feat_channels: channels of the classification and regression towers.
        stacked_convs: convolutions per tower.
        strides: stride of each input level (image pixels per cell).
        regress_ranges: per level ``(lo, hi)``: a box is assigned on a level when the largest
            distance from the location to its projected 2D extent's edges lies in ``(lo, hi]``.
        center_sample_radius: positive locations lie within this many strides of the projected
            centre (per axis).
        centerness_alpha: centerness target ``exp(-alpha * d)``, ``d`` the centre distance
            over ``sqrt(2) * radius * stride`` (FCOS3D's Gaussian-like centerness).
        min_depth: boxes whose centre is closer to the image plane (camera z, metres) are ignored.
        norm_groups: GroupNorm groups of the towers.
        bbox_coder: config of the box coder (``PGDBBoxCoder``, in ``TASK_UTILS``).
        loss_cls: classification loss (focal).
        loss_bbox: regression loss applied to the offset, log-depth (direct and fused), log-size,
            the sin-difference of the angle and the velocity, each multiplied by ``code_weights``.
        code_weights: weight of each regression group (keys of ``REG_BRANCHES`` plus
            ``'fused_depth'``).
        loss_dir: direction classification loss (softmax over 2 bins).
        loss_centerness: centerness loss (binary cross-entropy with logits).
        test_cfg: ``nms_pre`` (locations kept per camera before NMS), ``score_thr``, ``nms_thr``
            (BEV IoU), ``max_num`` (boxes per sample).

    Shapes:
        feats: list over levels of ``(B*N, in_channels, h_l, w_l)`` (camera-major within a sample).
        cam_k: ``(B, N, 3, 3)`` network intrinsics ``ida @ K``; cam2ref: ``(B, N, 4, 4)``.
    """

    def __init__(self, num_classes: int = 10, in_channels: int = 256, feat_channels: int = 256,
                 stacked_convs: int = 2, strides=(16,), regress_ranges=((-1.0, 1e8),),
                 center_sample_radius: float = 1.5, centerness_alpha: float = 2.5,
                 min_depth: float = 0.5, norm_groups: int = 32,
                 bbox_coder=dict(type="PGDBBoxCoder"),
                 loss_cls=dict(type="FocalLoss", gamma=2.0, alpha=0.25, loss_weight=1.0),
                 loss_bbox=dict(type="SmoothL1Loss", beta=1.0 / 9.0, loss_weight=1.0),
                 code_weights=dict(offset=1.0, depth=1.0, fused_depth=1.0, log_size=1.0, yaw=1.0, velo=0.05),
                 loss_dir=dict(type="CrossEntropyLoss", loss_weight=1.0),
                 loss_centerness=dict(type="CrossEntropyLoss", use_sigmoid=True, loss_weight=1.0),
                 test_cfg=dict(nms_pre=100, score_thr=0.05, nms_thr=0.2, max_num=300)):
        super().__init__()
        if len(strides) != len(regress_ranges):
            raise ValueError(f"PGDHead: {len(strides)} strides but {len(regress_ranges)} regress_ranges")
        self.num_classes = num_classes
        self.strides = tuple(int(s) for s in strides)
        self.regress_ranges = tuple(tuple(float(v) for v in r) for r in regress_ranges)
        self.center_sample_radius = center_sample_radius
        self.centerness_alpha = centerness_alpha
        self.min_depth = min_depth
        self.bbox_coder = TASK_UTILS.build(bbox_coder)
        self.loss_cls = MODELS.build(loss_cls)
        self.loss_bbox = MODELS.build(loss_bbox)
        missing = (set(REG_BRANCHES) | {"fused_depth"}) - set(code_weights)
        if missing:
            raise ValueError(f"PGDHead: code_weights lacks {sorted(missing)}")
        self.code_weights = dict(code_weights)
        self.loss_dir = MODELS.build(loss_dir)
        self.loss_centerness = MODELS.build(loss_centerness)
        self.test_cfg = dict(test_cfg)

        self.cls_tower = _tower(in_channels, feat_channels, stacked_convs, norm_groups)
        self.reg_tower = _tower(in_channels, feat_channels, stacked_convs, norm_groups)
        self.conv_cls = nn.Conv2d(feat_channels, num_classes, 3, padding=1)
        self.conv_reg = nn.ModuleDict(
            {name: nn.Conv2d(feat_channels, ch, 1) for name, ch in REG_BRANCHES.items()})
        self.conv_depth_cls = nn.Conv2d(feat_channels, self.bbox_coder.num_depth_bins, 1)
        self.conv_dir = nn.Conv2d(feat_channels, 2, 1)
        self.conv_centerness = nn.Conv2d(feat_channels, 1, 1)
        # PGD's learned fusion of direct and probabilistic depth; sigmoid(0) = equal weights.
        self.fuse_lambda = nn.Parameter(torch.zeros(()))
        self._init_biases()

    def _init_biases(self) -> None:
        # Prior probability 0.01 for every class (focal-loss initialisation), direct depth
        # starting mid-range so that exp() does not begin far from the targets.
        nn.init.constant_(self.conv_cls.bias, -math.log((1 - 0.01) / 0.01))
        dmin, dmax, _ = self.bbox_coder.depth_bins
        nn.init.constant_(self.conv_reg["depth"].bias, math.log(max((dmin + dmax) / 2, 1.0)))

    def forward(self, feats: list) -> dict:
        """Raw outputs per level.

        Returns:
            dict of lists over levels of ``(BN, K, h_l, w_l)`` maps: ``cls`` (K = classes),
            ``offset`` (2), ``depth`` (1, log of the direct depth), ``depth_cls`` (D bins),
            ``log_size`` (3), ``yaw`` (1), ``dir`` (2), ``velo`` (2), ``centerness`` (1).
        """
        out = {k: [] for k in ["cls", *REG_BRANCHES, "depth_cls", "dir", "centerness"]}
        for x in feats:
            cls_feat, reg_feat = self.cls_tower(x), self.reg_tower(x)
            out["cls"].append(self.conv_cls(cls_feat))
            for name, conv in self.conv_reg.items():
                out[name].append(conv(reg_feat))
            out["depth_cls"].append(self.conv_depth_cls(reg_feat))
            out["dir"].append(self.conv_dir(reg_feat))
            out["centerness"].append(self.conv_centerness(reg_feat))
        return out

    def points(self, feats: list) -> tuple:
        """Location centres of all levels, in image pixels.

        Args:
            feats: list over levels of maps ``(..., h_l, w_l)`` (features or outputs).

        Returns:
            ``points (P, 2)`` as ``(u, v)``, ``strides (P,)``, ``ranges (P, 2)`` regression range.
        """
        if len(feats) != len(self.strides):
            raise ValueError(f"PGDHead: got {len(feats)} feature levels, configured strides {self.strides}")
        # float32 whatever the features' dtype: half precision cannot hold pixel coordinates.
        ref = torch.zeros((), device=feats[0].device)
        pts, strides, ranges = [], [], []
        for x, s, r in zip(feats, self.strides, self.regress_ranges):
            h, w = x.shape[-2:]
            v, u = torch.meshgrid(torch.arange(h, device=ref.device, dtype=ref.dtype),
                                  torch.arange(w, device=ref.device, dtype=ref.dtype), indexing="ij")
            # Cell (i, j) covers pixels [j*s, (j+1)*s): its centre is (j + 0.5) * s.
            pts.append(torch.stack([u.flatten(), v.flatten()], dim=1).add(0.5).mul(s))
            strides.append(ref.new_full((h * w,), float(s)))
            ranges.append(ref.new_tensor(r).expand(h * w, 2))
        return torch.cat(pts), torch.cat(strides), torch.cat(ranges)

    def get_targets(self, points: torch.Tensor, strides: torch.Tensor, ranges: torch.Tensor,
                    gt_boxes: list, gt_labels: list, cam_k: torch.Tensor, cam2ref: torch.Tensor,
                    img_shape: tuple) -> tuple:
        """FCOS3D-style assignment of ground truth to the locations of every camera.

        Args:
            points, strides, ranges: from ``points``: (P, 2), (P,), (P, 2).
            gt_boxes: list over B of (M_b, 9) reference-frame boxes; gt_labels: list of (M_b,).
            cam_k: (B, N, 3, 3); cam2ref: (B, N, 4, 4).
            img_shape: ``(H, W)`` of the network input.

        Returns:
            ``labels (B, N, P)`` int64 (``num_classes`` = background), ``boxes (B, N, P, 9)``
            assigned reference-frame boxes (zeros where background), ``centerness (B, N, P)``.
        """
        B, N = cam_k.shape[:2]
        P = points.shape[0]
        labels = points.new_full((B, N, P), self.num_classes, dtype=torch.long)
        boxes_out = points.new_zeros((B, N, P, 9))
        centerness = points.new_zeros((B, N, P))
        height, width = img_shape
        for b in range(B):
            boxes = gt_boxes[b].to(points)
            if boxes.shape[0] == 0:
                continue
            # Centre then the 8 corners of each box, projected into every camera at once.
            pts3d = torch.cat([boxes[:, None, :3], box_corners(boxes)], dim=1)      # (M, 9, 3)
            for n in range(N):
                uv, depth, _ = project_points(pts3d, cam_k[b, n], cam2ref[b, n])      # (M, 9, 2), (M, 9)
                in_front = depth > self.min_depth
                valid = in_front[:, 0]
                big = torch.finfo(uv.dtype).max
                lo = torch.where(in_front[..., None], uv, uv.new_full((), big)).amin(dim=1)
                hi = torch.where(in_front[..., None], uv, uv.new_full((), -big)).amax(dim=1)
                lo = torch.maximum(lo, uv.new_zeros(2))
                hi = torch.minimum(hi, uv.new_tensor([float(width), float(height)]))
                valid &= (hi > lo).all(dim=1)
                centre = uv[:, 0]                                                     # (M, 2)
                # (P, M) tests: inside the 2D extent, near the centre, in the level's range.
                d_lo = points[:, None] - lo[None]
                d_hi = hi[None] - points[:, None]
                inside = (d_lo > 0).all(-1) & (d_hi > 0).all(-1)
                delta = points[:, None] - centre[None]
                radius = self.center_sample_radius * strides[:, None]
                near = (delta.abs() <= radius[..., None]).all(-1)
                extent = torch.cat([d_lo, d_hi], dim=-1).amax(-1)
                in_range = (extent > ranges[:, None, 0]) & (extent <= ranges[:, None, 1])
                # The cell holding the projected centre is always a candidate, so that boxes
                # smaller than a cell still get a location.
                centre_cell = (delta.abs() <= 0.5 * strides[:, None, None]).all(-1)
                cand = (inside & near | centre_cell) & in_range & valid[None]
                dist = delta.norm(dim=-1)
                cost = torch.where(cand, dist, dist.new_full((), float("inf")))
                best_cost, best = cost.min(dim=1)
                pos = torch.isfinite(best_cost)
                labels[b, n, pos] = gt_labels[b].to(points.device)[best[pos]]
                boxes_out[b, n, pos] = boxes[best[pos]]
                scale = math.sqrt(2) * self.center_sample_radius * strides[pos]
                centerness[b, n, pos] = torch.exp(-self.centerness_alpha * best_cost[pos] / scale)
        return labels, boxes_out, centerness

    def _fused_depth(self, log_depth: torch.Tensor, depth_logits: torch.Tensor) -> torch.Tensor:
        """PGD's fusion of the direct depth ``exp(log_depth) (...)`` and the expectation of the
        depth-bin softmax ``(..., D)``."""
        weight = self.fuse_lambda.sigmoid()
        # The clamp keeps an untrained head's exp() finite (e^8 ~ 3 km).
        direct = log_depth.clamp(max=8.0).exp()
        return weight * direct + (1 - weight) * self.bbox_coder.prob_depth(depth_logits)

    def loss(self, feats: list, cam_k: torch.Tensor, cam2ref: torch.Tensor, img_shape: tuple,
             gt_boxes: list, gt_labels: list) -> dict:
        """Losses of the head on one batch (shapes in the class docstring).

        Returns:
            dict with ``loss_cls``, ``loss_offset``, ``loss_depth``, ``loss_fused_depth``,
            ``loss_log_size``, ``loss_yaw``, ``loss_velo``, ``loss_dir``, ``loss_centerness``
            and ``num_pos`` (logged, not a loss).
        """
        return self.loss_by_outputs(self(feats), cam_k, cam2ref, img_shape, gt_boxes, gt_labels)

    @float32  # targets (camera geometry) and losses in float32 under autocast
    def loss_by_outputs(self, outputs: dict, cam_k: torch.Tensor, cam2ref: torch.Tensor,
                        img_shape: tuple, gt_boxes: list, gt_labels: list) -> dict:
        """``loss`` on the raw outputs of ``forward`` (dict of per-level lists)."""
        preds = {k: _flatten_levels(v) for k, v in outputs.items()}                # (BN, P, K)
        points, strides, ranges = self.points(outputs["cls"])
        labels, boxes, centerness = self.get_targets(points, strides, ranges, gt_boxes, gt_labels,
                                                     cam_k, cam2ref, img_shape)
        B, N, P = labels.shape
        labels, boxes, centerness = labels.reshape(-1), boxes.reshape(-1, 9), centerness.reshape(-1)
        pos = torch.nonzero(labels < self.num_classes)[:, 0]
        num_pos = float(pos.numel())
        flat = {k: v.reshape(B * N * P, -1) for k, v in preds.items()}
        losses = dict(loss_cls=self.loss_cls(flat["cls"], labels, avg_factor=max(num_pos, 1.0)))

        point_idx = pos % P
        cam_idx = pos // P
        targets = self.bbox_coder.encode(boxes[pos], points[point_idx], strides[point_idx],
                                         cam_k.reshape(-1, 3, 3)[cam_idx], cam2ref.reshape(-1, 4, 4)[cam_idx])
        p = {k: v[pos] for k, v in flat.items()}
        avg = max(num_pos, 1.0)

        def reg(name, pred, target, weight=None):
            return self.code_weights[name] * self.loss_bbox(pred, target, weight=weight, avg_factor=avg)

        losses["loss_offset"] = reg("offset", p["offset"], targets["offset"])
        log_z = targets["depth"].clamp(min=self.min_depth).log()[:, None]
        losses["loss_depth"] = reg("depth", p["depth"], log_z)
        fused = self._fused_depth(p["depth"][:, 0], p["depth_cls"])
        losses["loss_fused_depth"] = reg("fused_depth", fused.clamp(min=1e-3).log()[:, None], log_z)
        losses["loss_log_size"] = reg("log_size", p["log_size"], targets["log_size"])
        # Sin-difference (SECOND/FCOS3D): sin(a - b) = sin a cos b - cos a sin b, zero at a = b + k pi.
        yaw_p, yaw_t = p["yaw"][:, 0], targets["yaw"]
        losses["loss_yaw"] = reg("yaw", (yaw_p.sin() * yaw_t.cos())[:, None], (yaw_p.cos() * yaw_t.sin())[:, None])
        velo_t = targets["velo"]
        velo_ok = torch.isfinite(velo_t).all(dim=1, keepdim=True)
        losses["loss_velo"] = reg("velo", p["velo"], torch.where(velo_ok, velo_t, torch.zeros_like(velo_t)),
                                  weight=velo_ok.to(velo_t.dtype))
        losses["loss_dir"] = self.loss_dir(p["dir"], targets["dir"], avg_factor=avg)
        losses["loss_centerness"] = self.loss_centerness(p["centerness"][:, 0], centerness[pos], avg_factor=avg)
        losses["num_pos"] = flat["cls"].new_tensor(num_pos)
        return losses

    def predict(self, feats: list, cam_k: torch.Tensor, cam2ref: torch.Tensor) -> list:
        """Boxes of every sample, all cameras merged by NMS.

        Args:
            feats, cam_k, cam2ref: see the class docstring.

        Returns:
            list over B of dicts with ``boxes (K, 9)`` in the frame ``cam2ref`` maps to (the
            feature frame, ``bda`` applied; the detector's ``predict`` undoes it),
            ``scores (K,)``, ``labels (K,)`` int64, sorted by descending score.
        """
        return self.predict_by_outputs(self(feats), cam_k, cam2ref)

    @float32  # decoding and NMS in float32 also when the head ran under autocast
    def predict_by_outputs(self, outputs: dict, cam_k: torch.Tensor, cam2ref: torch.Tensor) -> list:
        """``predict`` on the raw outputs of ``forward`` (dict of per-level lists)."""
        cfg = self.test_cfg
        preds = {k: _flatten_levels(v) for k, v in outputs.items()}                # (BN, P, K)
        points, strides, _ = self.points(outputs["cls"])
        B, N = cam_k.shape[:2]
        P = points.shape[0]
        scores_all = preds["cls"].sigmoid() * preds["centerness"].sigmoid()         # (BN, P, C)
        scores, labels = scores_all.max(dim=-1)
        k = min(int(cfg.get("nms_pre", P)), P)
        scores, idx = scores.topk(k, dim=1)                                         # (BN, k)
        labels = labels.gather(1, idx)

        def take(name):
            v = preds[name]
            return v.gather(1, idx[..., None].expand(-1, -1, v.shape[-1])).reshape(B * N * k, -1)

        cam = torch.arange(B * N, device=idx.device).repeat_interleave(k)
        loc = idx.reshape(-1)
        depth = self._fused_depth(take("depth")[:, 0], take("depth_cls"))
        boxes = self.bbox_coder.decode(
            take("offset"), depth, take("log_size").clamp(-5.0, 5.0), take("yaw")[:, 0],
            take("dir").argmax(dim=1), take("velo"), points[loc], strides[loc],
            cam_k.reshape(-1, 3, 3)[cam], cam2ref.reshape(-1, 4, 4)[cam]).reshape(B, N * k, 9)
        scores, labels = scores.reshape(B, N * k), labels.reshape(B, N * k)

        results = []
        for b in range(B):
            keep = scores[b] > cfg.get("score_thr", 0.0)
            bx, sc, lb = boxes[b][keep], scores[b][keep], labels[b][keep]
            order = nms_bev(bx, sc, lb, cfg.get("nms_thr", 0.2))[: int(cfg.get("max_num", 300))]
            bx, sc, lb = bx[order], sc[order], lb[order]
            results.append(dict(boxes=bx, scores=sc, labels=lb))
        return results
