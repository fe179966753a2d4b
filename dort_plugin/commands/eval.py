"""``dort eval``: nuScenes detection or tracking metrics of a result JSON file.

Prints the nuScenes-style summary and writes the metrics in the schema of the devkit's
``metrics_summary.json`` (detection or tracking), so the two compare key by key. The split is the
dataset's own (``<root>/<version>/splits.json`` when it defines it, else the official scene lists);
``--official`` runs the nuScenes devkit itself instead (when installed).
"""
from __future__ import annotations

import tempfile

from dort_plugin.evaluation.detection import format_detection_summary
from dort_plugin.evaluation.submission import load_submission
from dort_plugin.evaluation.tracking import format_tracking_summary
from dort_plugin.utils.io import atomic_write_json


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "eval", help="nuScenes detection / tracking metrics of a result file",
        description="Evaluate a nuScenes result JSON (detection, or tracking with --tracking) "
                    "against a dataset's annotations, as the official devkit does.")
    parser.add_argument("--root", required=True, help="dataset root (holds <version>/*.json)")
    parser.add_argument("--results", required=True, help="the submission JSON")
    parser.add_argument("--tracking", action="store_true", help="tracking results (default: detection)")
    parser.add_argument("--out", help="write the metrics summary JSON here")
    parser.add_argument("--split", help="split to evaluate (default: val, mini_val for v1.0-mini)")
    parser.add_argument("--version", default="v1.0-trainval", help="version directory (default: v1.0-trainval)")
    parser.add_argument("--interpolation", choices=("devkit", "linear"), default="devkit",
                        help="tracking: the devkit's track interpolation (inverted weights, devkit "
                             "issue #1141; the default, for parity) or the corrected linear one")
    parser.add_argument("--official", action="store_true", help="run the nuScenes devkit itself")
    parser.set_defaults(func=run)


def _official(args, split) -> dict:
    """The devkit's own evaluation; returns its metrics summary."""
    try:
        from nuscenes.eval.common.config import config_factory
    except ImportError as err:
        raise SystemExit(f"error: --official needs the nuScenes devkit ({err})") from err
    with tempfile.TemporaryDirectory() as out_dir:
        if args.tracking:
            from nuscenes.eval.tracking.evaluate import TrackingEval
            cfg = config_factory("tracking_nips_2019")
            ev = TrackingEval(cfg, args.results, split, out_dir, args.version, str(args.root), verbose=True)
            return ev.main(render_curves=False)
        from nuscenes import NuScenes
        from nuscenes.eval.detection.evaluate import DetectionEval
        nusc = NuScenes(version=args.version, dataroot=str(args.root), verbose=False)
        ev = DetectionEval(nusc, config_factory("detection_cvpr_2019"), args.results, split, out_dir, verbose=False)
        return ev.main(plot_examples=0, render_curves=False)


def run(args) -> int:
    from dort_plugin.datasets.splits import default_split
    from dort_plugin.evaluation.gt import bike_racks_from_tables, load_split_infos
    from dort_plugin.evaluation.metric import evaluate_detection_table, evaluate_tracking_table
    split = args.split or default_split(args.version)
    if args.official:
        summary = _official(args, split)
    else:
        infos = load_split_infos(args.root, args.version, split)
        tokens = [info["token"] for info in infos]
        pred, meta = load_submission(args.results, tokens, tracking=args.tracking)
        racks = bike_racks_from_tables(args.root, args.version, tokens)
        if args.tracking:
            summary = evaluate_tracking_table(pred, infos, meta, args.interpolation, racks)
            print(format_tracking_summary(summary))
        else:
            summary = evaluate_detection_table(pred, infos, meta, racks)
            print(format_detection_summary(summary))
        print(f"Eval time: {summary['eval_time']:.1f}s")
    if args.out:
        atomic_write_json(args.out, summary, indent=2)
        print(f"wrote {args.out}")
    return 0
