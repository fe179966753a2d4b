"""Image-space augmentation of all cameras and frames: resize, crop, horizontal flip, rotation.

Each camera draws one augmentation that is applied to all frames of the sample (BEVDepth), so
temporal stereo between frames sees the same image geometry. The augmentation is a 3x3 matrix
``A`` on pixel coordinates (origin at the top-left pixel's corner) with ``ida <- A @ ida``; the
network's intrinsics are ``ida @ K``.
"""
from __future__ import annotations

import cv2
import numpy as np

from dort_plugin.registry import TRANSFORMS

# opencv addresses a pixel by its centre (index), the conventions by its top-left corner.
_CORNER_FROM_INDEX = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 0.5], [0.0, 0.0, 1.0]])
_INDEX_FROM_CORNER = np.linalg.inv(_CORNER_FROM_INDEX)


def ida_matrix(resize: float, crop: tuple, flip: bool, rotate_deg: float, final_dim: tuple) -> np.ndarray:
    """The 3x3 pixel map of: scale by ``resize``, crop at ``crop=(x0, y0)``, flip, rotate.

    Args:
        resize: isotropic scale factor.
        crop: top-left corner ``(x0, y0)`` of the crop window in the resized image.
        flip: mirror the cropped image left-right.
        rotate_deg: rotation about the cropped image's centre, degrees (positive: counter-clockwise
            as seen on screen, BEVDepth's sign).
        final_dim: ``(H, W)`` of the output image.
    """
    fh, fw = final_dim
    scale_crop = np.array([[resize, 0.0, -crop[0]], [0.0, resize, -crop[1]], [0.0, 0.0, 1.0]])
    flip_m = np.array([[-1.0, 0.0, fw], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) if flip else np.eye(3)
    a = np.deg2rad(rotate_deg)
    cx, cy = fw / 2.0, fh / 2.0
    rot = np.array([[np.cos(a), np.sin(a), 0.0], [-np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    to_c = np.array([[1.0, 0.0, -cx], [0.0, 1.0, -cy], [0.0, 0.0, 1.0]])
    rot_c = np.linalg.inv(to_c) @ rot @ to_c
    return rot_c @ flip_m @ scale_crop


def warp_image(img: np.ndarray, ida: np.ndarray, final_dim: tuple, out: np.ndarray | None = None) -> np.ndarray:
    """Resample ``img`` (H, W, C) so that output pixel ``ida @ p`` shows input pixel ``p``.

    Shrinking first goes through ``cv2.INTER_AREA`` (no aliasing); the rest of the map is applied
    by one bilinear affine warp. Pixels from outside the input are 0.

    ``out``: a contiguous (fH, fW, C) array of ``img``'s dtype to write the result into (and return),
    e.g. the slot of a batch of images, so the warp needs no array and no copy of its own.
    """
    fh, fw = final_dim
    h, w = img.shape[:2]
    scale = np.sqrt(abs(np.linalg.det(ida[:2, :2])))
    if scale < 1.0:
        sw, sh = max(1, round(w * scale)), max(1, round(h * scale))
        img = cv2.resize(img, (sw, sh), interpolation=cv2.INTER_AREA)
        # cv2.resize maps pixel corners to pixel corners: x' = x * sw / w.
        ida = ida @ np.linalg.inv(np.diag([sw / w, sh / h, 1.0]))
    m = _INDEX_FROM_CORNER @ ida @ _CORNER_FROM_INDEX
    warped = cv2.warpAffine(img, m[:2], (fw, fh), dst=out, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                            borderValue=0)
    if out is None or warped is out:
        return warped
    out[...] = warped.reshape(out.shape)  # opencv wrote elsewhere (e.g. one channel: it drops the axis)
    return out


@TRANSFORMS.register_module()
class ImageAug3D:
    """BEVDepth's image augmentation, one draw per camera, shared by all frames.

    Training (``is_train=True``): ``resize ~ U(resize_lim)``, the crop's bottom edge sits
    ``U(bot_pct_lim)`` of the resized height above the image bottom, the crop's left edge is
    uniform, flip with probability 0.5 if ``rand_flip``, rotation ``~ U(rot_lim)`` degrees.
    Testing: ``resize = max(fH / H, fW / W)``, mean bottom crop, centred horizontally, no flip or
    rotation. Draws use numpy's global generator (seeded per sample by the engine).

    Updates ``img`` (T, N, fH, fW, 3) (when loaded), ``img_shape`` and ``ida`` (T, N, 3, 3).

    Args:
        final_dim: output ``(H, W)``.
        resize_lim: range of the scale factor in training.
        bot_pct_lim: range of the fraction of the resized image cut off at the bottom.
        rot_lim: range of the rotation in degrees (training only).
        rand_flip: random horizontal flips in training.
        is_train: training (random) or test (deterministic) augmentation.
    """

    def __init__(self, final_dim, resize_lim=(1.0, 1.0), bot_pct_lim=(0.0, 0.0), rot_lim=(0.0, 0.0),
                 rand_flip: bool = False, is_train: bool = True):
        self.final_dim = tuple(int(x) for x in final_dim)
        self.resize_lim = tuple(resize_lim)
        self.bot_pct_lim = tuple(bot_pct_lim)
        self.rot_lim = tuple(rot_lim)
        self.rand_flip = bool(rand_flip)
        self.is_train = bool(is_train)

    def sample_augmentation(self, height: int, width: int) -> np.ndarray:
        """Draw one camera's augmentation for an input of ``height x width``; returns the 3x3 ``A``."""
        fh, fw = self.final_dim
        if self.is_train:
            resize = np.random.uniform(*self.resize_lim)
            new_w, new_h = width * resize, height * resize
            crop_y = int((1.0 - np.random.uniform(*self.bot_pct_lim)) * new_h) - fh
            crop_x = int(np.random.uniform(0.0, max(0.0, new_w - fw)))
            flip = self.rand_flip and np.random.uniform() < 0.5
            rotate = np.random.uniform(*self.rot_lim)
        else:
            resize = max(fh / height, fw / width)
            new_w, new_h = width * resize, height * resize
            crop_y = int((1.0 - np.mean(self.bot_pct_lim)) * new_h) - fh
            crop_x = int(max(0.0, new_w - fw) / 2)
            flip, rotate = False, 0.0
        return ida_matrix(resize, (crop_x, crop_y), flip, rotate, self.final_dim)

    def __call__(self, results: dict) -> dict:
        if "depth_gt" in results:
            raise ValueError("ImageAug3D must run before PointsToDepthTargets (depth maps are per augmented pixel)")
        imgs = results.get("img")  # None: geometry only (LoadMultiViewImages(with_images=False))
        ida = results["ida"].copy()
        num_t, num_n = ida.shape[:2]
        height, width = results["img_shape"] if imgs is None else imgs.shape[2:4]
        out = None if imgs is None else np.zeros((num_t, num_n, *self.final_dim, imgs.shape[-1]), dtype=imgs.dtype)
        for n in range(num_n):
            a = self.sample_augmentation(height, width)
            for t in range(num_t):
                if out is not None:
                    warp_image(imgs[t, n], a, self.final_dim, out=out[t, n])
                ida[t, n] = a @ ida[t, n]
        if out is not None:
            results["img"] = out
        results["img_shape"] = self.final_dim
        results["ida"] = ida
        return results

    def __repr__(self):
        return (f"ImageAug3D(final_dim={self.final_dim}, resize_lim={self.resize_lim}, "
                f"bot_pct_lim={self.bot_pct_lim}, rot_lim={self.rot_lim}, rand_flip={self.rand_flip}, "
                f"is_train={self.is_train})")
