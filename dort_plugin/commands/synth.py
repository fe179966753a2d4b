"""``dort synth``: generate the synthetic multi-camera dataset in nuScenes v1.0 layout."""


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "synth", help="generate a synthetic nuScenes-layout dataset",
        description="Generate a synthetic multi-camera driving dataset in the nuScenes v1.0 layout "
                    "(tables, 6 camera images and LIDAR_TOP sweeps per keyframe, map masks).")
    parser.add_argument("--out", required=True, help="dataset root to write")
    parser.add_argument("--scenes", type=int, default=10, help="number of scenes (~20%% val; default 10)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--samples-per-scene", type=int, default=20, help="keyframes per scene, 2 Hz (default 20)")
    parser.add_argument("--width", type=int, default=400, help="image width (default 400)")
    parser.add_argument("--height", type=int, default=224, help="image height (default 224)")
    parser.add_argument("--version", default="v1.0-trainval", choices=["v1.0-trainval", "v1.0-mini"],
                        help="nuScenes version whose scene names and splits are used")
    parser.add_argument("--val-fraction", type=float, default=0.2, help="share of val scenes (default 0.2)")
    parser.add_argument("--sweeps", action="store_true", help="also write non-keyframe sweeps (slow)")
    parser.add_argument("--sync-cameras", action="store_true",
                        help="fire all cameras at the lidar timestamp (default: nuScenes-like offsets)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args) -> int:
    from dort_plugin.datasets.synthetic import generate_synthetic_dataset

    root = generate_synthetic_dataset(
        args.out, num_scenes=args.scenes, samples_per_scene=args.samples_per_scene, seed=args.seed,
        image_size=(args.width, args.height), version=args.version, sweeps=args.sweeps,
        progress=not args.quiet, val_fraction=args.val_fraction, sync_cameras=args.sync_cameras)
    print(f"wrote {args.scenes} scenes x {args.samples_per_scene} samples ({args.version}) to {root}")
    return 0
