"""Detection and tracking evaluation: the nuScenes devkit vs ours on the same boxes.

Generates ground-truth tracks and noisy predictions in memory (no dataset on disk), feeds the
devkit's own ``accumulate``/``calc_ap``/``calc_tp`` and ``TrackingEvaluation`` with its
``EvalBoxes``/``TrackingBox`` objects, runs ours on the same boxes, checks the numbers agree and
prints the time ratios. Box building for the devkit is not timed; ours is timed end to end from
the tables. Times are CPU seconds of this process (the machine may be shared). The default scale is the
issue's: about 1500 samples, 50k ground-truth boxes and
200k predictions (the devkit needs tens of seconds for detection and many minutes for tracking).

    OMP_NUM_THREADS=1 python benchmarks/bench_eval.py [--scenes 38] [--skip-devkit-tracking]

``--smoke`` runs the same comparison on 2 scenes of 8 samples with 10 objects, so the test suite
keeps the benchmark running; its timings mean nothing.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dort_plugin.datasets.classes import CLASSES  # noqa: E402
from dort_plugin.evaluation.detection import DETECTION_CONFIG, evaluate_detection  # noqa: E402
from dort_plugin.evaluation.table import filter_boxes  # noqa: E402
from dort_plugin.evaluation.tracking import TRACKING_CONFIG, evaluate_tracking  # noqa: E402
from tests.evaluation.devkit_oracle import devkit_detection, devkit_tracking, random_scenes  # noqa: E402


def _max_diff(ours, ref) -> float:
    if isinstance(ref, dict):
        return max([_max_diff(ours[k], v) for k, v in ref.items() if k not in ("eval_time", "cfg")] or [0.0])
    if np.isnan(ref) and np.isnan(ours):
        return 0.0
    return abs(ours - ref)


def _timed(fn, *args):
    """Result and CPU seconds of ``fn(*args)`` (process time: robust to a busy shared machine)."""
    start = time.process_time()
    out = fn(*args)
    return out, time.process_time() - start


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=int, default=38, help="scenes of 40 samples (38: ~1500 samples)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--skip-devkit-tracking", action="store_true", help="time only our tracking")
    parser.add_argument("--smoke", action="store_true", help="tiny scenes, to check that it runs")
    args = parser.parse_args(argv)
    scenes, frames, objects = (2, 8, 10) if args.smoke else (args.scenes, 40, 70)

    gt, pred, scene, stamp, ego = random_scenes(args.seed, n_scenes=scenes, frames=frames, objects=objects,
                                                fp_rate=1.6, miss_rate=0.2, noise=0.6, spread=60.0,
                                                tracking=True)
    print(f"{len(gt.tokens)} samples, {len(gt)} ground-truth boxes, {len(pred)} predictions")

    det_gt = filter_boxes(gt, ego, DETECTION_CONFIG["class_range"], CLASSES)
    det_pred = filter_boxes(pred, ego, DETECTION_CONFIG["class_range"], CLASSES)
    ours, t_ours = _timed(evaluate_detection, det_gt, det_pred)
    ref, t_ref = _timed(devkit_detection, det_gt, det_pred)
    print(f"detection: devkit {t_ref:.2f} s, ours {t_ours:.3f} s, ratio {t_ref / t_ours:.1f}x "
          f"(target 20x); NDS {ours['nd_score']:.6f}, max |diff| {_max_diff(ours, ref):.1e}")

    trk_gt = filter_boxes(gt, ego, TRACKING_CONFIG["class_range"], CLASSES)
    trk_pred = filter_boxes(pred, ego, TRACKING_CONFIG["class_range"], CLASSES)
    ours, t_ours = _timed(evaluate_tracking, trk_gt, trk_pred, scene, stamp)
    if args.skip_devkit_tracking:
        print(f"tracking: ours {t_ours:.2f} s; AMOTA {ours['amota']:.6f}")
        return 0
    ref, t_ref = _timed(devkit_tracking, trk_gt, trk_pred, scene, stamp)
    print(f"tracking: devkit {t_ref:.1f} s, ours {t_ours:.2f} s, ratio {t_ref / t_ours:.1f}x "
          f"(target 50x); AMOTA {ours['amota']:.6f}, max |diff| {_max_diff(ours, ref):.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
