"""Loading transforms: multi-view images with their camera geometry, and 3D annotations.

The results dict enters the pipeline as ``{'frames': [info, ...], 'frame_valid': [...],
'sample_idx': i}`` (docs/internals.md); index 0 of ``frames`` is the current keyframe.
"""
from __future__ import annotations

import os

import cv2
import numpy as np

from dort_plugin.datasets.classes import CAMERAS, CLASSES
from dort_plugin.registry import TRANSFORMS
from dort_plugin.structures.transforms import invert_transform


def resolve_path(results: dict, path: str, data_root: str | None) -> str:
    """Absolute path of a file named relative to the dataset root.

    The root is the transform's ``data_root`` argument or else ``results['data_root']`` (set by
    the dataset); absolute paths are returned unchanged.
    """
    if os.path.isabs(path):
        return path
    root = data_root if data_root is not None else results.get("data_root")
    if root is None:
        raise KeyError(f"relative path {path!r} of sample {results['frames'][0].get('token')!r} needs a "
                       "data root: pass data_root= to the transform or set results['data_root']")
    return os.path.join(root, path)


_JPEG_START, _JPEG_END = b"\xff\xd8", b"\xff\xd9"
_PNG_START, _PNG_END = b"\x89PNG", b"IEND"
_TAIL = 1024  # bytes searched for the end marker (encoders may pad after it)


def read_image(path: str, what: str) -> np.ndarray:
    """An image file as (H, W, 3) uint8 BGR; a missing, unreadable or truncated file is an error.

    libjpeg decodes a JPEG cut short into a grey-filled image with only an unnamed warning, so
    JPEG and PNG files must end with their end marker (in their last kilobyte).

    Args:
        path: the image file.
        what: what the image is, for the message (e.g. ``"image of CAM_FRONT for sample 'abc'"``).
    """
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as e:
        raise FileNotFoundError(f"{path}: {what} is missing or unreadable ({e.strerror})") from e
    head, tail = data[:8].tobytes(), data[-_TAIL:].tobytes()
    if (head.startswith(_JPEG_START) and _JPEG_END not in tail) or (head.startswith(_PNG_START) and _PNG_END not in tail):
        raise ValueError(f"{path}: {what} is truncated (no end-of-image marker; {len(data)} bytes)")
    img = cv2.imdecode(data, cv2.IMREAD_COLOR) if len(data) else None
    if img is None:
        raise ValueError(f"{path}: {what} is not a decodable image ({len(data)} bytes)")
    return img


def info_field(info: dict, *keys):
    """``info[k0][k1]...``; a missing key raises a KeyError naming the dotted field and the sample."""
    value = info
    try:
        for key in keys:
            value = value[key]
    except (KeyError, TypeError) as e:
        raise KeyError(f"sample {info.get('token')!r}: info field {'.'.join(keys)} is missing") from e
    return value


@TRANSFORMS.register_module()
class LoadMultiViewImages:
    """Reads the six camera images of every frame with opencv, and the frames' geometry.

    Adds to ``results``:
        ``img`` (T, N, H, W, 3) uint8 BGR, cameras in ``classes.CAMERAS`` order;
        ``img_shape`` (H, W); ``intrinsics`` (T, N, 3, 3) and ``cam2ref`` (T, N, 4, 4) float64;
        ``ida`` (T, N, 3, 3) identity; ``ref2cur`` (T, 4, 4): frame t's reference frame to frame
        0's; ``time_offsets`` (T,) seconds ``t_0 - t_t``; ``bda`` (4, 4) identity.

    With ``with_images=False`` only the geometry is loaded (no ``img``; ``img_shape`` from the
    infos' ``width``/``height``): for a model that needs no pixels, e.g. DORT training on its
    detector's cached outputs.

    ``cache_mb`` keeps decoded images in memory, up to that many megabytes per process (each loader
    worker has its own; the runner keeps training workers from one epoch to the next), so later
    epochs skip reading and decoding them. The images come out the same; past the limit the
    others are decoded every time. For training sets that fit, e.g. the synthetic ones.

    Args:
        data_root: dataset root the info paths are relative to (default: ``results['data_root']``).
        cameras: camera names, in network order.
        with_images: read the images (default) or the geometry alone.
        cache_mb: megabytes of decoded images kept per process (0: none).
    """

    def __init__(self, data_root: str | None = None, cameras=CAMERAS, with_images: bool = True,
                 cache_mb: float = 0):
        if not float(cache_mb) >= 0:
            raise ValueError(f"LoadMultiViewImages: cache_mb must be >= 0, got {cache_mb!r}")
        self.data_root = data_root
        self.cameras = tuple(cameras)
        self.with_images = bool(with_images)
        self.cache_mb = float(cache_mb)
        self._cache, self._cached_bytes = {}, 0

    def _read(self, results: dict, info: dict, cam: str) -> np.ndarray:
        path = resolve_path(results, info_field(info, "cams", cam, "path"), self.data_root)
        img = self._cache.get(path)
        if img is None:
            img = read_image(path, f"image of {cam} for sample {info.get('token')!r}")
            if self._cached_bytes + img.nbytes <= self.cache_mb * 2**20:
                img.flags.writeable = False  # shared by every sample that shows it
                self._cache[path] = img
                self._cached_bytes += img.nbytes
        return img

    def _image_shape(self, frames: list) -> tuple:
        """(H, W) the infos give the images (all cameras alike), without reading them."""
        shapes = {(int(info_field(info, "cams", cam, "height")), int(info_field(info, "cams", cam, "width")))
                  for info in frames for cam in self.cameras}
        if len(shapes) != 1:
            raise ValueError(f"sample {frames[0].get('token')!r}: camera images differ in size {sorted(shapes)}")
        return shapes.pop()

    def __call__(self, results: dict) -> dict:
        frames = results["frames"]
        if self.with_images:
            imgs = [[self._read(results, info, cam) for cam in self.cameras] for info in frames]
            shapes = {im.shape for row in imgs for im in row}
            if len(shapes) != 1:
                raise ValueError(f"sample {frames[0].get('token')!r}: camera images differ in size {sorted(shapes)}")
            results["img"] = np.stack([np.stack(row) for row in imgs])
            results["img_shape"] = results["img"].shape[2:4]
        else:
            results["img_shape"] = self._image_shape(frames)
        results["intrinsics"] = np.array(
            [[info_field(info, "cams", cam, "intrinsic") for cam in self.cameras] for info in frames], dtype=np.float64)
        results["cam2ref"] = np.array(
            [[info_field(info, "cams", cam, "cam2ref") for cam in self.cameras] for info in frames], dtype=np.float64)
        num_t, num_n = len(frames), len(self.cameras)
        results["ida"] = np.tile(np.eye(3), (num_t, num_n, 1, 1))
        global2cur = invert_transform(info_field(frames[0], "ego2global"))
        results["ref2cur"] = np.stack([global2cur @ np.asarray(info_field(info, "ego2global"), dtype=np.float64)
                                       for info in frames])
        results["time_offsets"] = np.array([(frames[0]["timestamp"] - info_field(info, "timestamp")) * 1e-6
                                            for info in frames])
        results["bda"] = np.eye(4)
        return results

    def __repr__(self):
        return (f"LoadMultiViewImages(data_root={self.data_root!r}, cameras={self.cameras}, "
                f"with_images={self.with_images}, cache_mb={self.cache_mb})")


