"""``dort plot-log WORK_DIR [WORK_DIR ...]``: training curves from the runner's ``log.jsonl``."""
from __future__ import annotations


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "plot-log", help="plot training curves (loss, loss_*, lr ...) of one or more work dirs",
        description="Plot the training curves logged in WORK_DIR/log.jsonl, several runs overlaid, one panel "
                    "per key, raw values and a smoothed curve, x in iterations (like mmdet's "
                    "analyze_logs.py plot_curve). A log holding several runs (a work dir trained again) "
                    "shows its last one.")
    p.add_argument("work_dirs", nargs="+", metavar="WORK_DIR", help="work dirs (or log.jsonl files) of the runs")
    p.add_argument("--keys", nargs="+", default=None,
                   help="keys to plot, e.g. loss loss_depth lr grad_norm (default: loss and every loss_* key logged)")
    p.add_argument("--labels", nargs="+", default=None, help="legend names of the runs (default: the work dir names)")
    p.add_argument("--smooth", type=float, default=0.6,
                   help="exponential moving average weight in [0, 1) (default: %(default)s; 0: none)")
    p.add_argument("--out", required=True, help="output PNG")
    p.set_defaults(func=run)


def run(args) -> int:
    from dort_plugin.vis.curves import plot_training_logs

    try:
        keys = plot_training_logs(args.work_dirs, args.out, args.keys, args.labels, args.smooth)
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(f"dort plot-log: {e}") from None
    print(f"{args.out}: {', '.join(keys)} of {len(args.work_dirs)} run(s)")
    return 0
