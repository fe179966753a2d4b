"""``dort vis``: one sample's six cameras with projected boxes beside a BEV plot, or a scene's tracks.

``--scene`` draws the sample's scene from its first key frame up to the sample, in the sample's
reference frame, instead: ground-truth instances (or, with tracking ``--results``, the tracks over
the ground truth, with their ID switches) as coloured tracks with fading trails and velocity arrows.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from dort_plugin.datasets.classes import CAMERAS


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "vis", help="draw a sample: six cameras with projected GT (green) and predicted (orange) boxes + BEV",
        description="Draw one sample of a nuScenes-layout dataset: the six camera images tiled with the "
                    "projected ground-truth boxes (green) and, given --results, the predictions (orange), "
                    "next to a bird's-eye view of the reference frame; or, with --scene, a bird's-eye view "
                    "of the whole scene's tracks.")
    p.add_argument("--root", required=True, help="dataset root")
    p.add_argument("--version", default="v1.0-trainval", help="version directory (default: %(default)s)")
    p.add_argument("--split", default="all", help="split the sample index refers to (default: %(default)s)")
    p.add_argument("--info-file", default=None, help="JSON info cache of `dort create-infos` (optional)")
    p.add_argument("--sample", default="0", help="index into the split, or a sample token (default: 0)")
    p.add_argument("--results", default=None, help="detection or tracking results JSON (nuScenes submission format)")
    p.add_argument("--score-thr", type=float, default=0.3, help="draw predictions above this score")
    p.add_argument("--scene", action="store_true",
                   help="BEV of the sample's scene up to the sample (GT instances or --results tracks)")
    p.add_argument("--out", required=True, help="output PNG")
    p.set_defaults(func=run)


def select_sample(infos: list, sample: str) -> dict:
    """The info of ``sample``: a sample token, or an index into ``infos``."""
    for info in infos:
        if info["token"] == sample:
            return info
    if sample.lstrip("-").isdigit() and -len(infos) <= int(sample) < len(infos):
        return infos[int(sample)]
    raise SystemExit(f"dort vis: --sample {sample!r} is neither a sample token nor an index below {len(infos)}")


def read_results(path: str) -> tuple:
    """A results JSON's ``{sample_token: records}`` and whether it holds tracking results."""
    from dort_plugin.evaluation.submission import read_submission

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
    from dort_plugin.evaluation.submission import submission_to_table, table_to_reference_boxes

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
    from dort_plugin.datasets.transforms import LoadMultiViewImages
    from dort_plugin.vis.sample_figure import draw_sample_figure

    images = LoadMultiViewImages(data_root=str(root))({"frames": [info], "frame_valid": [True]})["img"][0]
    cams = [info["cams"][cam] for cam in CAMERAS]
    gt = np.asarray(info["ann"]["boxes"], dtype=np.float64).reshape(-1, 9)
    return draw_sample_figure(images, cams, gt_boxes=gt, pred_boxes=pred_boxes, proposal_boxes=proposal_boxes,
                              track_ids=track_ids, names=CAMERAS, bev_range=bev_range, score_thr=score_thr,
                              pred_label=pred_label)


def _integer_ids(names, index: dict) -> np.ndarray:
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
    from dort_plugin.structures.boxes import transform_boxes
    from dort_plugin.structures.transforms import invert_transform
    from dort_plugin.vis.tracks_bev import SceneFrame, draw_tracks_bev

    scene = sorted((i for i in infos if i["scene_token"] == anchor["scene_token"]
                    and i["timestamp"] <= anchor["timestamp"]), key=lambda i: i["timestamp"])
    global2anchor = invert_transform(anchor["ego2global"])
    frames, instance_index, track_index = [], {}, {}
    for info in scene:
        to_anchor = global2anchor @ np.asarray(info["ego2global"], dtype=np.float64)
        ego_pose = (to_anchor[0, 3], to_anchor[1, 3], np.arctan2(to_anchor[1, 0], to_anchor[0, 0]))
        gt = transform_boxes(np.asarray(info["ann"]["boxes"], dtype=np.float64).reshape(-1, 9), to_anchor)
        gt_ids = _integer_ids(info["ann"]["instance_tokens"], instance_index)
        if results:
            boxes, names = load_predictions(results, True, info, score_thr, source)
            frames.append(SceneFrame(transform_boxes(boxes, to_anchor), _integer_ids(names, track_index), gt, gt_ids,
                                     ego_pose))
        else:
            frames.append(SceneFrame(gt, gt_ids, ego_pose=ego_pose))
    if results:
        return draw_tracks_bev(frames, score_thr=score_thr)
    return draw_tracks_bev(frames, track_label="ground-truth instance (one colour each)")


def run(args) -> int:
    from dort_plugin.datasets.nuscenes_dataset import NuScenesDataset

    dataset = NuScenesDataset(args.root, args.version, args.split, info_file=args.info_file)
    info = select_sample(dataset.infos, args.sample)
    results, tracking = read_results(args.results) if args.results else (None, False)
    if args.scene:
        if results is not None and not tracking:
            raise SystemExit(f"dort vis --scene: {args.results} holds detection results; tracks need tracking results")
        return _write(args.out, render_scene(dataset.infos, info, results, args.score_thr, args.results),
                      f"scene {info['scene_name']} in the frame of sample {info['token']}")
    pred_boxes = track_ids = None
    if results is not None:
        pred_boxes, names = load_predictions(results, tracking, info, args.score_thr, args.results)
        track_ids = None if names is None else _integer_ids(names, {})
    picture = render_sample(args.root, info, pred_boxes, track_ids,
                            score_thr=args.score_thr if results is not None else None)
    what = f"sample {info['token']} ({info['scene_name']}), {len(info['ann']['boxes'])} GT boxes"
    return _write(args.out, picture, what + (f", {len(pred_boxes)} predictions" if args.results else ""))


def _write(path: str, picture: np.ndarray, what: str) -> int:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), picture):
        raise SystemExit(f"dort vis: could not write {out}")
    print(f"{out}: {what}")
    return 0
