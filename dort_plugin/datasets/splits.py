"""Train/val/test splits of nuScenes by scene name.

The official splits ship as package data (``nuscenes_splits.json``, generated from the devkit's
``create_splits_scenes``). A dataset may define its own splits in ``<root>/<version>/splits.json``
(a dict ``{split_name: [scene names]}``, the file devkit 1.2.0 reads for custom splits); when that
file names the requested split, it wins over the official list.
"""
from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

OFFICIAL_SPLITS_FILE = Path(__file__).with_name("nuscenes_splits.json")
ALL = "all"


@lru_cache(maxsize=None)
def official_splits() -> dict:
    """The official split lists: ``{'train', 'val', 'test', 'mini_train', 'mini_val'} -> scene names``."""
    with open(OFFICIAL_SPLITS_FILE) as f:
        return {name: tuple(scenes) for name, scenes in json.load(f).items()}


def custom_splits_file(root, version) -> Path:
    """Where a dataset keeps its own splits: ``<root>/<version>/splits.json``."""
    return Path(root) / version / "splits.json"


def _read_custom_splits(path: Path) -> dict:
    with open(path) as f:
        splits = json.load(f)
    if not isinstance(splits, dict) or not all(
            isinstance(v, list) and all(isinstance(s, str) for s in v) for v in splits.values()):
        raise ValueError(f"{path}: expected a JSON object mapping split names to lists of scene names")
    return splits


def split_scene_names(split: str, root=None, version: str | None = None) -> frozenset | None:
    """Scene names of a split.

    Args:
        split: 'train', 'val', 'test', 'mini_train', 'mini_val', a name defined in the dataset's
            ``splits.json``, or 'all'.
        root: dataset root; with ``version``, where a custom ``splits.json`` is looked up.
        version: dataset version directory name, e.g. 'v1.0-trainval'.

    Returns:
        The scene names, or ``None`` for 'all' (every scene of the version).

    Raises:
        ValueError: the split is neither official, nor in the custom file, nor 'all'.
    """
    if split == ALL:
        return None
    custom = {}
    if root is not None and version is not None:
        path = custom_splits_file(root, version)
        if path.is_file():
            custom = _read_custom_splits(path)
            if split in custom:
                return frozenset(custom[split])
    if split in official_splits():
        return frozenset(official_splits()[split])
    known = sorted({ALL, *official_splits(), *custom})
    raise ValueError(f"unknown split {split!r} for {root}/{version}; known splits: {', '.join(known)}")


def default_split(version: str) -> str:
    """The evaluation split of a version: ``mini_val``, ``test`` or ``val``."""
    if version.endswith("mini"):
        return "mini_val"
    return "test" if version.endswith("test") else "val"
