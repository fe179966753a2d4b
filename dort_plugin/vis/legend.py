"""Legend strips and corner notes, so that a picture can be read without the docs (opencv).

A legend is a strip appended below a picture: one swatch and label per entry, wrapped onto as many
rows as the width needs, and a note (e.g. the score threshold) in its right-hand corner.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from dort_plugin.vis.colors import PANEL_COLOR, TEXT_COLOR, faded

FONT = cv2.FONT_HERSHEY_SIMPLEX
MARKERS = ("box", "line", "arrow", "triangle", "cross", "trail", "palette")
SWATCH_W, ROW_H, PAD = 26, 22, 8


@dataclass(frozen=True)
class LegendEntry:
    """One legend item.

    Attributes:
        label: text after the swatch.
        color: BGR colour, or a tuple of BGR colours for ``marker='palette'``.
        marker: swatch shape, one of :data:`MARKERS` (``'trail'`` fades from dim to full colour).
    """
    label: str
    color: tuple
    marker: str = "box"

    def __post_init__(self):
        if self.marker not in MARKERS:
            raise ValueError(f"LegendEntry {self.label!r}: marker {self.marker!r} is not one of {MARKERS}")


def text_width(text: str, scale: float) -> int:
    return cv2.getTextSize(text, FONT, scale, 1)[0][0]


def draw_marker(img: np.ndarray, entry: LegendEntry, x: int, y: int) -> None:
    """The swatch of ``entry`` in the box ``[x, x + SWATCH_W) x [y - 6, y + 6]``, in place."""
    x0, x1, c = x + 2, x + SWATCH_W - 4, entry.color
    if entry.marker == "box":
        cv2.rectangle(img, (x0, y - 5), (x1, y + 5), c, 1, cv2.LINE_AA)
        cv2.line(img, (x1, y - 5), (x1, y + 5), c, 2, cv2.LINE_AA)   # the thick front edge
    elif entry.marker == "line":
        cv2.line(img, (x0, y), (x1, y), c, 2, cv2.LINE_AA)
    elif entry.marker == "arrow":
        cv2.arrowedLine(img, (x0, y), (x1, y), c, 1, cv2.LINE_AA, tipLength=0.35)
    elif entry.marker == "triangle":
        cx = (x0 + x1) // 2
        cv2.fillPoly(img, [np.array([[cx + 7, y], [cx - 5, y - 5], [cx - 5, y + 5]], np.int32)], c, cv2.LINE_AA)
    elif entry.marker == "cross":
        cx = (x0 + x1) // 2
        draw_id_switch(img, (cx, y), c)
    elif entry.marker == "trail":
        steps = 5
        for k in range(steps):
            a = x0 + (x1 - x0) * k // steps
            b = x0 + (x1 - x0) * (k + 1) // steps
            cv2.line(img, (a, y), (b, y), faded(c, 0.2 + 0.8 * (k + 1) / steps), 2, cv2.LINE_AA)
    else:  # palette: a few colours side by side
        colors = list(c)
        for k, col in enumerate(colors):
            a = x0 + (x1 - x0) * k // len(colors)
            b = x0 + (x1 - x0) * (k + 1) // len(colors)
            cv2.rectangle(img, (a, y - 5), (b - 1, y + 5), col, -1)


def draw_id_switch(img: np.ndarray, centre, color, radius: int = 6) -> None:
    """The ID-switch mark: a circle with a cross, in place."""
    cx, cy = int(centre[0]), int(centre[1])
    cv2.circle(img, (cx, cy), radius, color, 1, cv2.LINE_AA)
    d = int(round(radius * 0.7))
    cv2.line(img, (cx - d, cy - d), (cx + d, cy + d), color, 1, cv2.LINE_AA)
    cv2.line(img, (cx - d, cy + d), (cx + d, cy - d), color, 1, cv2.LINE_AA)


def legend_strip(width: int, entries, note: str = "", scale: float = 0.42) -> np.ndarray:
    """A strip ``(H, width, 3)`` with the entries laid out left to right, wrapping as needed.

    Args:
        width: strip width in pixels (that of the picture it goes under).
        entries: :class:`LegendEntry` items.
        note: text for the right-hand corner of the first row (e.g. ``'score >= 0.30'``).
        scale: font scale.

    Returns:
        (H, width, 3) uint8 BGR, ``H`` a multiple of the row height plus padding.
    """
    note_w = text_width(note, scale) + 2 * PAD if note else 0
    rows, row, used = [], [], PAD
    for entry in entries:
        item_w = SWATCH_W + text_width(entry.label, scale) + 2 * PAD
        limit = width - (note_w if not rows else 0)
        if row and used + item_w > limit:
            rows.append(row)
            row, used = [], PAD
        row.append((entry, used))
        used += item_w
    if row or not rows:
        rows.append(row)
    strip = np.full((len(rows) * ROW_H + PAD, width, 3), PANEL_COLOR, np.uint8)
    for r, items in enumerate(rows):
        y = PAD // 2 + r * ROW_H + ROW_H // 2
        for entry, x in items:
            draw_marker(strip, entry, x, y)
            cv2.putText(strip, entry.label, (x + SWATCH_W, y + 5), FONT, scale, TEXT_COLOR, 1, cv2.LINE_AA)
    if note:
        cv2.putText(strip, note, (width - note_w + PAD, PAD // 2 + ROW_H // 2 + 5), FONT, scale, TEXT_COLOR, 1,
                    cv2.LINE_AA)
    return strip


def with_legend(img: np.ndarray, entries, note: str = "", scale: float = 0.42) -> np.ndarray:
    """``img`` with :func:`legend_strip` appended below it."""
    return np.concatenate([img, legend_strip(img.shape[1], entries, note, scale)], axis=0)


def draw_corner_note(img: np.ndarray, text: str, corner: str = "top-right", scale: float = 0.42) -> np.ndarray:
    """Writes ``text`` on a dark plate in a corner of ``img`` (``'top-left'``, ``'top-right'``,
    ``'bottom-left'``, ``'bottom-right'``), in place; returns ``img``."""
    (tw, th), base = cv2.getTextSize(text, FONT, scale, 1)
    h, w = img.shape[:2]
    x = 4 if corner.endswith("left") else w - tw - 8
    y = 4 if corner.startswith("top") else h - th - base - 8
    cv2.rectangle(img, (x, y), (x + tw + 4, y + th + base + 4), PANEL_COLOR, -1)
    cv2.putText(img, text, (x + 2, y + th + 2), FONT, scale, TEXT_COLOR, 1, cv2.LINE_AA)
    return img
