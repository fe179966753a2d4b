"""``dort track``: 3D multi-object tracking of an existing detection result file.

The dataset gives the sample order (each scene's keyframes in time order), the timestamps and the
ego poses; each sample's detections are moved into its reference frame and tracked exactly as
``TrackerHook`` tracks in-memory predictions during ``dort test``, and the nuScenes tracking
result JSON is written.
"""
from __future__ import annotations


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "track", help="track the boxes of a detection result file",
        description="Track a nuScenes detection result JSON with the project's 3D tracker and "
                    "write the nuScenes tracking result JSON.")
    parser.add_argument("--root", required=True, help="dataset root (holds <version>/*.json)")
    parser.add_argument("--results", required=True, help="the detection submission JSON")
    parser.add_argument("--out", required=True, help="where to write the tracking JSON")
    parser.add_argument("--version", default="v1.0-trainval",
                        help="version directory (default: v1.0-trainval)")
    parser.add_argument("--split",
                        help="split of the results (default: val, mini_val for v1.0-mini)")
    parser.add_argument("--config", help="config file whose 'tracker' dict sets the Tracker "
                                         "(default: the Tracker defaults)")
    parser.set_defaults(func=run)


def run(args) -> int:
    from dort_plugin.datasets.splits import default_split
    from dort_plugin.evaluation.gt import load_split_infos
    from dort_plugin.evaluation.submission import load_submission, write_submission
    from dort_plugin.tracking.offline import track_results
    tracker_cfg = None
    if args.config:
        from registry import Config
        tracker_cfg = dict(Config.fromfile(args.config).get("tracker", {}))
    infos = load_split_infos(args.root, args.version, args.split or default_split(args.version))
    table, _ = load_submission(args.results, [info["token"] for info in infos])
    submission = track_results(infos, table, tracker_cfg)
    write_submission(args.out, submission)
    num_boxes = sum(len(v) for v in submission["results"].values())
    num_tracks = len({r["tracking_id"] for v in submission["results"].values() for r in v})
    print(f"tracked {num_boxes} boxes of {len(infos)} samples in {num_tracks} tracks; "
          f"wrote {args.out}")
    return 0
