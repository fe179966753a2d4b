"""``DetectorOutputCache``: a frozen proposal detector's outputs per training sample.

With the detector frozen and a deterministic pipeline, its frustum and proposals for a sample never
change, so DORT computes them once per sample token. The cache lives in memory and, with a
``cache_dir``, also on disk (one ``<token>.pt`` per sample, written atomically, read with
``weights_only=True``), so a second DORT run around the same detector (e.g. the demo's static and
predicted-motion variants, or a resumed run) skips the detector entirely.

The directory records which detector filled it (``meta.json``: the checkpoint's path, size and
modification time); opening it for another detector is an error rather than silently stale data.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

from dort_plugin.utils.checkpoint_io import atomic_torch_save, load_checkpoint
from dort_plugin.utils.io import atomic_write_json


def checkpoint_fingerprint(checkpoint) -> dict:
    """What identifies a detector's weights file: resolved path, size and mtime."""
    path = Path(checkpoint).resolve()
    stat = path.stat()
    return {"checkpoint": str(path), "size": stat.st_size, "mtime_ns": stat.st_mtime_ns}


def cache_covers(cache_dir, checkpoint, tokens) -> bool:
    """Whether ``cache_dir`` holds the outputs of ``checkpoint``'s detector for every sample token
    (then DORT trains on them without loading a single image)."""
    meta = Path(cache_dir) / "meta.json"
    if not meta.is_file() or json.loads(meta.read_text()) != checkpoint_fingerprint(checkpoint):
        return False
    return all((Path(cache_dir) / f"{t}.pt").is_file() for t in tokens)


class DetectorOutputCache:
    """Per-token dict of CPU tensors, optionally mirrored to ``cache_dir``.

    Args:
        cache_dir: directory of the on-disk copy (``None``: memory only).
        fingerprint: identifies the detector (see :func:`checkpoint_fingerprint`).
    """

    def __init__(self, cache_dir=None, fingerprint: dict | None = None):
        self._memory = {}
        self.cache_dir = Path(cache_dir) if cache_dir else None
        if self.cache_dir is not None:
            self._check_meta(fingerprint or {})

    def _check_meta(self, fingerprint: dict) -> None:
        meta = self.cache_dir / "meta.json"
        if meta.is_file():
            stored = json.loads(meta.read_text())
            if stored != fingerprint:
                raise ValueError(f"DORT cache_dir {self.cache_dir} was filled by another detector "
                                 f"({stored}, now {fingerprint}); delete it or pick another cache_dir")
            return
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_json(meta, fingerprint, indent=2)

    def _file(self, token: str) -> Path:
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", token):
            raise ValueError(f"DORT cache: sample token {token!r} is not usable as a file name")
        return self.cache_dir / f"{token}.pt"

    def __contains__(self, token: str) -> bool:
        if token in self._memory:
            return True
        return self.cache_dir is not None and self._file(token).is_file()

    def get(self, token: str) -> dict:
        if token not in self._memory:
            self._memory[token] = load_checkpoint(self._file(token))
        return self._memory[token]

    def put(self, token: str, entry: dict) -> None:
        """Stores ``entry`` (tensors, tuples, numbers and dicts of them) for ``token``."""
        self._memory[token] = entry
        if self.cache_dir is not None:
            atomic_torch_save(entry, self._file(token))
