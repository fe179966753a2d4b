"""Pictures of samples, scenes and result files (``dort vis``, the demo).

:func:`render_sample` draws one sample's six cameras with projected boxes beside a BEV plot;
:func:`render_scene` a scene's ground-truth instances or tracks in the BEV, with fading trails.
:func:`read_results` and :func:`load_predictions` bring a submission JSON's boxes into a sample's
reference frame for them.
"""
from __future__ import annotations

import numpy as np

from dort_plugin.datasets.classes import CAMERAS
from dort_plugin.datasets.transforms import LoadMultiViewImages
from dort_plugin.evaluation.submission import read_submission, submission_to_table, table_to_reference_boxes
from dort_plugin.structures.boxes import transform_boxes
from dort_plugin.structures.transforms import invert_transform
from dort_plugin.vis.sample_figure import draw_sample_figure
from dort_plugin.vis.tracks_bev import SceneFrame, draw_tracks_bev


def read_results(path: str) -> tuple:
    """A results JSON's ``{sample_token: records}`` and whether it holds tracking results."""
    results = read_submission(path)["results"]
    tracking = any("tracking_name" in rec for records in results.values() for rec in records[:1])
    return results, tracking


def load_predictions(results: dict, tracking: bool, info: dict, score_thr: float, source: str = "results") -> tuple:
    """Predicted boxes (K, 9) of one sample in its reference frame, and tracking ids (K,) or ``None``.

    Args:
        results, tracking: as :func:`read_results` returns them (records validated by
            :mod:`dort_plugin.evaluation.submission`).
        info: the sample's info (its ``ego2global`` brings the boxes to its reference frame).
        score_thr: keep boxes scoring at least this.
        source: file name for error messages.
    """
    token = info["token"]
    table = submission_to_table({token: results.get(token, [])}, [token], tracking=tracking, source=source)
    keep = np.flatnonzero(table.score >= score_thr)
    boxes = table_to_reference_boxes(table, keep, np.asarray(info["ego2global"], dtype=np.float64))
    return boxes, (np.asarray(table.track_names, dtype=object)[table.track[keep]] if tracking else None)


def render_sample(root, info: dict, pred_boxes=None, track_ids=None, bev_range: float = 50.0,
                  score_thr: float | None = None, proposal_boxes=None, pred_label: str = "predictions") -> np.ndarray:
    """Camera tiles with GT (and predictions), a BEV panel of the same height, and a legend.

    Args:
        root: dataset root (the info's paths are relative to it).
        info: sample info (docs/internals.md).
        pred_boxes: (K, 9) reference-frame predictions, optional.
        track_ids: (K,) track ids of tracking results (BEV colours), optional.
        bev_range: half-size of the BEV square, metres.
        score_thr: the threshold the predictions passed (stated on the picture).
        proposal_boxes: (P, 9) proposals of the detector DORT refined, optional.
        pred_label: legend text of the predictions.
    """
    images = LoadMultiViewImages(data_root=str(root))({"frames": [info], "frame_valid": [True]})["img"][0]
    cams = [info["cams"][cam] for cam in CAMERAS]
    gt = np.asarray(info["ann"]["boxes"], dtype=np.float64).reshape(-1, 9)
    return draw_sample_figure(images, cams, gt_boxes=gt, pred_boxes=pred_boxes, proposal_boxes=proposal_boxes,
                              track_ids=track_ids, names=CAMERAS, bev_range=bev_range, score_thr=score_thr,
                              pred_label=pred_label)


def integer_ids(names, index: dict) -> np.ndarray:
    """Stable integer ids (for colours) of string ids, numbered in order of first appearance."""
    return np.array([index.setdefault(n, len(index)) for n in names], dtype=np.int64)


def render_scene(infos: list, anchor: dict, results: dict | None = None, score_thr: float = 0.3,
                 source: str = "results") -> np.ndarray:
    """BEV of ``anchor``'s scene from its first key frame up to ``anchor`` ("now"), in ``anchor``'s
    reference frame.

    Args:
        infos: sample infos (those of ``anchor``'s scene are drawn, in time order).
        anchor: the info whose reference frame the picture shows, and its last frame.
        results: tracking results (:func:`read_results`); without them the ground-truth
            instances are the tracks, with them the predicted tracks are, over the GT in grey,
            with their ID switches marked.
        score_thr: keep predicted boxes scoring at least this.
        source: results file name for error messages.
    """
    scene = sorted((i for i in infos if i["scene_token"] == anchor["scene_token"]
                    and i["timestamp"] <= anchor["timestamp"]), key=lambda i: i["timestamp"])
    global2anchor = invert_transform(anchor["ego2global"])
    frames, instance_index, track_index = [], {}, {}
    for info in scene:
        to_anchor = global2anchor @ np.asarray(info["ego2global"], dtype=np.float64)
        ego_pose = (to_anchor[0, 3], to_anchor[1, 3], np.arctan2(to_anchor[1, 0], to_anchor[0, 0]))
        gt = transform_boxes(np.asarray(info["ann"]["boxes"], dtype=np.float64).reshape(-1, 9), to_anchor)
        gt_ids = integer_ids(info["ann"]["instance_tokens"], instance_index)
        if results:
            boxes, names = load_predictions(results, True, info, score_thr, source)
            frames.append(SceneFrame(transform_boxes(boxes, to_anchor), integer_ids(names, track_index), gt, gt_ids,
                                     ego_pose))
        else:
            frames.append(SceneFrame(gt, gt_ids, ego_pose=ego_pose))
    if results:
        return draw_tracks_bev(frames, score_thr=score_thr)
    return draw_tracks_bev(frames, track_label="ground-truth instance (one colour each)")
