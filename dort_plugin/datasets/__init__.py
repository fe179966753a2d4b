"""Datasets: nuScenes reading, the info cache, splits, the synthetic generator, the pipeline.

Importing the package registers its components (datasets, transforms).
"""
from . import samplers, transforms  # noqa: F401  (register the samplers and pipeline transforms)
from .concat_dataset import ConcatDataset  # registers it in DATASETS
from .nuscenes_dataset import NuScenesDataset  # registers it in DATASETS
from .nuscenes_reader import NuScenesDataError, NuScenesReader

__all__ = ["ConcatDataset", "NuScenesDataError", "NuScenesDataset", "NuScenesReader"]
