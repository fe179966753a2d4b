"""``dort demo``: from nothing to detections, tracks, metrics and pictures in one command."""
from __future__ import annotations


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "demo", help="synthetic data -> proposal detector -> DORT -> metrics, tracks, pictures",
        description="Generates the synthetic dataset if absent, trains the BEVDepth-style proposal "
                    "detector and DORT (static and predicted object motion) for a CPU budget, evaluates "
                    "and tracks, prints one table and writes pictures.")
    p.add_argument("--root", default="data/synthetic", help="dataset root (generated when absent)")
    p.add_argument("--work-dir", default="work_dirs/demo", help="checkpoints, results and pictures")
    p.add_argument("--budget-minutes", type=float, default=10.0,
                   help="training budget in minutes: 1/2 for the detector, 1/2 for caching its outputs once "
                        "and training the two DORT variants (default 10: the whole demo takes about "
                        "13 minutes on 2 cores)")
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
    run_demo(args.root, args.work_dir, args.budget_minutes, args.scenes, args.seed, not args.no_progress)
    return 0
