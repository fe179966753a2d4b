"""A columnar set of evaluation boxes (global frame) and the devkit's box filters.

Detection and tracking metrics run on a :class:`BoxTable`: one numpy array per field, one row per
box, rows grouped by sample in submission (or annotation) order. Rows carry the fields the nuScenes
devkit's ``DetectionBox`` / ``TrackingBox`` carry, already in the global frame; the conversion from
our reference-frame boxes lives in :mod:`dort_plugin.evaluation.submission` only.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np

from dort_plugin.structures.transforms import quaternion_to_matrix

# Per-row column: (width or None for a scalar column, dtype, default value).
_COLUMNS = {
    "sample": (None, np.int64, 0), "translation": (3, np.float64, 0.0), "size": (3, np.float64, 1.0),
    "yaw": (None, np.float64, 0.0), "velocity": (2, np.float64, 0.0), "label": (None, np.int64, 0),
    "score": (None, np.float64, -1.0), "attribute": (None, np.int64, -1),
    "num_pts": (None, np.int64, -1), "track": (None, np.int64, -1),
}


@dataclass
class BoxTable:
    """Boxes of many samples, one row per box.

    Attributes:
        tokens: sample tokens; ``sample`` indexes into it.
        sample: (N,) int64 sample index of each box.
        translation: (N, 3) global centre, metres.
        size: (N, 3) ``[w, l, h]`` as nuScenes stores it.
        yaw: (N,) global yaw of the quaternion as the devkit measures it (``quaternion_yaw``).
        velocity: (N, 2) global velocity, m/s (NaN allowed, as for some devkit annotations).
        label: (N,) int64 index into ``CLASSES``.
        score: (N,) detection or tracking score (-1 for ground truth).
        attribute: (N,) int64 index into ``ATTRIBUTES``, -1 for none.
        num_pts: (N,) int64 lidar + radar points (-1 for predictions, never filtered).
        track: (N,) int64 index into ``track_names`` (-1 when not tracked).
        track_names: tracking ids (instance tokens for ground truth).
    """

    tokens: list
    sample: np.ndarray
    translation: np.ndarray
    size: np.ndarray
    yaw: np.ndarray
    velocity: np.ndarray
    label: np.ndarray
    score: np.ndarray
    attribute: np.ndarray
    num_pts: np.ndarray
    track: np.ndarray
    track_names: list = field(default_factory=list)

    @classmethod
    def row_fields(cls) -> tuple:
        """Names of the per-row columns."""
        return tuple(f.name for f in fields(cls) if f.name not in ("tokens", "track_names"))

    @classmethod
    def empty(cls, tokens) -> "BoxTable":
        """A table without boxes over ``tokens``."""
        return cls.from_columns(tokens, sample=np.zeros(0, np.int64))

    @classmethod
    def from_columns(cls, tokens, track_names=(), **columns) -> "BoxTable":
        """Build a table from columns; omitted ones get their defaults (score -1, no attribute...).

        Args:
            tokens: sample tokens.
            track_names: tracking ids indexed by ``track``.
            **columns: any of :meth:`row_fields`; ``sample`` is required.
        """
        n = len(columns["sample"])
        out = {}
        for name in cls.row_fields():
            width, dtype, default = _COLUMNS[name]
            value = columns.pop(name, None)
            shape = (n,) if width is None else (n, width)
            out[name] = np.full(shape, default, dtype) if value is None else np.asarray(value, dtype).reshape(shape)
        if columns:
            raise TypeError(f"unknown BoxTable columns: {sorted(columns)}")
        return cls(tokens=list(tokens), track_names=list(track_names), **out)

    def __len__(self) -> int:
        return len(self.sample)

    def subset(self, mask) -> "BoxTable":
        """The rows selected by a boolean mask or an index array (order kept)."""
        return replace(self, **{name: getattr(self, name)[mask] for name in self.row_fields()})


def ego_distance(table: BoxTable, ego_translation: np.ndarray) -> np.ndarray:
    """Planar distance (N,) from the ego vehicle, as the devkit's ``add_center_dist``/``ego_dist``.

    Args:
        table: boxes.
        ego_translation: (S, 3) global ego position at each sample's LIDAR_TOP time, indexed like
            ``table.tokens``.
    """
    offset = table.translation[:, :2] - np.asarray(ego_translation, np.float64)[table.sample, :2]
    return np.sqrt(np.sum(offset ** 2, axis=1))


def in_bike_rack(table: BoxTable, bike_racks: dict) -> np.ndarray:
    """Whether each box centre lies in a bike rack of its sample (devkit's ``points_in_box``).

    Args:
        table: boxes.
        bike_racks: sample index -> ``(translation (K, 3), size (K, 3) [w, l, h], rotation (K, 4))``
            of its ``static_object.bicycle_rack`` annotations (global frame).

    Returns:
        (N,) bool; boundaries count as inside, as in the devkit.
    """
    inside = np.zeros(len(table), bool)
    for sample, (centre, size, rotation) in bike_racks.items():
        rows = np.flatnonzero(table.sample == sample)
        for c, (w, l, h), q in zip(np.asarray(centre, np.float64), np.asarray(size, np.float64), rotation):
            local = (table.translation[rows] - c) @ quaternion_to_matrix(q)  # rows of R^T (p - c)
            inside[rows] |= np.all(np.abs(local) <= np.array([l, w, h]) / 2, axis=1)
    return inside


def filter_boxes(table: BoxTable, ego_translation: np.ndarray, class_range: dict, classes,
                 bike_racks: dict | None = None) -> BoxTable:
    """The devkit's ``filter_eval_boxes``: class range, ``num_pts == 0``, then bike racks.

    Boxes of classes missing from ``class_range`` are dropped (as the tracking task does for
    barriers, cones and construction vehicles).

    Args:
        table: boxes (ground truth or predictions).
        ego_translation: (S, 3), see :func:`ego_distance`.
        class_range: class name -> maximum planar distance (strict ``<``, as the devkit).
        classes: class names indexed by ``table.label``.
        bike_racks: see :func:`in_bike_rack`; bicycles and motorcycles inside one are dropped.
            ``None`` skips the rule (the info dicts do not carry bike racks, see ``gt.py``).
    """
    max_dist = np.array([class_range.get(name, -np.inf) for name in classes], np.float64)
    keep = ego_distance(table, ego_translation) < max_dist[table.label]
    keep &= table.num_pts != 0  # predictions have -1 points
    if bike_racks:
        cycles = np.isin(np.asarray(classes)[table.label], ("bicycle", "motorcycle"))
        keep &= ~(cycles & in_bike_rack(table, bike_racks))
    return table.subset(keep)
