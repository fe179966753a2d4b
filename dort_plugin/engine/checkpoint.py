"""Atomic checkpoints that load with ``torch.load(weights_only=True)``, their retention and resume.

A checkpoint is written to a temporary file in the target folder and renamed over the target, so
an interrupted write never leaves a truncated file. Everything stored is a tensor or a plain Python
value (the RNG states are converted), which keeps the safe loader usable.

A work dir holds ``epoch_N.pth`` / ``iter_N.pth`` (at most ``max_keep_ckpts`` of them, the
newest) and ``latest.pth``. Resuming a work dir takes the newest checkpoint that loads and holds
everything a resume needs (:data:`RESUME_KEYS`), so a run killed while writing ``latest.pth``
resumes from the ``iter_N.pth`` written just before. The file I/O itself (``atomic_torch_save``,
``load_checkpoint``) is :mod:`dort_plugin.utils.checkpoint_io`, re-exported here.
"""
from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import torch

from dort_plugin.utils.checkpoint_io import atomic_torch_save, load_checkpoint
from dort_plugin.utils.io import remove_stale_temporaries

__all__ = ["RESUME_KEYS", "atomic_torch_save", "check_resume_state", "find_resume_checkpoint", "get_rng_states",
           "load_checkpoint", "numbered_checkpoints", "prune_checkpoints", "remove_stale_checkpoint_temporaries",
           "set_rng_states"]

RESUME_KEYS = ("meta", "state_dict", "optimizer", "rng")
LATEST = "latest.pth"
_NUMBERED = ("epoch_*.pth", "iter_*.pth")


def check_resume_state(state, path) -> None:
    """Raise a ValueError naming ``path`` when ``state`` lacks what an exact resume needs."""
    if not isinstance(state, dict):
        raise ValueError(f"resume {path}: not a training checkpoint (a {type(state).__name__}, not a dict)")
    missing = [key for key in RESUME_KEYS if key not in state]
    if missing:
        raise ValueError(
            f"resume {path}: not a training checkpoint, it lacks {', '.join(map(repr, missing))} "
            "(a weights-only file?); start from its weights with --cfg-options load_from=PATH instead")
    meta_missing = [k for k in ("epoch", "iter", "iter_in_epoch") if k not in state["meta"]]
    if meta_missing:
        raise ValueError(f"resume {path}: field 'meta' lacks {', '.join(map(repr, meta_missing))}")


def numbered_checkpoints(work_dir) -> list:
    """``epoch_N.pth`` and ``iter_N.pth`` of ``work_dir``, oldest first (by modification time)."""
    paths = [p for pattern in _NUMBERED for p in Path(work_dir).glob(pattern) if p.is_file()]
    return sorted(paths, key=lambda p: (p.stat().st_mtime_ns, p.name))


def find_resume_checkpoint(work_dir, map_location="cpu") -> tuple:
    """The newest checkpoint of ``work_dir`` that loads and can be resumed from.

    ``latest.pth`` is normally the newest; when a kill interrupted its write, or it is missing or
    unreadable, the newest valid ``iter_N.pth`` / ``epoch_N.pth`` is taken instead.

    Returns:
        ``(path, state, skipped)``: ``skipped`` lists ``"path: reason"`` of newer unusable files.

    Raises:
        FileNotFoundError: no usable checkpoint in ``work_dir``.
    """
    work_dir = Path(work_dir)
    candidates = numbered_checkpoints(work_dir)
    latest = work_dir / LATEST
    if latest.is_file():  # on a tie latest.pth wins: it is written right after its twin
        candidates.append(latest)
        candidates.sort(key=lambda p: (p.stat().st_mtime_ns, p == latest))
    skipped = []
    for path in reversed(candidates):
        try:
            state = load_checkpoint(path, map_location=map_location)
            check_resume_state(state, path)
        except (RuntimeError, ValueError) as err:
            skipped.append(f"{path.name}: {err}")
            continue
        return path, state, skipped
    reasons = f" ({'; '.join(skipped)})" if skipped else ""
    raise FileNotFoundError(f"resume: no checkpoint to resume from in {work_dir}{reasons}")


def prune_checkpoints(work_dir, max_keep: int) -> list:
    """Delete all but the ``max_keep`` newest numbered checkpoints (``latest.pth`` stays).

    Args:
        max_keep: how many to keep; ``-1`` (or any value < 1) keeps them all.

    Returns:
        The deleted paths.
    """
    if max_keep < 1:
        return []
    old = numbered_checkpoints(work_dir)[:-max_keep]
    for path in old:
        path.unlink(missing_ok=True)
    return old


def remove_stale_checkpoint_temporaries(work_dir) -> list:
    """Remove the temporaries that a killed checkpoint write left in ``work_dir``."""
    return remove_stale_temporaries(work_dir, "*.pth")


def get_rng_states() -> dict:
    """Python, numpy and torch RNG states as safe-loadable values."""
    np_state = np.random.get_state()
    states = {
        "python": random.getstate(),
        "numpy": {"keys": torch.from_numpy(np_state[1].astype(np.int64)), "pos": int(np_state[2]),
                  "has_gauss": int(np_state[3]), "cached_gaussian": float(np_state[4])},
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def set_rng_states(states: dict) -> None:
    """Restore what :func:`get_rng_states` captured."""
    py = states["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    npst = states["numpy"]
    np.random.set_state(("MT19937", npst["keys"].numpy().astype(np.uint32), npst["pos"],
                         npst["has_gauss"], npst["cached_gaussian"]))
    torch.set_rng_state(states["torch"])
    if "cuda" in states and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(states["cuda"])
