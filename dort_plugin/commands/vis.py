"""``dort vis``: one sample's six cameras with projected boxes beside a BEV plot, or a scene's tracks.

``--scene`` draws the sample's scene from its first key frame up to the sample, in the sample's
reference frame, instead: ground-truth instances (or, with tracking ``--results``, the tracks over
the ground truth, with their ID switches) as coloured tracks with fading trails and velocity arrows.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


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


def run(args) -> int:
    from dort_plugin.apis.visualize import integer_ids, load_predictions, read_results, render_sample, render_scene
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
        track_ids = None if names is None else integer_ids(names, {})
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
