"""``dort analyze depth-bias``: the paper's Sec. 3.1 / Fig. 3 on any nuScenes-layout dataset."""
from __future__ import annotations

from pathlib import Path

from dort_plugin.utils.io import atomic_write_json


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("analyze", help="analyses of a dataset (depth bias of the static assumption)")
    sub = p.add_subparsers(dest="analysis", metavar="ANALYSIS", required=True)
    d = sub.add_parser("depth-bias", help="depth error of static-assumption triangulation vs object speed",
                       description="For every annotated object seen again k keyframes earlier, the depth "
                                   "error of triangulating it as if it were static (paper Fig. 3).")
    d.add_argument("--root", required=True, help="nuScenes-layout dataset root")
    d.add_argument("--version", default="v1.0-trainval")
    d.add_argument("--split", default="all", help="split to analyse (default: all samples)")
    d.add_argument("--gaps", type=int, nargs="+", default=[1, 2, 4], help="frame gaps (2 Hz keyframes)")
    d.add_argument("--moving-speed", type=float, default=0.5, help="speed (m/s) above which an object moves")
    d.add_argument("--out", default="outputs/depth_bias", help="output folder (PNG plot and JSON)")
    d.set_defaults(func=run_depth_bias)


def depth_bias_report(infos, out_dir, gaps=(1, 2, 4), moving_speed=0.5) -> dict:
    """Computes the statistics, writes ``depth_bias.json`` and ``depth_bias.png``; returns the summary."""
    import cv2

    from dort_plugin.analysis.depth_bias import collect_depth_bias, summarize_depth_bias
    from dort_plugin.vis.line_plot import line_plot

    summary = summarize_depth_bias(collect_depth_bias(infos, gaps, moving_speed))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    series = {}
    for gap, g in summary["gaps"].items():
        mids = [(b["lo"] + b["hi"]) / 2 for b in g["bins"]]
        # The median: near-parallel rays (objects moving along the viewing ray) give huge outliers.
        series[f"gap {gap} ({g['dt']:.1f} s)"] = (mids, [b["median_abs_error"] for b in g["bins"]])
    title = (f"Static-assumption depth error (moving share {summary['moving_share']:.0%} "
             f"at > {moving_speed:g} m/s)")
    img = line_plot(series, title, "object speed (m/s)", "median |depth error| (m)")
    cv2.imwrite(str(out_dir / "depth_bias.png"), img)
    atomic_write_json(out_dir / "depth_bias.json", summary, indent=2)
    return summary


def run_depth_bias(args) -> int:
    from dort_plugin.datasets.nuscenes_dataset import NuScenesDataset

    dataset = NuScenesDataset(args.root, args.version, args.split)
    summary = depth_bias_report(dataset.infos, args.out, args.gaps, args.moving_speed)
    print(f"{summary['num_objects']} objects, {summary['moving_share']:.1%} moving (> {args.moving_speed:g} m/s)")
    print("median |depth error| of static-assumption triangulation:")
    header = "speed (m/s)".ljust(14) + "".join(f"gap {g} ({v['dt']:.1f}s)".rjust(16) for g, v in summary["gaps"].items())
    print(header)
    edges = summary["speed_edges"]
    for k in range(len(edges) - 1):
        row = f"{edges[k]:g}-{edges[k + 1]:g}".ljust(14)
        for g in summary["gaps"].values():
            b = g["bins"][k]
            row += (f"{b['median_abs_error']:.2f} m (n={b['count']})" if b["count"] else "-").rjust(16)
        print(row)
    print(f"wrote {Path(args.out) / 'depth_bias.png'} and {Path(args.out) / 'depth_bias.json'}")
    return 0
