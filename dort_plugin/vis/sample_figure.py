"""One sample as a picture that reads on its own: six cameras, a BEV panel with metre axes, a legend."""
from __future__ import annotations

import numpy as np

from dort_plugin.datasets.classes import CLASSES
from dort_plugin.vis.bev import AXIS_MARGINS, draw_bev
from dort_plugin.vis.camera_tiles import draw_camera_tiles
from dort_plugin.vis.colors import (
    CLASS_COLORS,
    EGO_COLOR,
    GT_COLOR,
    PANEL_COLOR,
    PRED_COLOR,
    PROPOSAL_COLOR,
    TEXT_COLOR,
    track_color,
)
from dort_plugin.vis.legend import LegendEntry, with_legend


def sample_legend(gt: bool, proposals: bool, preds: bool, pred_label: str, track_ids=None, labels=None) -> list:
    """The legend entries of :func:`draw_sample_figure` for what it draws."""
    entries = [LegendEntry("ground truth", GT_COLOR)] if gt else []
    if proposals:
        entries.append(LegendEntry("proposals (detector)", PROPOSAL_COLOR))
    if preds:
        entries.append(LegendEntry(pred_label, PRED_COLOR))
        if track_ids is not None:
            entries.append(LegendEntry("BEV: one colour per track", tuple(track_color(k) for k in range(4)),
                                       "palette"))
        elif labels is not None:
            entries += [LegendEntry(f"BEV: {CLASSES[c]}", CLASS_COLORS[c]) for c in np.unique(labels)]
    entries += [LegendEntry("velocity (1 s ahead)", TEXT_COLOR, "arrow"),
                LegendEntry("ego", EGO_COLOR, "triangle")]
    return entries


def draw_sample_figure(images, cams, gt_boxes=None, pred_boxes=None, proposal_boxes=None, track_ids=None,
                       labels=None, names=None, bev_range: float = 50.0, score_thr: float | None = None,
                       pred_label: str = "predictions") -> np.ndarray:
    """Camera tiles with projected boxes, a square BEV panel of the same height, and a legend strip.

    Args:
        images, cams, names: as :func:`~dort_plugin.vis.camera_tiles.draw_camera_tiles`.
        gt_boxes: (M, 9) reference-frame ground truth (green).
        pred_boxes: (K, 9) predictions (orange; in the BEV, by track or by class when given).
        proposal_boxes: (P, 9) the proposal detector's boxes (violet).
        track_ids: (K,) integer track ids of ``pred_boxes`` (BEV colours).
        labels: (K,) class indices of ``pred_boxes`` (BEV colours when there are no track ids).
        bev_range: half-size of the BEV square, metres.
        score_thr: the score threshold the predictions passed, stated in the legend's corner.
        pred_label: legend text of the predictions (e.g. ``'DORT'``).

    Returns:
        (2 H + legend, 3 W + 2 H, 3) uint8 BGR picture.
    """
    tiles = draw_camera_tiles(images, cams, gt_boxes=gt_boxes, pred_boxes=pred_boxes, names=names,
                              proposal_boxes=proposal_boxes)
    side = tiles.shape[0]
    m = AXIS_MARGINS
    map_side = side - max(m["top"] + m["bottom"], m["left"] + m["right"])
    bev = draw_bev(pred_boxes, labels=labels, track_ids=track_ids, gt_boxes=gt_boxes, proposal_boxes=proposal_boxes,
                   extent=(-bev_range, bev_range, -bev_range, bev_range), px_per_m=map_side / (2 * bev_range),
                   axes=True)
    panel = np.full((side, side, 3), PANEL_COLOR, np.uint8)
    h, w = min(side, bev.shape[0]), min(side, bev.shape[1])
    panel[:h, :w] = bev[:h, :w]
    picture = np.concatenate([tiles, panel], axis=1)
    entries = sample_legend(gt_boxes is not None, proposal_boxes is not None, pred_boxes is not None, pred_label,
                            track_ids, labels)
    note = f"score >= {score_thr:.2f}" if score_thr is not None and pred_boxes is not None else ""
    return with_legend(picture, entries, note)
