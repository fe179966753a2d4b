"""The depth-bias report of the paper's Sec. 3.1 / Fig. 3: statistics, their plot and JSON."""
from __future__ import annotations

from pathlib import Path

import cv2

from dort_plugin.analysis.depth_bias import collect_depth_bias, summarize_depth_bias
from dort_plugin.utils.io import atomic_write_json
from dort_plugin.vis.line_plot import line_plot


def depth_bias_report(infos, out_dir, gaps=(1, 2, 4), moving_speed=0.5) -> dict:
    """Computes the statistics, writes ``depth_bias.json`` and ``depth_bias.png``; returns the summary.

    Args:
        infos: sample infos (docs/internals.md).
        out_dir: output folder (created).
        gaps: key-frame gaps to triangulate over (2 Hz key frames).
        moving_speed: speed (m/s) above which an object counts as moving.
    """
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
