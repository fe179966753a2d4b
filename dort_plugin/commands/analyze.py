"""``dort analyze depth-bias``: the paper's Sec. 3.1 / Fig. 3 on any nuScenes-layout dataset."""
from __future__ import annotations

from pathlib import Path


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


def run_depth_bias(args) -> int:
    from dort_plugin.apis.depth_bias import depth_bias_report
    from dort_plugin.datasets.nuscenes_dataset import NuScenesDataset

    dataset = NuScenesDataset(args.root, args.version, args.split)
    summary = depth_bias_report(dataset.infos, args.out, args.gaps, args.moving_speed)
    print(f"{summary['num_objects']} objects, {summary['moving_share']:.1%} moving (> {args.moving_speed:g} m/s)")
    print("median |depth error| of static-assumption triangulation:")
    header = "speed (m/s)".ljust(14) + "".join(f"gap {g} ({v['dt']:.1f}s)".rjust(16)
                                               for g, v in summary["gaps"].items())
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
