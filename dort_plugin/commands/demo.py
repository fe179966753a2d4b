"""``dort demo``: from nothing to detections, tracks, metrics and pictures in one command."""
from __future__ import annotations

import sys

from dort_plugin.demo import DETECTOR_ITERS, DORT_ITERS


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "demo", help="synthetic data -> proposal detector -> DORT -> metrics, tracks, pictures",
        description="Generates the synthetic dataset if absent, trains the BEVDepth-style proposal "
                    "detector and DORT (static and predicted object motion) for a CPU budget, evaluates "
                    "and tracks, prints one table and writes pictures.")
    p.add_argument("--root", default="data/synthetic", help="dataset root (generated when absent)")
    p.add_argument("--work-dir", default="work_dirs/demo", help="checkpoints, results and pictures")
    p.add_argument("--detector-iters", type=int, default=None, metavar="N",
                   help=f"training iterations of the proposal detector (default {DETECTOR_ITERS}; the default schedule "
                        "gives the same table on every run for a seed, in about 12 minutes on 2 cores)")
    p.add_argument("--dort-iters", type=int, default=None, metavar="N",
                   help=f"training iterations of each DORT variant (default {DORT_ITERS})")
    p.add_argument("--budget-minutes", type=float, default=None,
                   help="train for a wall-clock budget instead of iteration counts: 1/2 for the detector, "
                        "1/2 for caching its outputs once and training the two DORT variants (the table "
                        "then depends on the machine's load)")
    p.add_argument("--scenes", type=int, default=10, help="scenes of a generated dataset")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--checkpoint", help="evaluate this trained checkpoint on --root instead of generating "
                                        "data and training (e.g. a real nuScenes copy)")
    p.add_argument("--config", help="config of --checkpoint (default: configs/dort/dort_bevdepth_r50_nuscenes_1f.py)")
    p.add_argument("--version", default="v1.0-trainval", help="dataset version with --checkpoint")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    p.set_defaults(func=run)


def run(args) -> int:
    from dort_plugin.demo import REPO, evaluate_existing, run_demo
    if args.checkpoint:
        config = args.config or REPO / "configs" / "dort" / "dort_bevdepth_r50_nuscenes_1f.py"
        evaluate_existing(config, args.checkpoint, args.root, args.version, args.work_dir, not args.no_progress)
        return 0
    if args.budget_minutes is not None and (args.detector_iters or args.dort_iters):
        print("dort demo: error: --budget-minutes replaces --detector-iters/--dort-iters; give one or the other",
              file=sys.stderr)
        return 2
    for name in ("detector_iters", "dort_iters", "budget_minutes"):
        value = getattr(args, name)
        if value is not None and value <= 0:
            print(f"dort demo: error: --{name.replace('_', '-')} must be > 0, got {value}", file=sys.stderr)
            return 2
    run_demo(args.root, args.work_dir, args.detector_iters or DETECTOR_ITERS, args.dort_iters or DORT_ITERS,
             args.budget_minutes, args.scenes, args.seed, not args.no_progress)
    return 0
