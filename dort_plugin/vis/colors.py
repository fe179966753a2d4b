"""Colours (BGR, for opencv) of the pictures: one per class, one per track id, GT vs predictions."""
from __future__ import annotations

import colorsys

from dort_plugin.datasets.classes import CLASSES

GT_COLOR = (60, 200, 60)         # green
PRED_COLOR = (40, 140, 255)      # orange: DORT (or whichever model's predictions are drawn)
PROPOSAL_COLOR = (255, 120, 200)  # violet: the proposal detector's boxes DORT starts from
TRACK_GT_COLOR = (150, 150, 150)  # thin grey ground truth under the coloured tracks
ID_SWITCH_COLOR = (255, 255, 255)
TEXT_COLOR = (255, 255, 255)
GRID_COLOR = (70, 70, 70)
EGO_COLOR = (255, 255, 255)
PANEL_COLOR = (32, 32, 32)       # background of legend strips and axis margins

_GOLDEN = 0.618033988749895


def _hsv_bgr(h: float, s: float = 0.75, v: float = 1.0) -> tuple:
    r, g, b = colorsys.hsv_to_rgb(h % 1.0, s, v)
    return int(b * 255), int(g * 255), int(r * 255)


CLASS_COLORS = tuple(_hsv_bgr(i / len(CLASSES)) for i in range(len(CLASSES)))


def track_color(track_id: int) -> tuple:
    """A distinct, stable colour per track id (golden-ratio hue steps)."""
    return _hsv_bgr(0.1 + int(track_id) * _GOLDEN, 0.8, 1.0)


def faded(color, strength: float, background=(0, 0, 0)) -> tuple:
    """``color`` blended towards ``background``: ``strength`` 1 keeps it, 0 gives the background."""
    s = min(max(float(strength), 0.0), 1.0)
    return tuple(int(round(b + s * (c - b))) for c, b in zip(color, background))
