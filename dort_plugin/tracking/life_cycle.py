"""Track life cycle: the set of live tracks, births, deaths after too many misses, scene resets."""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np


@dataclass
class Tracks:
    """Live tracks as parallel arrays (T = number of tracks).

    Attributes:
        ids: (T,) int64 track ids, unique over the tracker's lifetime.
        labels: (T,) int64 class indices.
        state: (T, 4) Kalman state ``[x, y, vx, vy]`` in the last frame's reference frame.
        cov: (T, 2, 2) Kalman covariance of (position, velocity), shared by the x and y axes.
        misses: (T,) consecutive frames without a matched detection.
        hits: (T,) frames with a matched detection (including the birth).
        score_sum: (T,) sum of the scores of the track's detections (its output score is
            derived from it, see ``Tracker``).
    """

    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    labels: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    state: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    cov: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2)))
    misses: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    hits: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    score_sum: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __len__(self) -> int:
        return len(self.ids)

    def select(self, index) -> "Tracks":
        """The tracks at ``index`` (bool mask or integer indices)."""
        index = np.asarray(index)
        index = np.flatnonzero(index) if index.dtype == bool else index
        return Tracks(*(getattr(self, name).take(index, 0) for name in _FIELDS))  # take: fast

    def extend(self, other: "Tracks") -> "Tracks":
        """These tracks followed by ``other``'s."""
        if not len(other):
            return self
        return Tracks(*(np.concatenate([getattr(self, name), getattr(other, name)])
                        for name in _FIELDS))


_FIELDS = tuple(f.name for f in fields(Tracks))


class LifeCycle:
    """Births and deaths of tracks.

    Args:
        max_misses: a track unmatched more than this many consecutive frames is removed.
    """

    def __init__(self, max_misses: int = 2):
        if isinstance(max_misses, bool) or int(max_misses) != max_misses or max_misses < 0:
            raise ValueError(f"tracker config 'max_misses' must be an integer >= 0, "
                             f"got {max_misses!r}")
        self.max_misses = int(max_misses)
        self._next_id = 0

    def new_ids(self, n: int) -> np.ndarray:
        """``n`` fresh track ids (never reused, also across scenes)."""
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        return ids

    def birth(self, labels: np.ndarray, state: np.ndarray, cov: np.ndarray,
              scores: np.ndarray) -> Tracks:
        """New tracks, one per unmatched detection (``scores`` (N,) their detection scores)."""
        n = len(labels)
        return Tracks(ids=self.new_ids(n), labels=labels.astype(np.int64), state=state, cov=cov,
                      misses=np.zeros(n, dtype=np.int64), hits=np.ones(n, dtype=np.int64),
                      score_sum=np.asarray(scores, dtype=np.float64))

    def step(self, tracks: Tracks, matched: np.ndarray) -> Tracks:
        """Count hits and misses for a frame and drop the tracks that missed too often.

        Args:
            tracks: the tracks before births.
            matched: (T,) bool, whether each track got a detection this frame.
        """
        tracks.misses = (tracks.misses + 1) * ~matched   # 0 when matched
        tracks.hits = tracks.hits + matched
        alive = tracks.misses <= self.max_misses
        return tracks if alive.all() else tracks.select(alive)
