"""``dort create-infos``: read a nuScenes version's tables once and write the JSON info cache."""
from __future__ import annotations

from dort_plugin.datasets.info_cache import default_info_file, save_info_cache, table_signature
from dort_plugin.datasets.nuscenes_reader import TABLES, NuScenesReader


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


def create_infos(root, version: str, out=None, skip_missing: bool = False) -> tuple:
    """Reads every key-frame sample of ``version`` and writes the JSON info cache.

    Returns:
        (path written, infos, skipped samples).
    """
    out = out or default_info_file(root, version)
    reader = NuScenesReader(root, version)
    # Signed as read: a later edit of a table makes the cache stale.
    tables = table_signature(reader.table_file(name) for name in TABLES)
    infos, skipped = reader.read_infos(skip_missing=skip_missing, progress=True)
    save_info_cache(out, infos, {"version": version, "tables": tables, "skipped": skipped})
    return out, infos, skipped


def run(args) -> int:
    out, infos, skipped = create_infos(args.root, args.version, args.out, args.skip_missing)
    print(f"wrote {len(infos)} sample infos to {out}")
    if skipped:
        print(f"skipped {len(skipped)} samples with missing input, e.g. {skipped[0]['reason']}")
    return 0
