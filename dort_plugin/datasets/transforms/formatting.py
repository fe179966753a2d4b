"""``PackDetInputs``: the per-sample tensors of the batch layout in docs/internals.md."""
from __future__ import annotations

import cv2
import numpy as np
import torch

from dort_plugin.registry import TRANSFORMS


def _f32(x) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))


def uint8_channels_first(img: np.ndarray) -> np.ndarray:
    """(..., H, W, C) uint8 -> a contiguous (..., C, H, W) copy, the same bytes as numpy's
    ``ascontiguousarray(moveaxis(img, -1, -3))``: opencv splits each image into the planes of the
    output, about 6 times faster than numpy's strided copy (2.4 -> 0.4 ms for a 2-frame sample)."""
    *lead, h, w, c = img.shape
    out = np.empty((*lead, c, h, w), dtype=np.uint8)
    for src, dst in zip(img.reshape(-1, h, w, c), out.reshape(-1, c, h, w)):
        views = list(dst)
        for view, plane in zip(views, cv2.split(np.ascontiguousarray(src), views)):
            if plane.ctypes.data != view.ctypes.data:  # opencv allocated the plane elsewhere
                view[...] = plane
    return out


@TRANSFORMS.register_module()
class PackDetInputs:
    """Converts the results dict to one sample of the batch (``collate`` stacks them).

    Produces ``img`` (T, N, 3, H, W) float32, or uint8 when the model normalises it (when
    loaded), ``intrinsics`` / ``ida`` (T, N, 3, 3), ``cam2ref`` (T, N, 4, 4), ``ref2cur`` (T, 4, 4),
    ``bda`` (4, 4), ``time_offsets`` (T,) float32, ``frame_valid`` (T,) bool, ``depth_gt``
    (T', N, H / s, W / s) when computed, ``gt_boxes`` (M, 9) float32 and ``gt_labels`` (M,) int64 when
    loaded, and ``metas``: ``sample_token``, ``scene_token``, ``timestamp``, ``ego2global``
    (frame 0, float64, no bda), ``bda``, ``sample_idx``, ``img_norm`` (if normalised).
    """

    GEOMETRY_KEYS = ("intrinsics", "ida", "cam2ref", "ref2cur", "bda", "time_offsets")

    def __call__(self, results: dict) -> dict:
        info = results["frames"][0]
        sample = {}
        if "img" in results:  # absent when only the geometry was loaded
            img = np.asarray(results["img"])
            # uint8: NormalizeMultiViewImages(in_model=True) left the normalisation to the model.
            sample["img"] = torch.from_numpy(uint8_channels_first(img)) if img.dtype == np.uint8 else \
                _f32(img.transpose(0, 1, 4, 2, 3))
        for key in self.GEOMETRY_KEYS:
            sample[key] = _f32(results[key])
        sample["frame_valid"] = torch.as_tensor(np.asarray(results["frame_valid"], dtype=bool))
        if "depth_gt" in results:
            sample["depth_gt"] = _f32(results["depth_gt"])
        if "gt_boxes" in results:
            sample["gt_boxes"] = _f32(np.asarray(results["gt_boxes"]).reshape(-1, 9))
            sample["gt_labels"] = torch.as_tensor(np.asarray(results["gt_labels"], dtype=np.int64).reshape(-1))
        metas = {
            "sample_token": info["token"],
            "scene_token": info.get("scene_token"),
            "timestamp": info["timestamp"],
            "ego2global": np.asarray(info["ego2global"], dtype=np.float64),
            "bda": np.asarray(results["bda"], dtype=np.float64),
            "sample_idx": results.get("sample_idx"),
        }
        if "img_norm" in results:
            metas["img_norm"] = results["img_norm"]
        sample["metas"] = metas
        return sample

    def __repr__(self):
        return "PackDetInputs()"
