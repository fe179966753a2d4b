"""Image normalisation (mean / std per channel), after the image augmentation."""
from __future__ import annotations

import numpy as np

from dort_plugin.registry import TRANSFORMS

IMAGENET_MEAN = (123.675, 116.28, 103.53)
IMAGENET_STD = (58.395, 57.12, 57.375)


@TRANSFORMS.register_module()
class NormalizeMultiViewImages:
    """``img`` (T, N, H, W, 3) uint8 BGR -> float32 ``(img - mean) / std``.

    Records ``img_norm = dict(mean, std, to_rgb)`` in ``results``: how the model normalises images
    left uint8, and how pictures undo it.

    Args:
        mean: per-channel mean, in the output channel order (RGB if ``to_rgb``).
        std: per-channel standard deviation.
        to_rgb: convert opencv's BGR to RGB first (ImageNet-pretrained backbones expect RGB).
        in_model: leave ``img`` uint8; the detectors normalise the batch in their step, to the
            same values (``dort_plugin/models/image_normalization.py``): a quarter of the bytes
            leaves the loader's worker, and the worker does less of the work that competes with
            the step for the cores.
    """

    def __init__(self, mean=IMAGENET_MEAN, std=IMAGENET_STD, to_rgb: bool = True, in_model: bool = False):
        self.mean = np.asarray(mean, dtype=np.float32)
        self.std = np.asarray(std, dtype=np.float32)
        if self.mean.shape != (3,) or self.std.shape != (3,) or (self.std <= 0).any():
            raise ValueError(f"NormalizeMultiViewImages: mean and std need 3 values (std > 0), got {mean}, {std}")
        self.to_rgb = bool(to_rgb)
        self.in_model = bool(in_model)
        # (x - mean) / std of every uint8 value, per output channel: the same float32 operations as
        # on the image itself, so a table lookup gives bit-identical values, several times faster.
        self._table = (np.arange(256, dtype=np.float32)[None] - self.mean[:, None]) / self.std[:, None]

    def __call__(self, results: dict) -> dict:
        if "img" in results and not self.in_model:  # absent when only the geometry was loaded
            results["img"] = self._normalise(results["img"])
        results["img_norm"] = dict(mean=self.mean.tolist(), std=self.std.tolist(), to_rgb=self.to_rgb)
        return results

    def _normalise(self, img: np.ndarray) -> np.ndarray:
        """(..., H, W, 3) uint8 -> float32 of the same shape, stored channels-first so that
        ``PackDetInputs``' transpose to (..., 3, H, W) needs no copy."""
        if img.dtype != np.uint8:  # not a table's domain: compute it
            img = img.astype(np.float32)
            return ((img[..., ::-1] if self.to_rgb else img) - self.mean) / self.std
        out = np.empty((*img.shape[:-3], 3, *img.shape[-3:-1]), dtype=np.float32)
        for c in range(3):
            src = 2 - c if self.to_rgb else c
            np.take(self._table[c], img[..., src], out=out[..., c, :, :], mode="clip")  # clip: unbuffered
        return np.moveaxis(out, -3, -1)

    def __repr__(self):
        return (f"NormalizeMultiViewImages(mean={self.mean.tolist()}, std={self.std.tolist()}, to_rgb={self.to_rgb}, "
                f"in_model={self.in_model})")
