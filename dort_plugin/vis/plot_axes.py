"""Axes of the opencv plots: the data-to-pixel mapping, round ticks, grid, frame and labels."""
from __future__ import annotations

import cv2
import numpy as np

FONT = cv2.FONT_HERSHEY_SIMPLEX
INK, TICK_INK, GRID_INK = (0, 0, 0), (60, 60, 60), (228, 228, 228)
# Line colours of the plots (matplotlib's 'tab10' order), BGR.
PALETTE = tuple(c[::-1] for c in ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
                                  (140, 86, 75), (227, 119, 194), (127, 127, 127)))


def nice_ticks(lo: float, hi: float, count: int = 5) -> np.ndarray:
    """About ``count`` round tick values (1, 2, 2.5, 5 x 10^k steps) within ``[lo, hi]``."""
    span = max(hi - lo, 1e-9)
    raw = span / count
    mag = 10 ** np.floor(np.log10(raw))
    step = min((m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw), default=raw)
    return np.arange(np.ceil(lo / step) * step, hi + 1e-9 * span, step)


def _tick_label(t: float) -> str:
    return f"{t:.4g}" if abs(t) < 1e5 else f"{t:.2e}"


class PlotFrame:
    """A plot area ``rect = (left, top, right, bottom)`` (pixels) of ``img`` showing ``xlim x ylim``."""

    def __init__(self, img: np.ndarray, rect, xlim, ylim):
        self.img = img
        self.left, self.top, self.right, self.bottom = (int(r) for r in rect)
        # A degenerate range (one point, a constant) gets a unit span.
        self.x0, self.x1 = float(xlim[0]), max(float(xlim[1]), float(xlim[0]) + 1e-12)
        self.y0, self.y1 = float(ylim[0]), max(float(ylim[1]), float(ylim[0]) + 1e-12)
        if self.x1 - self.x0 < 1e-9:
            self.x1 = self.x0 + 1.0
        if self.y1 - self.y0 < 1e-9:
            self.y1 = self.y0 + 1.0

    def to_px(self, x, y) -> np.ndarray:
        """Integer pixels (..., 2) of data points."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        u = self.left + (x - self.x0) / (self.x1 - self.x0) * (self.right - self.left)
        v = self.bottom - (y - self.y0) / (self.y1 - self.y0) * (self.bottom - self.top)
        return np.round(np.stack([u, v], axis=-1)).astype(np.int32)

    def draw_axes(self, title: str = "", xlabel: str = "", ylabel: str = "") -> None:
        """Grid and tick labels at round values, the frame, the title and the axis labels."""
        img = self.img
        for t in nice_ticks(self.y0, self.y1):
            v = int(self.to_px(self.x0, t)[1])
            cv2.line(img, (self.left, v), (self.right, v), GRID_INK, 1)
            label = _tick_label(t)
            (tw, _), _ = cv2.getTextSize(label, FONT, 0.45, 1)
            cv2.putText(img, label, (self.left - tw - 6, v + 5), FONT, 0.45, TICK_INK, 1, cv2.LINE_AA)
        for t in nice_ticks(self.x0, self.x1):
            u = int(self.to_px(t, self.y0)[0])
            cv2.line(img, (u, self.top), (u, self.bottom), GRID_INK, 1)
            label = _tick_label(t)
            (tw, _), _ = cv2.getTextSize(label, FONT, 0.45, 1)
            cv2.putText(img, label, (u - tw // 2, self.bottom + 20), FONT, 0.45, TICK_INK, 1, cv2.LINE_AA)
        cv2.rectangle(img, (self.left, self.top), (self.right, self.bottom), INK, 1)
        if title:
            cv2.putText(img, title, (self.left, self.top - 14), FONT, 0.65, INK, 2, cv2.LINE_AA)
        if xlabel:
            (tw, _), _ = cv2.getTextSize(xlabel, FONT, 0.55, 1)
            cv2.putText(img, xlabel, ((self.left + self.right - tw) // 2, self.bottom + 44), FONT, 0.55, INK, 1,
                        cv2.LINE_AA)
        if ylabel:
            self._vertical_label(ylabel)

    def _vertical_label(self, text: str) -> None:
        (tw, th), _ = cv2.getTextSize(text, FONT, 0.55, 1)
        patch = np.full((th + 10, tw + 10, 3), 255, np.uint8)
        cv2.putText(patch, text, (5, th + 4), FONT, 0.55, INK, 1, cv2.LINE_AA)
        patch = cv2.rotate(patch, cv2.ROTATE_90_COUNTERCLOCKWISE)
        x = max(self.left - 80, 0)
        y = max((self.top + self.bottom - patch.shape[0]) // 2, 0)
        h = min(patch.shape[0], self.img.shape[0] - y)
        w = min(patch.shape[1], self.img.shape[1] - x)
        region = self.img[y:y + h, x:x + w]
        np.minimum(region, patch[:h, :w], out=region)

    def polyline(self, xs, ys, color, thickness: int = 1) -> None:
        """A line through the finite points; it breaks at NaN/None."""
        ys = np.array([np.nan if y is None else y for y in ys], dtype=np.float64)
        pts = self.to_px(np.asarray(xs, dtype=np.float64), np.nan_to_num(ys))
        ok = np.isfinite(ys)
        start = 0
        while start < len(ys):
            while start < len(ys) and not ok[start]:
                start += 1
            end = start
            while end < len(ys) and ok[end]:
                end += 1
            if end - start > 1:
                cv2.polylines(self.img, [pts[start:end].reshape(-1, 1, 2)], False, color, thickness, cv2.LINE_AA)
            start = end
