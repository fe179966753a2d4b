"""``dort test CONFIG CKPT``: batched inference, the official submission JSON and the metric table."""
from __future__ import annotations

from dort_plugin.utils.io import atomic_write_json


def add_parser(subparsers) -> None:
    from dort_plugin.engine.launch import add_config_arguments
    p = subparsers.add_parser("test", help="run a trained detector on the test split and evaluate it",
                              description="Inference over the config's test_dataloader, the nuScenes "
                                          "submission JSON, and the nuScenes metrics.")
    add_config_arguments(p)
    p.add_argument("checkpoint", help="checkpoint (.pth) to evaluate")
    p.add_argument("--out", help="write the detection submission JSON here")
    p.add_argument("--track", action="store_true",
                   help="track the detections (TrackerHook) and report the tracking metrics too")
    p.add_argument("--track-out", help="write the tracking submission JSON here (with --track)")
    p.add_argument("--metrics-out", help="write the metrics (devkit summary schema) as JSON here")
    p.set_defaults(func=run)


def run(args) -> int:
    from dort_plugin.apis.inference import evaluate_checkpoint
    from dort_plugin.engine.launch import load_config
    from dort_plugin.evaluation.detection import format_detection_summary
    from dort_plugin.evaluation.tracking import format_tracking_summary

    cfg = load_config(args)
    summaries = evaluate_checkpoint(cfg, args.checkpoint, args.out, args.track, args.track_out,
                                    args.device, not args.no_progress, args.seed)["summaries"]
    print(format_detection_summary(summaries["detection"]))
    if "tracking" in summaries:
        print(format_tracking_summary(summaries["tracking"]))
    if args.metrics_out:
        atomic_write_json(args.metrics_out, summaries, indent=2)
        print(f"wrote {args.metrics_out}")
    if args.out:
        print(f"wrote {args.out}")
    return 0
