"""Reading and writing ``.pth`` files: atomic writes, and the safe loader with errors naming the file.

The low-level half of checkpointing, shared by the engine (training checkpoints,
:mod:`dort_plugin.engine.checkpoint`) and the models (a detector's weights, the proposal cache),
so that no model imports the engine.
"""
from __future__ import annotations

from pathlib import Path

import torch

from dort_plugin.utils.io import atomic_open


def atomic_torch_save(obj, path) -> Path:
    """``torch.save`` to ``path`` through a temporary file, fsync and ``os.replace``.

    Raises:
        OSError: the write failed (a full disk, a size limit); ``path`` is left as it was.
    """
    try:
        with atomic_open(path, "wb") as f:
            torch.save(obj, f)
    except RuntimeError as err:  # torch.save wraps a failed write in a RuntimeError
        cause = err.__context__
        if isinstance(cause, OSError):
            raise OSError(cause.errno, f"cannot write checkpoint {path}: {cause.strerror}") from err
        raise
    return Path(path)


def load_checkpoint(path, map_location="cpu") -> dict:
    """Load a checkpoint with the safe loader; a clear error when it is missing or unreadable."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # a corrupt or foreign file: say which one
        raise RuntimeError(f"cannot load checkpoint {path}: {e}") from e