@TRANSFORMS.register_module()
class LoadAnnotations3D:
    """Ground truth of the current frame: ``gt_boxes`` (M, 9) float64 and ``gt_labels`` (M,) int64.

    Labels stay indices into ``classes.CLASSES`` (docs/internals.md); ``classes`` only selects which
    classes are kept.

    Velocity is NaN in the info where the devkit cannot compute it (an instance seen once).
    ``nan_velocity`` says what to do with such boxes: ``'zero'`` sets their velocity to 0 (as
    mmdet3d does; default), ``'drop'`` removes them, ``'keep'`` leaves the NaN (losses must mask it).

    Args:
        classes: names of the classes to keep (default: all ten).
        nan_velocity: ``'zero'``, ``'drop'`` or ``'keep'``.
        min_points: keep boxes with at least this many lidar + radar points (mmdet3d's
            ``valid_flag`` is ``min_points=1``); 0 keeps all.
    """

    NAN_MODES = ("zero", "drop", "keep")

    def __init__(self, classes=CLASSES, nan_velocity: str = "zero", min_points: int = 0):
        unknown = sorted(set(classes) - set(CLASSES))
        if unknown:
            raise ValueError(f"LoadAnnotations3D: unknown classes {unknown}; known: {CLASSES}")
        if nan_velocity not in self.NAN_MODES:
            raise ValueError(f"LoadAnnotations3D: nan_velocity={nan_velocity!r}, expected one of {self.NAN_MODES}")
        self.keep_labels = np.array(sorted(CLASSES.index(c) for c in classes), dtype=np.int64)
        self.nan_velocity = nan_velocity
        self.min_points = int(min_points)

    def __call__(self, results: dict) -> dict:
        info = results["frames"][0]
        token = info.get("token")
        if not np.allclose(results.get("bda", np.eye(4)), np.eye(4)):
            raise ValueError("LoadAnnotations3D must run before BEVAug3D (the boxes would miss the bda)")
        ann = info_field(info, "ann")
        # np.array copies: the info is shared by every sample that reads this frame.
        boxes = np.array(info_field(info, "ann", "boxes"), dtype=np.float64).reshape(-1, 9)
        labels = np.asarray(info_field(info, "ann", "labels"), dtype=np.int64).reshape(-1)
        if len(labels) != len(boxes):
            raise ValueError(f"sample {token!r}: ann.boxes has {len(boxes)} rows but ann.labels {len(labels)}")
        keep = np.isin(labels, self.keep_labels)
        if self.min_points > 0:
            pts = np.asarray(info_field(info, "ann", "num_lidar_pts")) + np.asarray(ann.get("num_radar_pts", 0))
            keep &= pts >= self.min_points
        nan_vel = np.isnan(boxes[:, 7:9]).any(axis=1)
        if np.isnan(boxes[:, :7]).any():
            raise ValueError(f"sample {token!r}: ann.boxes has NaN in centre, size or yaw")
        if self.nan_velocity == "drop":
            keep &= ~nan_vel
        elif self.nan_velocity == "zero":
            boxes[nan_vel, 7:9] = 0.0
        results["gt_boxes"] = boxes[keep]
        results["gt_labels"] = labels[keep]
        return results

    def __repr__(self):
        return (f"LoadAnnotations3D(labels={self.keep_labels.tolist()}, nan_velocity={self.nan_velocity!r}, "
                f"min_points={self.min_points})")
