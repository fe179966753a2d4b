"""``dort create-infos``: read a nuScenes version's tables once and write the JSON info cache."""
from __future__ import annotations


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "create-infos", help="write the JSON info cache of a nuScenes version",
        description="Read the nuScenes tables of a version and write the info cache that "
                    "NuScenesDataset loads (every key-frame sample of the version).")
    parser.add_argument("--root", required=True, help="dataset root (holds <version>/*.json and samples/)")
    parser.add_argument("--version", required=True, help="version directory, e.g. v1.0-trainval")
    parser.add_argument("--out", help="output JSON (default: <root>/dort_infos_<version>.json)")
    parser.add_argument("--skip-missing", action="store_true",
                        help="skip and count samples with a missing file, record or field instead of failing")
    parser.set_defaults(func=run)


def run(args) -> int:
    from dort_plugin.datasets.info_cache import create_infos

    out, infos, skipped = create_infos(args.root, args.version, args.out, args.skip_missing)
    print(f"wrote {len(infos)} sample infos to {out}")
    if skipped:
        print(f"skipped {len(skipped)} samples with missing input, e.g. {skipped[0]['reason']}")
    return 0
