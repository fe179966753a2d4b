"""Image normalisation (mean / std per channel), after the image augmentation."""
from __future__ import annotations

import numpy as np

from dort_plugin.registry import TRANSFORMS

IMAGENET_MEAN = (123.675, 116.28, 103.53)
IMAGENET_STD = (58.395, 57.12, 57.375)


@TRANSFORMS.register_module()
class NormalizeMultiViewImages:
    """``img`` (T, N, H, W, 3) uint8 BGR -> float32 ``(img - mean) / std``.

    Records ``img_norm = dict(mean, std, to_rgb)`` in ``results`` so pictures can undo it.

    Args:
        mean: per-channel mean, in the output channel order (RGB if ``to_rgb``).
        std: per-channel standard deviation.
        to_rgb: convert opencv's BGR to RGB first (ImageNet-pretrained backbones expect RGB).
    """

    def __init__(self, mean=IMAGENET_MEAN, std=IMAGENET_STD, to_rgb: bool = True):
        self.mean = np.asarray(mean, dtype=np.float32)
        self.std = np.asarray(std, dtype=np.float32)
        if self.mean.shape != (3,) or self.std.shape != (3,) or (self.std <= 0).any():
            raise ValueError(f"NormalizeMultiViewImages: mean and std need 3 values (std > 0), got {mean}, {std}")
        self.to_rgb = bool(to_rgb)

    def __call__(self, results: dict) -> dict:
        if "img" in results:  # absent when only the geometry was loaded
            img = results["img"].astype(np.float32)
            if self.to_rgb:
                img = img[..., ::-1]
            results["img"] = (img - self.mean) / self.std
        results["img_norm"] = dict(mean=self.mean.tolist(), std=self.std.tolist(), to_rgb=self.to_rgb)
        return results

    def __repr__(self):
        return f"NormalizeMultiViewImages(mean={self.mean.tolist()}, std={self.std.tolist()}, to_rgb={self.to_rgb})"
