"""BEVDepth-style detector: image trunk, LSS lift with a camera-aware depth net, BEV encoder,
CenterPoint head. With ``num_frames > 1`` it is the temporal variant that assumes a static world:
each past frame's frustum is carried into the current reference frame by ego motion only
(``ref2cur``) before pooling, and the per-frame BEV maps are concatenated along channels.
"""
from __future__ import annotations

import contextlib

import torch
from torch import nn

from dort_plugin.models.base_detector import BaseDetector
from dort_plugin.models.image_normalization import normalized_images
from dort_plugin.registry import MODELS
from dort_plugin.utils.precision import autocast_off

REQUIRED_KEYS = ("img", "intrinsics", "ida", "cam2ref", "ref2cur", "bda")


def _check_batch(batch: dict, keys) -> None:
    missing = [k for k in keys if k not in batch]
    if missing:
        raise KeyError(f"BEVDepth: batch lacks {missing} (see docs/internals.md, the collated batch)")


@MODELS.register_module()
class BEVDepth(BaseDetector):
    """BEVDepth (Li et al., 2023) in pure PyTorch, following ``base_detector``'s contract.

    Args:
        img_backbone, img_neck: configs of the image trunk (e.g. ``ResNet``) and of the neck that
            brings its levels to one map at the view transformer's stride (``SECONDFPN``).
        view_transformer: config of an ``LSSViewTransformer``.
        bev_backbone, bev_neck: configs of the BEV encoder (e.g. ``ResNet(with_stem=False)`` and
            ``SECONDFPN`` back to the BEV grid's resolution).
        bbox_head: config of a ``CenterPointHead`` (``bbox_head`` as in ``PGD`` and mmdet3d's
            single-stage detectors; checkpoints saved when it was called ``head`` still load).
        num_frames: frames ``T`` used (1 = current only); the BEV encoder's input has
            ``T * context_channels`` channels.
        detach_past: compute past frames without gradients (BEVDepth's memory saving); the
            depth loss then covers the current frame only.
        depth_loss_weight: weight of the depth loss (BEVDepth: 3.0).
        bev_neck_with_input: feed the BEV map itself to the BEV neck as its first level, before
            the BEV backbone's stages (BEVDepth's layout).
    """

    def __init__(self, img_backbone: dict, img_neck: dict, view_transformer: dict,
                 bev_backbone: dict, bev_neck: dict, bbox_head: dict, num_frames: int = 1,
                 detach_past: bool = True, depth_loss_weight: float = 3.0,
                 bev_neck_with_input: bool = True):
        super().__init__()
        if num_frames < 1:
            raise ValueError(f"BEVDepth: num_frames={num_frames} must be >= 1")
        self.img_backbone = MODELS.build(img_backbone)
        self.img_neck = MODELS.build(img_neck)
        self.view_transformer = MODELS.build(view_transformer)
        self.bev_backbone = MODELS.build(bev_backbone)
        self.bev_neck = MODELS.build(bev_neck)
        self.bbox_head = MODELS.build(bbox_head)
        self.num_frames = num_frames
        self.detach_past = detach_past
        self.depth_loss_weight = depth_loss_weight
        self.bev_neck_with_input = bev_neck_with_input
        first_conv = next(m for m in self.bev_backbone.modules() if isinstance(m, nn.Conv2d))
        bev_channels = num_frames * self.view_transformer.context_channels
        if first_conv.in_channels != bev_channels:
            raise ValueError(f"BEVDepth: bev_backbone takes {first_conv.in_channels} channels but "
                             f"num_frames={num_frames} x view_transformer.context_channels="
                             f"{self.view_transformer.context_channels} gives {bev_channels}")

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # Checkpoints from before the rename of ``head`` to ``bbox_head``: move their keys over.
        old = prefix + "head."
        for key in [k for k in state_dict if k.startswith(old)]:
            state_dict[prefix + "bbox_head." + key[len(old):]] = state_dict.pop(key)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def _frame(self, batch: dict, images: torch.Tensor, t: int) -> tuple:
        """Image features, frustum and BEV map of frame ``t`` (in the current reference frame) from
        the normalised ``images (B, T, N, 3, H, W)``."""
        feats, frustum = self._lift_frame(batch, images, t)
        k, ida, cam2ref = batch["intrinsics"][:, t], batch["ida"][:, t], batch["cam2ref"][:, t]
        with autocast_off():  # a frame transform: float32 (utils/precision.py)
            cam2cur = batch["ref2cur"][:, t, None] @ cam2ref  # static world: ego motion only
        bev = self.view_transformer.splat(frustum["depth"], frustum["context"], k, ida, cam2cur)
        return feats, frustum, bev

    def _lift_frame(self, batch: dict, images: torch.Tensor, t: int) -> tuple:
        """Image features and frustum of frame ``t`` (no BEV map)."""
        img = images[:, t]
        b, n = img.shape[:2]
        feats = self.img_neck(self.img_backbone(img.flatten(0, 1)))
        feats = feats.view(b, n, *feats.shape[1:])
        stride = img.shape[-1] // feats.shape[-1]
        if stride != self.view_transformer.stride or img.shape[-2] != feats.shape[-2] * stride:
            raise ValueError(f"BEVDepth: image {tuple(img.shape[-2:])} gives features "
                             f"{tuple(feats.shape[-2:])}, not the view transformer's stride "
                             f"{self.view_transformer.stride}")
        k, ida, cam2ref = batch["intrinsics"][:, t], batch["ida"][:, t], batch["cam2ref"][:, t]
        return feats, self.view_transformer.lift(feats, k, ida, cam2ref, batch["bda"][:, None])

    def lift_frames(self, batch: dict, frames) -> dict:
        """The frustum of ``frames`` (indices into the batch's frames), for a consumer that needs
        frames beyond the ``num_frames`` the BEV encoder uses (DORT with a longer history than its
        detector). Each frame is lifted on its own, exactly as :meth:`extract_feat` lifts it.

        Returns:
            ``dict(depth=(B, T', N, D, h, w), context=(B, T', N, C, h, w))``, ``T' = len(frames)``.
        """
        frames = list(frames)
        _check_batch(batch, REQUIRED_KEYS)
        if frames and max(frames) >= batch["img"].shape[1]:
            raise ValueError(f"BEVDepth.lift_frames: frame {max(frames)} asked for, but the batch has "
                             f"{batch['img'].shape[1]} frames (set the dataset's num_frames)")
        images = normalized_images(batch["img"], batch.get("metas"), "BEVDepth")
        frusta = [self._lift_frame(batch, images, t)[1] for t in frames]
        return {k: torch.stack([f[k] for f in frusta], dim=1) for k in ("depth", "context")}

    def extract_feat(self, batch: dict) -> dict:
        """Image features, the frustum and the encoded BEV map.

        Returns:
            dict with ``img_feats (B, T, N, C_img, h, w)``, ``frustum = dict(depth=(B, T, N, D, h, w),
            context=(B, T, N, C, h, w))``, ``depth_bins (dmin, dmax, step)``, ``stride`` and
            ``bev_feats (B, C_bev, ny, nx)``.
        """
        _check_batch(batch, REQUIRED_KEYS)
        if batch["img"].shape[1] < self.num_frames:
            raise ValueError(f"BEVDepth: num_frames={self.num_frames} but the batch has "
                             f"{batch['img'].shape[1]} frames")
        images = normalized_images(batch["img"], batch.get("metas"), "BEVDepth")
        per_frame = []
        for t in range(self.num_frames):
            past = t > 0 and self.detach_past
            with torch.no_grad() if past else contextlib.nullcontext():
                per_frame.append(self._frame(batch, images, t))
        img_feats, frusta, bevs = zip(*per_frame)
        bev = torch.cat(bevs, dim=1)
        levels = list(self.bev_backbone(bev))
        bev_feats = self.bev_neck([bev] + levels if self.bev_neck_with_input else levels)
        return dict(
            img_feats=torch.stack(img_feats, dim=1),
            frustum=dict(depth=torch.stack([f["depth"] for f in frusta], dim=1),
                         context=torch.stack([f["context"] for f in frusta], dim=1)),
            depth_bins=self.view_transformer.dbound,
            stride=self.view_transformer.stride,
            bev_feats=bev_feats)

    def loss(self, batch: dict, feats: dict | None = None) -> dict:
        """``loss_heatmap``, ``loss_bbox`` (CenterPoint) and ``loss_depth`` (BEVDepth)."""
        _check_batch(batch, ("gt_boxes", "gt_labels", "depth_gt"))
        feats = feats if feats is not None else self.extract_feat(batch)
        losses = self.bbox_head.loss(self.bbox_head(feats["bev_feats"]), batch["gt_boxes"], batch["gt_labels"])
        # Only the frames with gradients are supervised: the current one under detach_past.
        supervised = 1 if self.detach_past else self.num_frames
        depth, depth_gt = feats["frustum"]["depth"][:, :supervised], batch["depth_gt"]
        if depth_gt.shape[1] < supervised:
            raise ValueError(f"BEVDepth(detach_past=False) supervises the depth of all {supervised} frames, but "
                             f"the batch's depth_gt holds {depth_gt.shape[1]}: set the pipeline's "
                             f"PointsToDepthTargets(num_frames=None)")
        valid = torch.ones(depth.shape[:2], dtype=torch.bool, device=depth.device)
        if "frame_valid" in batch:
            valid = batch["frame_valid"][:, :supervised].to(depth.device).clone()
        valid[:, 0] = True  # the current frame is always real
        losses["loss_depth"] = self.depth_loss_weight * self.view_transformer.loss(
            depth[valid], depth_gt[:, :supervised][valid])
        return losses

    def predict_raw(self, batch: dict, feats: dict | None = None) -> list:
        """Boxes per sample in the feature frame (``bda`` applied): ``boxes (K, 9)``, ``scores``,
        ``labels``; :meth:`BaseDetector.predict` undoes ``bda``."""
        feats = feats if feats is not None else self.extract_feat(batch)
        return self.bbox_head.predict(self.bbox_head(feats["bev_feats"]))
