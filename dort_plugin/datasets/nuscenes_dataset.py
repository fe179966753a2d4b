"""``NuScenesDataset``: key-frame sequences of a nuScenes split, run through a pipeline."""
from __future__ import annotations

import logging
from pathlib import Path

from dort_plugin.datasets.collate import collate
from dort_plugin.datasets.info_cache import load_info_cache, table_signature
from dort_plugin.datasets.nuscenes_reader import TABLES, NuScenesReader
from dort_plugin.datasets.splits import split_scene_names
from dort_plugin.registry import DATASETS, TRANSFORMS

logger = logging.getLogger(__name__)


@DATASETS.register_module()
class NuScenesDataset:
    """Samples of one nuScenes split, each a sequence of ``num_frames`` key frames.

    ``dataset[i]`` runs the pipeline on ``{'frames': [info_0, info_1, ...], 'frame_valid': [...],
    'sample_idx': i, 'data_root': root}`` (see ``docs/internals.md``): ``frames[0]`` is sample
    ``i``, ``frames[t]`` its t-th previous key frame; at a scene start the earliest frame repeats
    and is flagged invalid. The infos' paths are relative to ``data_root``. ``collate_fn`` turns a
    list of samples into the batch (the data loader's ``collate_fn``).

    Args:
        root: dataset root.
        version: version directory, e.g. 'v1.0-trainval'.
        split: split name (:func:`dort_plugin.datasets.splits.split_scene_names`), e.g. 'train',
            'val', 'mini_val', a custom one of ``<root>/<version>/splits.json``, or 'all'.
        num_frames: key frames per sample (current + ``num_frames - 1`` past).
        pipeline: transforms, each a config dict of a registered ``TRANSFORMS`` type or a callable
            ``results -> results``.
        info_file: JSON info cache (``dort create-infos``); absolute or relative to ``root``. Used
            when it exists and is not older than the tables; otherwise the infos are read from the
            tables (slower, same result).
        test_mode: marks evaluation data (kept for the runner and the evaluator; the samples are the
            same).
        skip_missing: skip samples with a missing file, record or field (logged and counted in
            ``skipped``) instead of raising.

    Raises:
        NuScenesDataError: bad input (names the file, table, field and sample token).
        ValueError: an unknown split, a split with no sample, or an unusable info cache.
    """

    collate_fn = staticmethod(collate)

    def __init__(self, root, version: str, split: str, num_frames: int = 1, pipeline=(),
                 info_file=None, test_mode: bool = False, skip_missing: bool = False):
        if num_frames < 1:
            raise ValueError(f"num_frames must be >= 1, got {num_frames}")
        self.root = Path(root)
        self.version = version
        self.split = split
        self.num_frames = num_frames
        self.test_mode = test_mode
        self.skip_missing = skip_missing
        self.pipeline = [TRANSFORMS.build(t) if isinstance(t, dict) else t for t in pipeline]
        scene_names = split_scene_names(split, root, version)
        infos, self.skipped = self._load_infos(info_file, scene_names)
        if self.skipped:
            logger.warning("%s/%s split %s: skipped %d samples with missing input (first: %s)",
                           root, version, split, len(self.skipped), self.skipped[0]["reason"])
        self.infos = [info for info in infos if scene_names is None or info["scene_name"] in scene_names]
        if not self.infos:
            raise ValueError(f"split {split!r} of {self.root / version} holds no sample "
                             "(do its scene names exist in this version?)")
        self._index_of = {info["token"]: i for i, info in enumerate(self.infos)}

    def _load_infos(self, info_file, scene_names) -> tuple:
        """Infos (and skipped samples) from the cache when usable, else from the tables."""
        if info_file is not None:
            path = Path(info_file) if Path(info_file).is_absolute() else self.root / info_file
            if path.is_file():
                infos, metadata = load_info_cache(path)
                if self._cache_usable(path, metadata):
                    return infos, metadata.get("skipped", [])
            else:
                logger.info("info cache %s not found: reading the nuScenes tables", path)
        return NuScenesReader(self.root, self.version).read_infos(scene_names, skip_missing=self.skip_missing)

    def _cache_usable(self, path: Path, metadata: dict) -> bool:
        if metadata.get("version") != self.version:
            raise ValueError(f"info cache {path} holds version {metadata.get('version')!r}, "
                             f"not {self.version!r}")
        if metadata.get("skipped") and not self.skip_missing:
            raise ValueError(f"info cache {path} lacks {len(metadata['skipped'])} samples skipped for "
                             f"missing input (first: {metadata['skipped'][0]['reason']}); pass "
                             "skip_missing=True to accept that, or fix the data and rewrite the cache")
        tables = [self.root / self.version / f"{name}.json" for name in TABLES]
        if metadata.get("tables") != table_signature(tables):
            logger.warning("info cache %s is older than the tables of %s: reading the tables", path,
                           self.root / self.version)
            return False
        return True

    def __len__(self) -> int:
        return len(self.infos)

    def get_frames(self, idx: int) -> tuple:
        """Infos of sample ``idx`` and its previous key frames, with their valid flags.

        Returns:
            ``(frames, valid)``: ``num_frames`` infos (index 0 = sample ``idx``) and bools; past
            the start of the scene the earliest frame repeats with flag ``False``.
        """
        frames, valid = [self.infos[idx]], [True]
        while len(frames) < self.num_frames:
            prev = self._index_of.get(frames[-1]["prev"]) if valid[-1] else None
            if prev is None:
                frames.append(frames[-1])
                valid.append(False)
            else:
                frames.append(self.infos[prev])
                valid.append(True)
        return frames, valid

    def __getitem__(self, idx: int):
        frames, valid = self.get_frames(idx)
        results = {"frames": frames, "frame_valid": valid, "sample_idx": idx, "data_root": str(self.root)}
        for transform in self.pipeline:
            results = transform(results)
        return results
