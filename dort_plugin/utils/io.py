"""Atomic file writes: a temporary file in the target's folder, fsync, then a rename over the target.

An interrupted or failed write (a full disk, a file size limit, a kill) never leaves a truncated
target: the previous file stays intact until the new one is complete on disk, and the temporary
file is removed on any error. Temporaries are named ``.<name>.<random>.tmp`` beside the target, so
that one left by a hard kill (SIGKILL, power loss) can be found and removed
(:func:`remove_stale_temporaries`).
"""
from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

_TMP_SUFFIX = ".tmp"


def _default_mode() -> int:
    """The permission bits ``open()`` would give a new file under the current umask."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def _fsync_folder(folder: Path) -> None:
    """Make a rename in ``folder`` durable (not every filesystem can open a folder)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_open(path, mode: str = "w", encoding: str | None = "utf-8"):
    """Open ``path`` for writing so that it is replaced only once the whole content is on disk.

    Args:
        path: the target file (its folder is created).
        mode: ``"w"`` (text) or ``"wb"`` (binary).
        encoding: text encoding (ignored in binary mode).

    Yields:
        The open temporary file; on a clean exit it is flushed, fsynced and renamed over ``path``.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=_TMP_SUFFIX, dir=path.parent)
    try:
        with os.fdopen(fd, mode, encoding=None if "b" in mode else encoding) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _default_mode())  # mkstemp's 0600 would make outputs private
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _fsync_folder(path.parent)


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (see the module doc)."""
    with atomic_open(path, "w") as f:
        f.write(text)
    return Path(path)


def atomic_write_json(path, obj, **dump_kwargs) -> Path:
    """``json.dump(obj, f, **dump_kwargs)`` to ``path`` atomically (see the module doc)."""
    with atomic_open(path, "w") as f:
        json.dump(obj, f, **dump_kwargs)
    return Path(path)


def stale_temporaries(path) -> list:
    """Temporary files that an interrupted atomic write of ``path`` left beside it."""
    path = Path(path)
    return sorted(path.parent.glob(f".{path.name}.*{_TMP_SUFFIX}"))


def remove_stale_temporaries(folder, pattern: str = "*") -> list:
    """Remove the atomic-write temporaries of targets matching ``pattern`` in ``folder``.

    Only call this where no other process writes such a target at the same time.

    Returns:
        The removed paths.
    """
    removed = []
    for tmp in sorted(Path(folder).glob(f".{pattern}.*{_TMP_SUFFIX}")):
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
            removed.append(tmp)
    return removed
