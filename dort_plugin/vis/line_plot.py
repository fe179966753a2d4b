"""A small line-plot renderer on opencv (the package does not depend on matplotlib)."""
from __future__ import annotations

import cv2
import numpy as np

from dort_plugin.vis.plot_axes import FONT, INK, PALETTE, PlotFrame


def line_plot(series: dict, title: str, xlabel: str, ylabel: str, size=(900, 600)) -> np.ndarray:
    """Renders ``{label: (xs, ys)}`` as lines with markers; returns a BGR image (H, W, 3) uint8.

    Points whose y is None or NaN are skipped (a line breaks there). The y axis starts at 0.
    """
    width, height = size
    img = np.full((height, width, 3), 255, np.uint8)
    pts = [(float(x), float(y)) for xs, ys in series.values() for x, y in zip(xs, ys)
           if y is not None and np.isfinite(y)]
    if not pts:
        cv2.putText(img, "no data", (width // 2 - 60, height // 2), FONT, 1, INK, 2)
        return img
    xs_all, ys_all = zip(*pts)
    frame = PlotFrame(img, (90, 60, width - 30, height - 80), (min(xs_all), max(xs_all)),
                      (0.0, max(ys_all) * 1.1 or 1.0))
    frame.draw_axes(title, xlabel, ylabel)
    for k, (label, (xs, ys)) in enumerate(series.items()):
        color = PALETTE[k % len(PALETTE)]
        frame.polyline(xs, ys, color, 2)
        for x, y in zip(xs, ys):
            if y is not None and np.isfinite(y):
                cv2.circle(img, tuple(int(c) for c in frame.to_px(float(x), float(y))), 4, color, -1, cv2.LINE_AA)
        ly = frame.top + 20 + 22 * k
        cv2.line(img, (frame.left + 15, ly - 5), (frame.left + 45, ly - 5), color, 3)
        cv2.putText(img, label, (frame.left + 52, ly), FONT, 0.55, INK, 1, cv2.LINE_AA)
    return img
