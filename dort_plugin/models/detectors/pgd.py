"""PGD-style monocular proposal detector: image backbone + neck + per-camera ``PGDHead``.

Every camera image of the current frame is detected on its own; the head decodes to the
sample's reference frame with each camera's ``ida @ K`` and ``cam2ref`` and merges the cameras
by BEV NMS. There is no LSS frustum: ``extract_feat`` returns the image features of all frames
(``img_feats (B, T, N, C, h, w)``, ``stride``) and DORT builds its own depth net on them.
"""
from __future__ import annotations

import torch
from torch import nn

from dort_plugin.models.base_detector import BaseDetector
from dort_plugin.models.image_normalization import normalized_images
from dort_plugin.registry import MODELS
from dort_plugin.structures.camera import augmented_intrinsics


def require(batch: dict, key: str, detector: str, hint: str = ""):
    """``batch[key]``, or a KeyError naming the key, the detector and the first sample token."""
    if key not in batch:
        metas = batch.get("metas") or [{}]
        raise KeyError(f"{detector}: the batch has no '{key}' (sample {metas[0].get('sample_token')!r})"
                       + (f"; {hint}" if hint else ""))
    return batch[key]


def image_features(backbone: nn.Module, neck: nn.Module | None, batch: dict, strides: tuple,
                   owner: str) -> list:
    """Backbone (and neck) features of every image of the batch, checked against the expected strides.

    Args:
        backbone, neck: modules; the neck (optional) returns one map or a list of maps.
        batch: needs ``img (B, T, N, 3, H, W)`` (float32, or uint8 with ``metas[b]['img_norm']``,
            see ``models/image_normalization.py``).
        strides: expected stride of each returned level.
        owner: detector name for error messages.

    Returns:
        list over levels of ``(B, T, N, C, H / s, W / s)``.
    """
    img = normalized_images(require(batch, "img", owner), batch.get("metas"), owner)
    B, T, N = img.shape[:3]
    x = backbone(img.flatten(0, 2))
    if neck is not None:
        x = neck(x)
    levels = [x] if isinstance(x, torch.Tensor) else list(x)
    if len(levels) != len(strides):
        raise ValueError(f"{owner}: the backbone/neck return {len(levels)} levels, expected strides {tuple(strides)}")
    for level, s in zip(levels, strides):
        if level.shape[-1] * s != img.shape[-1] or level.shape[-2] * s != img.shape[-2]:
            raise ValueError(f"{owner}: a {tuple(level.shape[-2:])} map is not stride {s} of the "
                             f"{tuple(img.shape[-2:])} image (check the neck and the strides)")
    return [f.reshape(B, T, N, *f.shape[1:]) for f in levels]


@MODELS.register_module()
class PGD(BaseDetector):
    """Perspective-view detector of the FCOS3D/PGD family.

    Args:
        backbone: image backbone config (e.g. ``dict(type='ResNet', ...)``), returning a tuple
            of maps.
        bbox_head: ``PGDHead`` config; its ``strides`` must match the levels the neck returns.
        neck: optional neck config (e.g. ``SECONDFPN``) returning one map or a list of maps.
    """

    def __init__(self, backbone: dict, bbox_head: dict, neck: dict | None = None):
        super().__init__()
        self.backbone = MODELS.build(backbone)
        self.neck = MODELS.build(neck) if neck is not None else None
        self.bbox_head = MODELS.build(bbox_head)

    def extract_feat(self, batch: dict) -> dict:
        """Image features of every frame and camera.

        Args:
            batch: needs ``img (B, T, N, 3, H, W)`` (float32, or uint8 with ``metas[b]['img_norm']``).

        Returns:
            dict with ``img_feats (B, T, N, C, h, w)`` (the first level), ``mlvl_feats`` (list
            over the head's levels of ``(B, T, N, C, h_l, w_l)``) and ``stride`` (of the first
            level, image pixels per cell).
        """
        mlvl = image_features(self.backbone, self.neck, batch,
                              self.bbox_head.strides, "PGD")
        return dict(img_feats=mlvl[0], mlvl_feats=mlvl, stride=self.bbox_head.strides[0])

    @staticmethod
    def _current_frame(batch: dict, feats: dict) -> tuple:
        """Head inputs of frame 0: features ``[(B*N, C, h, w)]``, ``ida @ K (B, N, 3, 3)`` and
        ``cam2ref (B, N, 4, 4)``."""
        levels = [f[:, 0].flatten(0, 1) for f in feats["mlvl_feats"]]
        cam_k = augmented_intrinsics(require(batch, "intrinsics", "PGD")[:, 0], require(batch, "ida", "PGD")[:, 0])
        return levels, cam_k, require(batch, "cam2ref", "PGD")[:, 0]

    def loss(self, batch: dict, feats: dict | None = None) -> dict:
        """Head losses on the current frame (``gt_boxes``/``gt_labels`` of the batch)."""
        feats = self.extract_feat(batch) if feats is None else feats
        levels, cam_k, cam2ref = self._current_frame(batch, feats)
        img_shape = tuple(batch["img"].shape[-2:])
        return self.bbox_head.loss(levels, cam_k, cam2ref, img_shape, require(batch, "gt_boxes", "PGD"),
                                   require(batch, "gt_labels", "PGD"))

    def predict_raw(self, batch: dict, feats: dict | None = None) -> list:
        """One dict per sample: ``boxes (K, 9)`` in the feature frame (``bda`` applied, the frame
        of ``cam2ref``), ``scores (K,)``, ``labels (K,)``; :meth:`BaseDetector.predict` undoes
        ``bda``."""
        feats = self.extract_feat(batch) if feats is None else feats
        levels, cam_k, cam2ref = self._current_frame(batch, feats)
        return self.bbox_head.predict(levels, cam_k, cam2ref)
