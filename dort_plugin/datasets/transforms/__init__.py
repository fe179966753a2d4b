"""The data pipeline: registered ``TRANSFORMS`` operating on a sample's results dict.

A results dict enters as ``{'frames': [info_0, ...], 'frame_valid': [...], 'sample_idx': i}``
(docs/internals.md) and the transforms add, in a typical order:

* ``LoadMultiViewImages``: ``img`` (T, N, H, W, 3) uint8 BGR, ``img_shape``, ``intrinsics``,
  ``cam2ref``, ``ida`` (identity), ``ref2cur``, ``time_offsets``, ``bda`` (identity);
* ``LoadAnnotations3D``: ``gt_boxes`` (M, 9), ``gt_labels`` (M,);
* ``ImageAug3D``: resized / cropped / flipped ``img`` and updated ``ida``;
* ``BEVAug3D``: ``bda`` applied to ``gt_boxes``, ``cam2ref`` and ``ref2cur``;
* ``PointsToDepthTargets``: ``depth_gt`` (T', N, H / s, W / s), the nearest point per ``s x s`` patch
  (``downsample=s``; after ``ImageAug3D``) of the first ``T'`` frames (``num_frames``);
* ``NormalizeMultiViewImages``: float32 normalised ``img``, or (``in_model=True``) ``img`` left uint8
  with ``img_norm`` recorded for the model to normalise;
* ``PackDetInputs``: the tensors of one sample; :func:`dort_plugin.datasets.collate.collate`
  stacks them into the batch.

Order rules are checked: annotations load before ``BEVAug3D``, depth targets after
``ImageAug3D``.
"""
from . import bev_aug, depth, formatting, image_aug, loading, normalize  # noqa: F401  (register)
from .bev_aug import BEVAug3D, bda_matrix
from .depth import PointsToDepthTargets, depth_map, load_lidar_points
from .formatting import PackDetInputs
from .image_aug import ImageAug3D, ida_matrix, warp_image
from .loading import LoadAnnotations3D, LoadMultiViewImages
from .normalize import NormalizeMultiViewImages

__all__ = ["BEVAug3D", "ImageAug3D", "LoadAnnotations3D", "LoadMultiViewImages", "NormalizeMultiViewImages",
           "PackDetInputs", "PointsToDepthTargets", "bda_matrix", "depth_map", "ida_matrix",
           "load_lidar_points", "warp_image"]
