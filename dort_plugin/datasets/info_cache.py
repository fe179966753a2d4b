"""The JSON info cache written by ``dort create-infos`` (:func:`create_infos`) and read by ``NuScenesDataset``.

File layout::

    {'metadata': {'format', 'version', 'tables': {name: [bytes, mtime_ns]}, 'skipped': [...]},
     'infos': [info, ...]}

Infos are stored as strict JSON: arrays become nested lists and NaN velocities become ``null``;
loading restores the in-memory types of :mod:`dort_plugin.datasets.nuscenes_reader` exactly
(floats round-trip bit for bit). ``tables`` records the size and modification time of every table
the infos were read from, so a cache older than its tables is detected.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dort_plugin.datasets.nuscenes_reader import TABLES, NuScenesReader
from dort_plugin.utils.io import atomic_write_json

FORMAT = 1
_MATRICES = ("ego2global", "sensor2ego", "intrinsic", "cam2ref")
_INT_ARRAYS = ("labels", "num_lidar_pts", "num_radar_pts")


def default_info_file(root, version: str) -> Path:
    """Where ``dort create-infos`` writes by default: ``<root>/dort_infos_<version>.json``."""
    return Path(root) / f"dort_infos_{version}.json"


def table_signature(table_files) -> dict:
    """``{table name: [size in bytes, mtime in ns]}`` of the given table paths."""
    signature = {}
    for path in table_files:
        stat = Path(path).stat()
        signature[Path(path).stem] = [stat.st_size, stat.st_mtime_ns]
    return signature


def _to_json(value):
    if isinstance(value, dict):
        return {k: _to_json(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "f":
            return np.where(np.isnan(value), None, value).tolist()
        return value.tolist()
    return value


def _from_json(info: dict) -> dict:
    info = dict(info, ego2global=np.asarray(info["ego2global"], dtype=np.float64))
    info["lidar"] = dict(info["lidar"], sensor2ego=np.asarray(info["lidar"]["sensor2ego"], dtype=np.float64))
    info["cams"] = {
        name: {k: np.asarray(v, dtype=np.float64) if k in _MATRICES else v for k, v in cam.items()}
        for name, cam in info["cams"].items()}
    ann = dict(info["ann"])
    # dtype=float turns the nulls back into NaN.
    ann["boxes"] = np.asarray(ann["boxes"], dtype=np.float64).reshape(-1, 9)
    for key in _INT_ARRAYS:
        ann[key] = np.asarray(ann[key], dtype=np.int64)
    info["ann"] = ann
    return info


def save_info_cache(path, infos: list, metadata: dict) -> None:
    """Write infos and their metadata (see the module doc) as strict JSON.

    The write is atomic: a full disk or a killed process leaves the previous cache intact.
    """
    payload = {"metadata": dict(metadata, format=FORMAT), "infos": [_to_json(info) for info in infos]}
    atomic_write_json(path, payload, allow_nan=False, separators=(",", ":"))


def load_info_cache(path) -> tuple:
    """Read a cache written by :func:`save_info_cache`.

    Returns:
        ``(infos, metadata)``.

    Raises:
        ValueError: the file is not an info cache of this format (message names the file).
    """
    with open(path, encoding="utf-8") as f:
        try:
            payload = json.load(f)
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise ValueError(f"info cache {path} is not valid JSON ({e}); "
                             "rewrite it with `dort create-infos`") from None
        except RecursionError:
            raise ValueError(f"info cache {path} is nested too deeply; rewrite it with `dort create-infos`") from None
    if not isinstance(payload, dict) or payload.get("metadata", {}).get("format") != FORMAT:
        raise ValueError(f"info cache {path}: not a dort info cache of format {FORMAT}; "
                         "rewrite it with `dort create-infos`")
    try:
        infos = [_from_json(info) for info in payload["infos"]]
    except KeyError as e:
        raise ValueError(f"info cache {path}: an info lacks the field {e}; rewrite it with `dort create-infos`") from e
    return infos, payload["metadata"]


def create_infos(root, version: str, out=None, skip_missing: bool = False) -> tuple:
    """Reads every key-frame sample of ``version`` and writes the JSON info cache.

    Returns:
        (path written, infos, skipped samples).
    """
    out = out or default_info_file(root, version)
    reader = NuScenesReader(root, version)
    # Signed as read: a later edit of a table makes the cache stale.
    tables = table_signature(reader.table_file(name) for name in TABLES)
    infos, skipped = reader.read_infos(skip_missing=skip_missing, progress=True)
    save_info_cache(out, infos, {"version": version, "tables": tables, "skipped": skipped})
    return out, infos, skipped
