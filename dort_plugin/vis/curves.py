"""Training curves (opencv): one panel per key, several runs overlaid, raw and smoothed.

Like mmdet's ``analyze_logs.py plot_curve``, with each curve drawn twice: the raw values thin and
light, an exponential moving average (TensorBoard's debiased one) thick on top.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from dort_plugin.vis.colors import faded
from dort_plugin.vis.plot_axes import FONT, INK, PALETTE, PlotFrame
from dort_plugin.vis.train_log import default_keys, read_train_log

PANEL_SIZE = (960, 300)
MARGINS = dict(left=90, right=30, top=40, bottom=62)


def smooth(values, weight: float) -> np.ndarray:
    """Debiased exponential moving average: ``s_t = w s_{t-1} + (1 - w) v_t``, divided by
    ``1 - w^t`` so the first values are not pulled towards 0; ``weight`` 0 returns the values.

    Args:
        values: (T,) the raw curve.
        weight: in ``[0, 1)``.
    """
    if not 0.0 <= weight < 1.0:
        raise ValueError(f"smoothing weight must be in [0, 1), got {weight}")
    values = np.asarray(values, dtype=np.float64)
    out = np.empty_like(values)
    acc = 0.0
    for t, v in enumerate(values):
        acc = weight * acc + (1.0 - weight) * v
        out[t] = acc / (1.0 - weight ** (t + 1))
    return out


def _panel(key: str, runs: dict, weight: float) -> np.ndarray:
    width, height = PANEL_SIZE
    img = np.full((height, width, 3), 255, np.uint8)
    data = {name: curves[key] for name, curves in runs.items() if key in curves and curves[key][0]}
    if not data:
        frame = PlotFrame(img, (MARGINS["left"], MARGINS["top"], width - MARGINS["right"], height - MARGINS["bottom"]),
                          (0, 1), (0, 1))
        frame.draw_axes(key, "iteration")
        cv2.putText(img, f"no '{key}' records (fewer iterations than the log interval?)",
                    (MARGINS["left"] + 20, height // 2), FONT, 0.55, INK, 1, cv2.LINE_AA)
        return img
    xs = np.concatenate([np.asarray(i, dtype=np.float64) for i, _ in data.values()])
    ys = np.concatenate([np.asarray(v, dtype=np.float64) for _, v in data.values()])
    ys = ys[np.isfinite(ys)]
    lo, hi = (float(ys.min()), float(ys.max())) if len(ys) else (0.0, 1.0)
    pad = 0.05 * (hi - lo) if hi > lo else max(abs(hi) * 0.1, 0.5)
    frame = PlotFrame(img, (MARGINS["left"], MARGINS["top"], width - MARGINS["right"], height - MARGINS["bottom"]),
                      (min(0.0, xs.min()), xs.max()), (lo - pad, hi + pad))
    frame.draw_axes(key, "iteration")
    for k, (name, (iters, values)) in enumerate(data.items()):
        color = PALETTE[list(runs).index(name) % len(PALETTE)]
        frame.polyline(iters, values, faded(color, 0.35, (255, 255, 255)), 1)
        if len(values) == 1:
            cv2.circle(img, tuple(int(c) for c in frame.to_px(iters[0], values[0])), 3, color, -1, cv2.LINE_AA)
        frame.polyline(iters, smooth(values, weight), color, 2)
    return img


def _legend(width: int, runs: dict, weight: float) -> np.ndarray:
    names = [name if any(c[0] for c in curves.values()) else f"{name} (no training records)"
             for name, curves in runs.items()]
    strip = np.full((26 + 22 * ((len(names) + 2) // 3), width, 3), 255, np.uint8)
    cv2.putText(strip, f"thin, light: raw values; thick: smoothed (EMA, weight {weight:g}); x: training iteration",
                (MARGINS["left"], 18), FONT, 0.5, INK, 1, cv2.LINE_AA)
    col_w = (width - MARGINS["left"]) // 3
    for k, name in enumerate(names):
        x, y = MARGINS["left"] + (k % 3) * col_w, 40 + (k // 3) * 22
        color = PALETTE[k % len(PALETTE)]
        cv2.line(strip, (x, y - 5), (x + 30, y - 5), color, 3, cv2.LINE_AA)
        cv2.putText(strip, name, (x + 38, y), FONT, 0.5, INK, 1, cv2.LINE_AA)
    return strip


def draw_curves(runs: dict, keys, weight: float = 0.6) -> np.ndarray:
    """Curves of ``keys`` for every run, one panel per key stacked vertically, a legend on top.

    Args:
        runs: ``{run name: {key: (iters, values)}}`` (:func:`~dort_plugin.vis.train_log.read_train_log`).
        keys: the keys to plot, one panel each.
        weight: smoothing weight of :func:`smooth`.

    Returns:
        (H, 960, 3) uint8 BGR picture.
    """
    if not keys:
        raise ValueError("draw_curves: no keys to plot")
    panels = [_legend(PANEL_SIZE[0], runs, weight)] + [_panel(k, runs, weight) for k in keys]
    return np.concatenate(panels, axis=0)


def run_names(paths) -> list:
    """Legend names of work dirs (or their log.jsonl files): the dir names, with parents added
    until they differ."""
    dirs = [Path(p).resolve() for p in paths]
    dirs = [p.parent if p.name == "log.jsonl" else p for p in dirs]
    for depth in range(1, max(len(p.parts) for p in dirs) + 1):
        names = ["/".join(p.parts[-depth:]) for p in dirs]
        if len(set(names)) == len(names):
            return names
    return [str(p) for p in paths]


def plot_training_logs(work_dirs, out, keys=None, labels=None, weight: float = 0.6) -> list:
    """Reads the runs' ``log.jsonl``, draws their curves into the PNG ``out``; returns the keys.

    Args:
        work_dirs: work dirs (or log.jsonl files), one run each.
        out: output PNG path.
        keys: keys to plot (default: ``loss`` and the ``loss_*`` keys logged).
        labels: legend names of the runs (default: :func:`run_names`).
        weight: smoothing weight of :func:`smooth`.

    Raises:
        FileNotFoundError: a work dir has no log.
        ValueError: a log line is not a JSON object, a key is logged by none of the runs, or the
            labels do not match the runs (the messages name the files and keys).
    """
    if labels is not None and len(labels) != len(work_dirs):
        raise ValueError(f"{len(labels)} labels for {len(work_dirs)} work dirs")
    curves = [read_train_log(w) for w in work_dirs]
    logged = sorted({k for c in curves for k in c})
    keys = list(keys) if keys else (default_keys(curves) or ["loss"])
    missing = [k for k in keys if k not in logged]
    if missing and logged:  # an empty log (a run shorter than the log interval) draws empty panels
        raise ValueError(f"{', '.join(missing)} logged by none of {', '.join(map(str, work_dirs))} "
                         f"(logged: {', '.join(logged)})")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), draw_curves(dict(zip(labels or run_names(work_dirs), curves)), keys, weight)):
        raise ValueError(f"could not write {out}")
    return keys
